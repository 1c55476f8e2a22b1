"""The ALICE loop on Jabberwocky-Robots-v0: records, determinism, and the history mechanism's help."""

from __future__ import annotations

import csv
import io

import gymnasium as gym
import numpy as np
import pytest

import alice_gym  # noqa: F401  (registers the environments)
from alice_gym.alice import CorrespondenceLibrary, Record, run
from alice_gym.alice.loop import RECORD_COLUMNS
from alice_gym.core.errors import ConfigurationError

ENV_ID = "Jabberwocky-Robots-v0"


def make(**kwargs):
    return gym.make(ENV_ID, **kwargs)


def without_wall_time(record: Record) -> str:
    rows = list(csv.reader(io.StringIO(record.to_csv_text())))
    col = rows[0].index("wall_time")
    return "\n".join(",".join(c for j, c in enumerate(r) if j != col) for r in rows)


def test_record_columns_and_csv(tmp_path):
    rec = run(make(granularity="coarse"), "random", exposures=2, seed=3, progress=False)
    assert len(rec) == 2 and isinstance(rec.library, CorrespondenceLibrary)
    path = tmp_path / "record.csv"
    rec.to_csv(path)
    rows = list(csv.DictReader(path.open()))
    required = ("exposure,library_size,created,modified,history_updates,hits,mean_metric,"
                "final_metric,actions,generator_calls,wall_time").split(",")
    assert list(rows[0])[: len(required)] == required
    assert tuple(rows[0]) == RECORD_COLUMNS
    n_sub = 9  # report-run1, coarse
    total_created = 0
    for i, row in enumerate(rec.rows):
        assert row["exposure"] == i
        # every sub-goal is a miss, a hit, or achieved where it starts (no action needed)
        assert row["created"] + row["hits"] + row["already_achieved"] == n_sub
        total_created += row["created"]
        assert row["library_size"] == total_created == len(rec.library) if i == 1 else True
        assert row["generator_calls"] >= row["created"]
        assert row["env_steps"] >= row["actions"] > 0
        assert row["mean_metric"] >= 0 and row["final_metric"] >= 0
    assert float(rows[1]["mean_metric"]) == rec.rows[1]["mean_metric"]  # repr round trip


@pytest.mark.parametrize("kwargs", [{}, {"random_starts": True}])
def test_deterministic_under_a_seed(kwargs):
    a = run(make(granularity="coarse"), "random", exposures=3, seed=11, progress=False, **kwargs)
    b = run(make(granularity="coarse"), "random", exposures=3, seed=11, progress=False, **kwargs)
    c = run(make(granularity="coarse"), "random", exposures=3, seed=12, progress=False, **kwargs)
    assert without_wall_time(a) == without_wall_time(b)
    assert without_wall_time(a) != without_wall_time(c)
    ka = np.stack([e.key for e in a.library.entries])
    kb = np.stack([e.key for e in b.library.entries])
    np.testing.assert_array_equal(ka, kb)


def test_analytic_run_achieves_every_subgoal_and_reuses_its_library():
    rec = run(make(), "analytic", exposures=2, seed=0, progress=False)
    first, second = rec.rows
    assert first["success"] and first["subgoals_achieved"] == 11
    assert first["mean_metric"] < 0.01
    assert second["success"]
    # the second exposure is mostly served by the library: few new entries, fewer calls
    # (sub-goals where the model does not move need no action at all)
    assert second["hits"] + second["already_achieved"] >= 9 and second["generator_calls"] <= 2
    assert second["hits"] >= 4
    sources = {s.source for e in rec.library.entries for s in e.sequences}
    assert sources <= {"analytic", "history"} and len(sources) >= 1


def test_random_run_is_weak_but_valid():
    rec = run(make(), "random", exposures=2, seed=0, progress=False)
    analytic = run(make(), "analytic", exposures=1, seed=0, progress=False)
    assert all(not r["success"] for r in rec.rows)
    assert rec.rows[-1]["mean_metric"] > 3 * analytic.rows[0]["mean_metric"]
    assert rec.rows[-1]["library_size"] >= 2


