"""The ALICE layer's view of an environment (alice_gym.alice.protocol) and the loop's config."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import pytest

import alice_gym  # noqa: F401  (registers the environments)
from alice_gym.alice.loop import LoopConfig, run
from alice_gym.alice.protocol import CommandLevel, ImitationEnv, ImitatorBody
from alice_gym.core.errors import ConfigurationError


@pytest.mark.parametrize("env_id", ["Jabberwocky-Robots-v0", "Jabberwocky-Manipulator-v0"])
@pytest.mark.parametrize("control", [None, "commands"])
def test_both_bodies_have_what_alice_needs(env_id, control):
    kwargs = {} if control is None else {"control": control}
    env = gym.make(env_id, granularity="coarse", **kwargs)
    base = env.unwrapped
    assert isinstance(base, ImitationEnv)
    assert isinstance(base.embodiment, ImitatorBody)
    if control == "commands":
        assert isinstance(base.command_layer, CommandLevel)
    else:
        assert base.command_layer is None
    base.reset(seed=0)
    assert base.sample_start().shape == (base.n_objects, 3)
    assert base.safe_poses().shape == (base.n_objects, 3)
    env.close()


def test_loop_config_is_frozen_and_checked_like_the_keywords():
    cfg = LoopConfig(exposures=3, seed=2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.exposures = 4  # type: ignore[misc]
    for kwargs, argument in ((dict(exposures=0), "exposures"), (dict(seed=-1), "seed"),
                             (dict(selection="best"), "selection"), (dict(mine="some"), "mine"),
                             (dict(effect_frame="body"), "effect_frame"),
                             (dict(max_steps_per_subgoal=0), "max_steps_per_subgoal")):
        with pytest.raises(ConfigurationError, match=argument) as err:
            LoopConfig(**kwargs)
        assert err.value.argument == argument
        with pytest.raises(ConfigurationError, match=argument):
            run(gym.make("Jabberwocky-Robots-v0"), "random", progress=False, **kwargs)


def test_a_config_object_runs_as_its_keywords_do():
    def make():
        return gym.make("Jabberwocky-Robots-v0", granularity="coarse")

    keywords = dict(exposures=2, seed=4, max_steps_per_subgoal=8, progress=False)
    by_keywords = run(make(), "random", **keywords)
    by_config = run(make(), "random", config=LoopConfig(**keywords))
    positional = run(make(), "random", 2, True, config=LoopConfig(seed=4, progress=False),
                     max_steps_per_subgoal=8)
    for rec in (by_config, positional):
        assert rec.config == by_keywords.config
        assert [{k: v for k, v in r.items() if k != "wall_time"} for r in rec.rows] == [
            {k: v for k, v in r.items() if k != "wall_time"} for r in by_keywords.rows]


def test_an_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError, match="unexpected keyword argument 'exposure'"):
        run("Jabberwocky-Robots-v0", "random", exposure=1)
