"""The library feeds the generating mechanisms: warm starts on a hit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import alice_gym  # noqa: F401  (registers the environments)
from alice_gym.alice import generators
from alice_gym.alice.generators import (
    RandomMechanism,
    RandomSearchMechanism,
    Situation,
    rollout_poses,
    sequence_costs,
)
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.solver import ideal_targets

SUBGOAL = 2


def situation(env, seed: int = 0, max_steps: int = 40, warm=None) -> Situation:
    poses = env.embodiment.object_poses()
    sg = env.subgoals.poses
    targets = ideal_targets(env.metric_spec, sg[SUBGOAL - 1], sg[SUBGOAL], poses)
    snap = env.get_state()
    snap.update(k=SUBGOAL, targets=targets, subgoal_start=poses)
    env.set_state(snap)
    return Situation(env.observe(), env.get_state(), SUBGOAL, targets,
                     np.random.default_rng(seed), max_steps, warm_start=warm)


def final_cost(env, sit: Situation, seq) -> float:
    probe = Situation(sit.observation, sit.snapshot, sit.subgoal, sit.targets,
                      np.random.default_rng(0), sit.max_steps)
    poses, _ = rollout_poses(env, probe, seq)
    return float(sequence_costs(env, probe, poses)[-1])


@pytest.fixture()
def env():
    e = gym.make("Jabberwocky-Robots-v0").unwrapped
    e.reset(seed=0)
    yield e
    e.close()


def rollout_costs(monkeypatch) -> list[float]:
    """Record the best cost of every candidate rollout, in order."""
    seen: list[float] = []
    original = generators.sequence_costs

    def spy(env, sit, poses):
        c = original(env, sit, poses)
        seen.append(float(np.min(c)))
        return c

    monkeypatch.setattr(generators, "sequence_costs", spy)
    return seen


def test_warm_start_reaches_the_proposal_metric_in_fewer_rollouts(env, monkeypatch):
    cold_mech = RandomSearchMechanism(population=24, iterations=3)
    seen = rollout_costs(monkeypatch)
    cold = cold_mech.propose(env, situation(env, seed=1))
    target = min(seen)
    cold_rollouts = 1 + next(i for i, c in enumerate(seen) if c <= target)
    seen.clear()
    warm = cold_mech.propose(env, situation(env, seed=2, warm=cold))
    warm_rollouts = 1 + next(i for i, c in enumerate(seen) if c <= target + 1e-12)
    assert warm_rollouts < cold_rollouts
    # and the warm proposal is never worse than the sequence it started from
    sit = situation(env)
    assert final_cost(env, sit, warm) <= final_cost(env, sit, cold) + 1e-9


def test_warm_search_improves_a_poor_stored_sequence(env):
    sit = situation(env)
    poor = RandomSearchMechanism(population=4, iterations=1).propose(env, situation(env, seed=3))
    before = final_cost(env, sit, poor)
    better = RandomSearchMechanism(population=24, iterations=3).propose(
        env, situation(env, seed=4, warm=poor))
    assert final_cost(env, sit, better) < before


def test_random_perturbs_the_warm_start(env):
    warm = np.full((6, env.action_space.shape[0]), 0.5, dtype=np.float32)
    out = RandomMechanism(perturb_std=0.05).propose(env, situation(env, warm=warm))
    assert out.shape == warm.shape
    assert 0 < float(np.max(np.abs(out - warm))) < 0.5
    cold = RandomMechanism().propose(env, situation(env))
    assert env.action_space.contains(cold[0])


def test_warm_start_is_validated_and_truncated(env):
    with pytest.raises(ConfigurationError, match="warm_start"):
        situation(env, warm=np.full((3, 6), np.nan))
    sit = situation(env, max_steps=4, warm=np.zeros((10, 6)))
    assert sit.warm_start is not None and sit.warm_start.shape == (4, 6)
