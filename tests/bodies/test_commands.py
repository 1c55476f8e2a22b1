"""``control="commands"``: one command of the body's own vocabulary per step, on both platforms."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import alice_gym  # noqa: F401  (registers the ids)
from alice_gym.alice.generators import RandomSearchMechanism
from alice_gym.alice.loop import run
from alice_gym.bodies.commands import NOOP_DISTANCE
from alice_gym.core.errors import ConfigurationError

IDS = ("Jabberwocky-Manipulator-v0", "Jabberwocky-Robots-v0")


def make(env_id: str, **kw):
    return gym.make(env_id, control="commands", **kw).unwrapped


@pytest.mark.parametrize("env_id", IDS)
def test_both_checkers_pass(env_id, sb3_check):
    gym_check_env(make(env_id), skip_render_check=True)
    sb3_check(make(env_id))


@pytest.mark.parametrize("env_id", IDS)
def test_spaces_and_episode_limit(env_id):
    env = make(env_id)
    n = env.n_objects
    assert env.action_space.shape == ((4,) if env_id.startswith("Jabberwocky-Man") else (2 * n,))
    assert env.default_sequence_length == (2 * n if "Manip" in env_id else 3 * n)
    assert env.max_episode_steps == env.default_sequence_length * len(env.subgoals)
    low = gym.make(env_id).unwrapped
    assert env.observation_space == low.observation_space  # goals keep their meaning for HER


@pytest.mark.parametrize("env_id", IDS)
def test_deterministic_under_a_seed_and_state_exact(env_id):
    def episode(env, seed):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        out = []
        for _ in range(3):
            obs, reward, term, trunc, info = env.step(env.action_space.sample())
            out.append((obs["observation"].copy(), reward, info["sim_steps"]))
            if term or trunc:
                break
        return out

    a, b = episode(make(env_id), 4), episode(make(env_id), 4)
    assert len(a) == len(b)
    for (oa, ra, sa), (ob, rb, sb) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb and sa == sb
    env = make(env_id)
    env.reset(seed=1)
    snap = env.get_state()
    act = np.full(env.action_space.shape, 0.2, dtype=np.float32)
    first = env.step(act)[0]["observation"].copy()
    env.set_state(snap)
    np.testing.assert_array_equal(env.step(act)[0]["observation"], first)


@pytest.mark.parametrize("env_id", IDS)
def test_sim_steps_at_every_level_and_no_op(env_id):
    low = gym.make(env_id).unwrapped
    low.reset(seed=0)
    assert low.step(np.zeros(low.action_space.shape, np.float32))[4]["sim_steps"] == 1
    env = make(env_id)
    env.reset(seed=0)
    before = env.embodiment.object_poses().copy()
    info = env.step(np.zeros(env.action_space.shape, np.float32))[4]
    assert info["sim_steps"] == 0  # a negligible displacement and turn does nothing
    np.testing.assert_array_equal(env.embodiment.object_poses(), before)
    move = np.zeros(env.action_space.shape, np.float32)
    move[1] = 0.2
    info = env.step(move)[4]
    assert info["sim_steps"] > 10
    assert np.abs(env.embodiment.object_poses() - before).max() > 10 * NOOP_DISTANCE


def test_manipulator_pick_and_place_is_relative_to_the_block():
    env = make("Jabberwocky-Manipulator-v0")
    env.reset(seed=0)
    layer = env.command_layer
    for i in range(env.n_objects):
        before = env.embodiment.object_poses()[i].copy()
        inward = np.array([env.workspace.width / 2, env.workspace.height / 2]) - before[:2]
        shift = 0.05 * inward / np.linalg.norm(inward)  # toward the middle: nothing to clamp
        goal = before + np.array([shift[0], shift[1], math.radians(30)])
        env.step(layer.action_for_move(i, goal))
        after = env.embodiment.object_poses()[i]
        assert math.hypot(*(after[:2] - goal[:2])) < 0.005
        assert abs(math.remainder(after[2] - goal[2], math.tau)) < math.radians(2)


def test_manipulator_places_a_block_along_an_edge():
    """A place pose is clamped by the footprint in the goal's heading, not by its half diagonal:
    a block lying along the table's edge, which feasible targets allow, can be put there."""
    from alice_gym.core.workspace import configuration_problems

    env = make("Jabberwocky-Manipulator-v0")
    emb, layer = env.embodiment, env.command_layer
    for seed in range(30):
        env.reset(seed=seed)
        poses = emb.object_poses().copy()
        i = int(np.argmin(poses[:, 1]))  # the block nearest the lower edge
        width = float(emb.footprints[i][1])
        goal = np.array([poses[i, 0], 0.5 * width + 0.003, 0.0])  # 3 mm from the edge, along it
        after = poses.copy()
        after[i] = goal
        if (not configuration_problems(after, emb.footprints, env.objects, env.workspace)
                and abs(goal[1] - poses[i, 1]) < 0.9 * layer.reach):
            break
    else:
        pytest.fail("no start in 30 seeds leaves room along the edge")
    place = [e for e in emb.pick_and_place_commands(i, goal)["path"] if e["kind"] == "place"]
    assert place and place[0]["object_pose"][1] == pytest.approx(goal[1])
    diagonal = 0.5 * math.hypot(*emb.footprints[i])
    assert diagonal > goal[1] + 0.01  # the old clamp would have kept it 1.5 cm further in
    info = env.step(layer.action_for_move(i, goal))[4]
    assert "fault" not in info
    assert abs(emb.object_poses()[i, 1] - goal[1]) < 0.005
    # beyond the edge: clamped onto it, the footprint just inside
    far = emb.pick_and_place_commands(i, [goal[0], -0.05, 0.0])["path"]
    assert [e for e in far if e["kind"] == "place"][0]["object_pose"][1] == pytest.approx(
        0.5 * width)


