"""Embodiment.rollout: the physics of step + object_poses per action, bit for bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import alice_gym  # noqa: F401  (registers the environments)
from alice_gym.bodies import ENV_IDS


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_rollout_equals_stepping_and_reading_poses(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    actions = rng.uniform(-1, 1, (25, env.action_space.shape[0])).astype(np.float32)
    snapshot = env.get_state()
    stepped = []
    for a in actions:
        env.embodiment.step(a)
        stepped.append(env.embodiment.object_poses())
    body_after_steps = env.embodiment.proprioception()
    env.set_state(snapshot)
    rolled = env.embodiment.rollout(actions)
    assert rolled.shape == (25, env.n_objects, 3) and rolled.dtype == np.float64
    np.testing.assert_array_equal(rolled, np.array(stepped))
    # the body ends in the same state either way
    np.testing.assert_array_equal(env.embodiment.object_poses(), stepped[-1])
    np.testing.assert_array_equal(env.embodiment.proprioception(), body_after_steps)
    assert env.embodiment.rollout(actions[:0]).shape == (0, env.n_objects, 3)
