"""ALICE improves with exposures: monotone outcomes from a fixed start, library reuse."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import alice_gym  # noqa: F401  (registers the environments)
from alice_gym.alice.generators import RandomMechanism, RandomSearchMechanism
from alice_gym.alice.library import CorrespondenceLibrary
from alice_gym.alice.loop import run
from alice_gym.core.errors import ConfigurationError


def robots(granularity: str = "end", **kwargs):
    return gym.make("Jabberwocky-Robots-v0", granularity=granularity, **kwargs).unwrapped


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), searching=st.booleans(), history=st.booleans())
def test_an_entry_never_gets_worse_from_a_fixed_start(seed, searching, history):
    env = robots()
    mech = (RandomSearchMechanism(population=4, iterations=1) if searching
            else RandomMechanism())
    record = run(env, mech, exposures=4, history=history, seed=seed, progress=False,
                 max_steps_per_subgoal=30)
    # sub-goal 0 starts from the same state every exposure: the same key, a hit, and
    # an outcome that can only improve (later sub-goals start where earlier ones ended)
    first = np.array([row["subgoal_metrics"][0] for row in record.rows])
    assert np.all(np.diff(first) <= 1e-9), first
    assert record.column("hits")[1:].min() >= 1
    env.close()


def test_a_saved_library_gives_hits_from_the_first_exposure(tmp_path):
    env = robots("coarse")
    first = run(env, "random", exposures=2, seed=0, progress=False, max_steps_per_subgoal=20)
    path = tmp_path / "library.json"
    assert first.library is not None
    first.library.save(path)
    again = run(env, "random", exposures=1, seed=0, progress=False, max_steps_per_subgoal=20,
                library=CorrespondenceLibrary.load(path))
    assert again.rows[0]["hits"] > first.rows[0]["hits"]
    assert again.rows[0]["created"] < first.rows[0]["created"]
    env.close()


@pytest.mark.filterwarnings("ignore:.*does not record its control level")
def test_a_library_keyed_otherwise_is_refused(tmp_path):
    env = robots("coarse")
    lib = CorrespondenceLibrary(0.02, key_config={"parts": ["imitator_pose"]})
    with pytest.raises(ConfigurationError, match="keyed differently"):
        run(env, "random", exposures=1, progress=False, library=lib)
    env.close()


def test_records_count_sim_steps():
    env = robots("end")
    record = run(env, "random", exposures=1, seed=0, progress=False, max_steps_per_subgoal=10)
    row = record.rows[0]
    assert row["sim_steps"] >= row["actions"] > 0  # low level: one control step per action
    env.close()