def last_mean_metric(history: bool, seed: int, exposures: int = 5) -> float:
    rec = run(make(), "random", exposures=exposures, history=history, seed=seed, progress=False)
    if history:
        assert sum(rec.column("history_updates")) > 0
        assert any(s.source == "history" for e in rec.library.entries for s in e.sequences)
    else:
        assert sum(rec.column("history_updates")) == 0
    return float(np.mean(rec.column("mean_metric")[-3:]))


def test_history_helps_the_random_mechanism():
    """Report 5.4: the history mechanism overcomes a weak generating mechanism.

    Same seeds, same everything but the history: the library's mean metric
    over the last three of five exposures is lower with it, on every seed.
    """
    seeds = (0, 1, 2)
    without = np.array([last_mean_metric(False, s) for s in seeds])
    with_h = np.array([last_mean_metric(True, s) for s in seeds])
    assert np.all(with_h < without), (with_h, without)
    assert with_h.mean() < 0.9 * without.mean(), (with_h, without)


def test_bad_arguments():
    with pytest.raises(ConfigurationError, match="generator"):
        run(make(), "nope", exposures=1, progress=False)
    with pytest.raises(ConfigurationError, match="exposures"):
        run(make(), "random", exposures=0, progress=False)
    with pytest.raises(ConfigurationError, match="selection"):
        run(make(), "random", exposures=1, selection="best", progress=False)
    with pytest.raises(ConfigurationError, match="effect_frame"):
        run(make(), "random", exposures=1, effect_frame="body", progress=False)
    with pytest.raises(ConfigurationError, match="env"):
        run(object(), "random", exposures=1, progress=False)


def test_batched_history_values_equal_one_call_per_match():
    """The loop's history value function carries a batch form; mining with it gives exactly
    the library that one Python call per match gives (same values, same order, same
    sequences), and the batch of many equals the scalar form row by row, bit for bit."""
    from alice_gym.alice import HistoryMechanism
    from alice_gym.alice.loop import EffectKey, default_key_builder

    env = make(granularity="coarse").unwrapped
    keys = EffectKey(default_key_builder(env), "imitator")
    value_fn = keys.effect_value_fn(env.n_objects)
    rng = np.random.default_rng(0)
    dim = int(np.size(keys.build(*env.subgoals.model_pair(0), env.embodiment.object_poses())))
    a, b = rng.normal(size=(50, dim)), rng.normal(size=(50, dim))
    batch = value_fn.batch(a, b)
    assert batch.shape == (50,)
    assert [value_fn(None, a[i], b[i]) for i in range(50)] == batch.tolist()
    libraries = []
    for batched in (True, False):
        fn = value_fn if batched else (lambda acts, e, k: value_fn(acts, e, k))
        assert hasattr(fn, "batch") == batched
        mech = HistoryMechanism(max_length=40, retention="best", keep=5, value_fn=fn)
        rec = run(make(granularity="coarse"), "random", exposures=4, seed=2,
                  history_mechanism=mech, progress=False)
        assert sum(rec.column("history_updates")) > 0
        libraries.append((without_wall_time(rec),
                          [[(s.actions.tobytes(), s.source, s.created, s.created_step, s.recent_values)
                            for s in e.sequences]
                           for e in rec.library.entries]))
    assert libraries[0] == libraries[1]
    bad = HistoryMechanism(max_length=5, retention="best", value_fn=value_fn)
    value_fn_short = lambda acts, e, k: 0.0  # noqa: E731
    value_fn_short.batch = lambda e, k: np.zeros(1)  # type: ignore[attr-defined]
    bad.value_fn = value_fn_short
    with pytest.raises(ConfigurationError, match="value_fn"):
        run(make(granularity="coarse"), "random", exposures=2, seed=2, history_mechanism=bad,
            progress=False)
