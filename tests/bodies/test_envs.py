"""Gymnasium conformance of every registered environment, and their faults."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import alice_gym
from alice_gym.bodies import ENV_IDS
from alice_gym.core.errors import ConfigurationError, InputError

IDS = sorted(ENV_IDS)


def _make(env_id: str, **kw):
    return gym.make(env_id, **kw)


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id):
    env = _make(env_id)
    gym_check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env(env_id, sb3_check):
    env = _make(env_id).unwrapped
    sb3_check(env)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_plugin_style_id_without_import(env_id):
    env = gym.make(f"alice_gym:{env_id}")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.close()


def _rollout(env, seed, steps=60):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs["observation"].copy()]
    rewards = []
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        out.append(obs["observation"].copy())
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards)


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_rollout(env_id):
    a = _make(env_id, imitator_start="random")
    b = _make(env_id, imitator_start="random")
    oa, ra = _rollout(a, 3)
    ob, rb = _rollout(b, 3)
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ra, rb)
    oc, _ = _rollout(a, 4, steps=1)
    assert not np.array_equal(oa[0], oc[0])  # another seed, another random start


@pytest.mark.parametrize("env_id", IDS)
def test_reset_restores_the_start(env_id):
    env = _make(env_id)
    obs0, _ = env.reset(seed=0)
    for _ in range(30):
        env.step(env.action_space.sample())
    obs1, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs0["observation"], obs1["observation"])
    np.testing.assert_array_equal(obs0["desired_goal"], obs1["desired_goal"])
    np.testing.assert_allclose(env.unwrapped.embodiment.object_poses(),
                               alice_gym.scenarios.load("report-run1").imitator_start, atol=1e-9)


def _stepped(env_id: str, seed: int, steps: int):
    """The unwrapped env after a seeded reset and ``steps`` seeded random actions."""
    env = _make(env_id).unwrapped
    env.reset(seed=seed)
    env.action_space.seed(seed)
    for _ in range(steps):
        env.step(env.action_space.sample())
    return env


@pytest.mark.parametrize("env_id", IDS)
def test_get_state_set_state_is_exact(env_id):
    env = _stepped(env_id, seed=1, steps=10)
    snap = env.get_state()
    actions = [env.action_space.sample() for _ in range(20)]
    first = [env.step(a)[0]["observation"] for a in actions]
    env.set_state(snap)
    second = [env.step(a)[0]["observation"] for a in actions]
    np.testing.assert_array_equal(np.array(first), np.array(second))


@pytest.mark.parametrize("env_id", IDS)
def test_begin_subgoal_equals_restoring_an_edited_snapshot(env_id):
    """begin_subgoal(k, targets, start) is set_state of the snapshot with those three replaced."""
    env = _stepped(env_id, seed=2, steps=5)
    poses = env.embodiment.object_poses()
    targets = poses + np.array([0.05, -0.03, 0.2])
    snap = env.get_state()
    snap.update(k=1, targets=targets, subgoal_start=poses)
    other = _make(env_id).unwrapped
    other.reset(seed=2)
    other.set_state(env.get_state())
    env.set_state(snap)
    other.begin_subgoal(1, targets, poses)
    assert other.subgoal_index == env.subgoal_index == 1
    np.testing.assert_array_equal(other.targets, env.targets)
    for key, value in env.observe().items():
        np.testing.assert_array_equal(other.observe()[key], value, err_msg=key)
    actions = [env.action_space.sample() for _ in range(5)]
    for a in actions:
        r1, r2 = env.step(a), other.step(a)
        assert r1[1] == r2[1] and r1[4]["subgoal"] == r2[4]["subgoal"]
    with pytest.raises(InputError, match="k"):
        other.begin_subgoal(99, targets)
    with pytest.raises(InputError, match="targets"):
        other.begin_subgoal(0, targets[:2])


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", ["rgb_array", "human"])
def test_render_modes(env_id, mode):
    import matplotlib

    matplotlib.use("Agg")
    env = _make(env_id, render_mode=mode)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    if mode == "rgb_array":
        assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
        assert frame.std() > 1.0
    else:
        assert frame is None
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_pickle_round_trip(env_id):
    env = _make(env_id).unwrapped
    env.reset(seed=5)
    for _ in range(5):
        env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env))
    a = env.action_space.sample()
    o1 = env.step(a)[0]
    o2 = clone.step(a)[0]
    for key in o1:
        np.testing.assert_array_equal(o1[key], o2[key])


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("vector", ["sync", "async"])
def test_vector_envs(env_id, vector):
    fns = [lambda: gym.make(f"alice_gym:{env_id}", imitator_start="random") for _ in range(2)]
    venv = (gym.vector.SyncVectorEnv(fns) if vector == "sync"
            else gym.vector.AsyncVectorEnv(fns, context="spawn"))
    obs, _ = venv.reset(seed=[0, 1])
    for _ in range(5):
        obs, r, term, trunc, _ = venv.step(venv.action_space.sample())
    assert r.shape == (2,)
    assert obs["observation"].shape[0] == 2
    venv.close()


@pytest.mark.parametrize("env_id", IDS)
def test_compute_reward_matches_step_and_is_vectorised(env_id):
    env = _make(env_id).unwrapped
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, reward, *_rest, info = env.step(env.action_space.sample())
        # the reward was computed against the goal current before the step
    prev_goal = obs["desired_goal"]
    obs, reward, _, _, info = env.step(env.action_space.sample())
    if info["subgoal"] == env.subgoal_index:
        assert env.compute_reward(obs["achieved_goal"], prev_goal, info) == pytest.approx(reward, abs=1e-5)
    batch_a = np.stack([obs["achieved_goal"]] * 7)
    batch_d = np.stack([obs["desired_goal"]] * 7)
    out = env.compute_reward(batch_a, batch_d, [info] * 7)
    assert out.shape == (7,)
    assert np.all(out <= 0)
    assert env.compute_reward(obs["desired_goal"], obs["desired_goal"], info) == pytest.approx(0.0, abs=1e-6)


def test_nan_action_ends_the_episode_and_out_of_bounds_actions_are_clipped():
    env = _make("Jabberwocky-Robots-v0").unwrapped
    env.reset(seed=0)
    before = env.embodiment.object_poses()
    obs, r, term, trunc, info = env.step(np.full(env.action_space.shape, np.nan, np.float32))
    assert info["invalid_action"] and math.isfinite(r) and trunc and not term
    assert info["fault"].startswith("non-finite action")
    np.testing.assert_array_equal(env.embodiment.object_poses(), before)  # nothing moved
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.full(env.action_space.shape, 50.0, np.float32))
    assert not info["invalid_action"] and env.observation_space.contains(obs)
    assert "fault" not in info and not (term or trunc)


def test_robots_reject_angular_metrics_unless_asked():
    with pytest.raises(ConfigurationError, match="orientation"):
        gym.make("Jabberwocky-Robots-v0", metrics="relative_displacement+rotation")
    env = gym.make("Jabberwocky-Robots-v0", metrics="relative_displacement+rotation",
                   match_orientation=True)
    env.reset(seed=0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"granularity": "medium"}, "'fine', 'coarse' or 'end'"),
        ({"imitator_start": "anywhere"}, "'scenario' or 'random'"),
        ({"scenario": "no-such-run"}, "report-run1"),
        ({"render_mode": "ascii"}, "rgb_array"),
        ({"metrics": "teleportation"}, "absolute_displacement"),
        ({"position_tolerance": -1.0}, r"position_tolerance.*\(0, 1\] m, got -1"),
        ({"max_episode_steps": 0}, r"max_episode_steps.*integer in \[1, 1000000000\], got 0"),
    ],
)
def test_invalid_constructor_arguments(kwargs, match):
    from alice_gym.bodies.robots.env import RobotsEnv

    with pytest.raises(InputError, match=match):
        RobotsEnv(**kwargs)


def test_manipulator_control_modes_and_properties():
    env = gym.make("Jabberwocky-Manipulator-v0", control="joint").unwrapped
    env.reset(seed=0)
    assert env.frame_skip == 10 and env.model is not None and env.data is not None
    with pytest.raises(ConfigurationError, match="'cartesian', 'joint' or 'commands'"):
        gym.make("Jabberwocky-Manipulator-v0", control="telekinesis")


def test_block_off_the_table_terminates_with_reason():
    env = gym.make("Jabberwocky-Manipulator-v0").unwrapped
    env.reset(seed=0)
    emb = env.embodiment
    adr = int(emb.model.joint("block_red").qposadr[0])
    emb.data.qpos[adr] = -0.2  # push red off the table's left edge
    obs, r, term, trunc, info = env.step(np.zeros(5, np.float32))
    assert term and not trunc and "off the table" in info["fault"]
    env.reset(seed=0)
    assert env.embodiment.fault() is None


@pytest.mark.parametrize("env_id", IDS)
def test_nan_physics_truncates_and_reset_recovers(env_id):
    env = _make(env_id).unwrapped
    env.reset(seed=0)
    emb = env.embodiment
    if env_id.startswith("Jabberwocky-Manipulator"):
        emb.data.qvel[:] = np.nan
    else:
        emb.bodies[0].velocity = (float("nan"), 0.0)
    obs, r, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert trunc and not term and info["fault"]
    assert env.observation_space.contains(obs) and math.isfinite(r)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) and env.embodiment.fault() is None


def test_reset_option_start_is_validated():
    env = gym.make("Jabberwocky-Robots-v0").unwrapped
    with pytest.raises(ConfigurationError, match="overlap"):
        env.reset(options={"imitator_start": [[0.2, 0.2, 0], [0.2, 0.2, 0], [0.4, 0.4, 0]]})
    with pytest.raises(ConfigurationError, match="outside"):
        env.reset(options={"imitator_start": [[0.2, 0.2, 0], [0.3, 0.3, 0], [0.6, 0.4, 0]]})


@pytest.mark.parametrize("weight", [-1.0, float("nan")])
def test_angle_weight_is_validated(weight):
    from alice_gym.bodies.robots.env import RobotsEnv

    with pytest.raises(ConfigurationError, match="angle_weight"):
        RobotsEnv(angle_weight=weight)


def test_bad_snapshot_leaves_the_environment_unchanged():
    env = gym.make("Jabberwocky-Robots-v0").unwrapped
    env.reset(seed=0)
    snap = env.get_state()
    for _ in range(10):
        env.step(env.action_space.sample())
    before = env.get_state()
    broken = dict(snap)
    del broken["achievements"]
    with pytest.raises(InputError, match="snapshot"):
        env.set_state(broken)
    after = env.get_state()
    assert after["steps"] == before["steps"] == 10 and after["k"] == before["k"]
    np.testing.assert_array_equal(after["targets"], before["targets"])
    np.testing.assert_array_equal(after["embodiment"]["positions"],
                                  before["embodiment"]["positions"])


def test_compute_terminated_is_vectorised():
    env = gym.make("Jabberwocky-Robots-v0").unwrapped
    obs, _ = env.reset(seed=0)
    batch = np.stack([obs["desired_goal"]] * 4)
    out = env.compute_terminated(batch, batch, [{}] * 4)
    assert out.shape == (4,)


@pytest.mark.parametrize("env_id", IDS)
def test_random_starts_are_feasible(env_id):
    from alice_gym.core.workspace import configuration_problems

    env = gym.make(env_id, imitator_start="random").unwrapped
    for seed in range(5):
        env.reset(seed=seed)
        chain = env.target_chain
        for k in range(len(chain)):
            assert not configuration_problems(chain[k], env.footprints, env.objects, env.workspace)
    env.require_feasible_start = False  # then only collision-free: some starts are infeasible
    infeasible = 0
    for seed in range(30):
        env.reset(seed=seed)
        infeasible += not env._feasible(env.embodiment.object_poses())
    assert infeasible > 0