@pytest.mark.parametrize("env_id", IDS)
def test_wrong_commands_are_physical_not_errors(env_id):
    env = make(env_id)
    env.reset(seed=2)
    for action in (np.ones(env.action_space.shape, np.float32),
                   -np.ones(env.action_space.shape, np.float32)):
        obs, _, term, trunc, info = env.step(action)  # way-points far off the table: clamped
        assert env.observation_space.contains(obs)
        assert "fault" not in info, info.get("fault")
        ws = env.workspace
        poses = env.embodiment.object_poses()
        assert (poses[:, 0] > 0).all() and (poses[:, 0] < ws.width).all()
        assert (poses[:, 1] > 0).all() and (poses[:, 1] < ws.height).all()


@pytest.mark.parametrize("env_id", IDS)
def test_non_finite_command_ends_the_episode(env_id):
    env = make(env_id)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, np.float32)
    action[0] = np.nan
    _, _, term, trunc, info = env.step(action)
    assert trunc and not term and info["fault"].startswith("non-finite action")
    assert info["sim_steps"] == 0


def test_unknown_control_is_an_error():
    with pytest.raises(ConfigurationError, match="control"):
        gym.make("Jabberwocky-Robots-v0", control="joint")
    with pytest.raises(ConfigurationError, match="commands"):
        gym.make("Jabberwocky-Manipulator-v0", control="command")


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("random_starts", [False, True])
def test_analytic_commands_reproduce_the_analytic_imitation(env_id, random_starts):
    """The scripted controller's recipe, fed as commands, achieves every sub-goal."""
    env = make(env_id, granularity="fine")
    record = run(env, "analytic", exposures=2, seed=0, progress=False,
                 random_starts=random_starts, history=False)
    low = gym.make(env_id, granularity="fine").unwrapped
    reference = run(low, "analytic", exposures=2, seed=0, progress=False,
                    random_starts=random_starts, history=False)
    for row, ref in zip(record.rows, reference.rows):
        assert row["subgoals_achieved"] >= ref["subgoals_achieved"] - (1 if random_starts else 0)
        assert row["actions"] < ref["actions"]  # commands, not control steps
        assert row["sim_steps"] > row["actions"]
    assert record.rows[0]["success"]


def test_random_search_learns_at_command_level_on_the_robots():
    env = make("Jabberwocky-Robots-v0", granularity="fine")
    record = run(env, RandomSearchMechanism(), exposures=4, seed=0, progress=False,
                 random_starts=True)
    assert sum(r["success"] for r in record.rows) >= 3
    assert record.rows[-1]["hits"] > record.rows[0]["hits"]


@pytest.mark.parametrize("env_id", IDS)
def test_batched_reward_equals_the_single_one(env_id):
    """Small batches equal the step's reward bit for bit (SB3's check_env compares them
    exactly); HER-sized batches agree to within a few ulps."""
    env = make(env_id)
    rng = np.random.default_rng(0)
    space = env.observation_space["achieved_goal"]
    for size in (2, 16, 300):
        a = rng.uniform(space.low, space.high, (size, *space.shape)).astype(np.float32)
        d = rng.uniform(space.low, space.high, (size, *space.shape)).astype(np.float32)
        batch = env.compute_reward(a, d, None)
        single = np.array([env.compute_reward(x, y, None) for x, y in zip(a, d)])
        if size <= 16:
            np.testing.assert_array_equal(batch, single)
        else:
            np.testing.assert_allclose(batch, single, rtol=0, atol=1e-12)
