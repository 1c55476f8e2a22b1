"""Generating mechanisms (report 5.3): valid actions, snapshot restored, registry, quality."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import alice_gym  # noqa: F401  (registers the environments)
from alice_gym.alice import generators
from alice_gym.alice.generators import GeneratingMechanism, Situation, rollout_poses
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.solver import ideal_targets

SUBGOAL = 2  # report-run1, fine: red moves about 3.4 cm


def situation(env, k: int = SUBGOAL, seed: int = 0, max_steps: int = 40) -> Situation:
    """Set the env's bookkeeping to sub-goal ``k`` from its current poses (as the loop does)."""
    poses = env.embodiment.object_poses()
    sg = env.subgoals.poses
    targets = ideal_targets(env.metric_spec, sg[k - 1] if k else sg[0], sg[k], poses)
    snap = env.get_state()
    snap.update(k=k, targets=targets, subgoal_start=poses)
    env.set_state(snap)
    return Situation(env.observe(), env.get_state(), k, targets, np.random.default_rng(seed),
                     max_steps)


@pytest.fixture()
def env():
    e = gym.make("Jabberwocky-Robots-v0").unwrapped
    e.reset(seed=0)
    rng = np.random.default_rng(5)
    for _ in range(7):  # move away from the start so the state is not trivial
        e.step(rng.uniform(-1, 1, e.action_space.shape).astype(np.float32))
    yield e
    e.close()


def continuation(env, n: int = 5) -> np.ndarray:
    out = []
    for j in range(n):
        env.step(np.full(env.action_space.shape, 0.3 * (-1) ** j, dtype=np.float32))
        out.append(np.concatenate([env.embodiment.object_poses().ravel(),
                                   env.embodiment.proprioception()]))
    return np.array(out)


def small(name: str) -> GeneratingMechanism:
    if name == "random_search":
        return generators.get(name, population=8, iterations=2, elites=2)
    return generators.get(name)


@pytest.mark.parametrize("name", ["analytic", "random", "random_search"])
def test_valid_actions_and_snapshot_restored(env, name):
    sit = situation(env)
    before = env.get_state()
    actions = small(name).propose(env, sit)
    assert isinstance(actions, np.ndarray) and actions.dtype == np.float32
    assert actions.ndim == 2 and actions.shape[1] == env.action_space.shape[0]
    assert 1 <= actions.shape[0] <= sit.max_steps
    assert all(env.action_space.contains(a) for a in actions)
    after = env.get_state()
    assert after["k"] == before["k"] == SUBGOAL and after["steps"] == before["steps"]
    np.testing.assert_array_equal(after["targets"], before["targets"])
    for key in ("achievements", "fault"):
        assert after[key] == before[key]
    got = continuation(env)
    env.set_state(sit.snapshot)
    np.testing.assert_array_equal(got, continuation(env))


def test_rollout_poses_match_env_step(env):
    sit = situation(env)
    acts = np.random.default_rng(1).uniform(-1.5, 1.5, (12, 6))  # out of range: clipped alike
    poses, fault = rollout_poses(env, sit, acts)
    assert not fault and sit.env_steps == 12
    stepped = []
    for a in acts:
        env.step(a)
        stepped.append(env.embodiment.object_poses())
    np.testing.assert_array_equal(poses, np.array(stepped))
    # clipped once beforehand (the loop's cache of stored sequences): the same physics
    from alice_gym.alice.generators import clip_sequence

    pre = clip_sequence(env, acts)
    assert pre.dtype == np.float32 and pre.flags.c_contiguous and np.all(np.abs(pre) <= 1.0)
    again, fault = rollout_poses(env, sit, pre, clipped=True)
    assert not fault and sit.env_steps == 24
    np.testing.assert_array_equal(again, poses)


def test_random_lengths_vary_and_respect_max_steps(env):
    sit = situation(env, max_steps=7)
    gen = generators.get("random")
    lengths = {gen.propose(env, sit).shape[0] for _ in range(60)}
    assert lengths == set(range(1, 8))


def cost(env, sit, actions) -> float:
    poses, _ = rollout_poses(env, sit, actions)
    return float(env.metric_spec.values(poses[-1], sit.targets, angle_weight=env.angle_weight).sum())


def test_random_search_beats_random(env):
    sit = situation(env, seed=3)
    rnd = generators.get("random")
    random_costs = [cost(env, sit, rnd.propose(env, sit)) for _ in range(10)]
    searched = cost(env, sit, generators.get("random_search").propose(env, sit))
    start = float(env.metric_spec.values(env.embodiment.object_poses(), sit.targets,
                                         angle_weight=env.angle_weight).sum())
    assert searched < min(random_costs)
    assert searched < 0.5 * start  # it actually moves the right robot toward its target


def test_analytic_achieves_the_subgoal(env):
    sit = situation(env)
    actions = generators.get("analytic").propose(env, sit)
    poses, fault = rollout_poses(env, sit, actions)
    pos, ang = env.metric_spec.errors(poses[-1], sit.targets)
    assert not fault
    assert np.all(pos <= env.position_tolerance) and np.all(ang <= env.angle_tolerance)
    start_pos, _ = env.metric_spec.errors(env.embodiment.object_poses(), sit.targets)
    assert start_pos.max() > 3 * env.position_tolerance  # there was something to do


def test_registry():
    assert {"analytic", "random", "random_search"} <= set(generators.names())
    with pytest.raises(ConfigurationError, match="'analytic', 'random' or 'random_search'|random"):
        generators.get("no-such-mechanism")
    with pytest.raises(ConfigurationError, match="bad arguments"):
        generators.get("random", bogus=1)

    class Fixed:
        name = "fixed"

        def __init__(self, path: str) -> None:
            self.path = path

        def propose(self, env, situation):
            return np.zeros((1, env.action_space.shape[0]), dtype=np.float32)

    generators.register("test-fixed", Fixed)
    try:
        g = generators.get("test-fixed", path="model.zip")
        assert isinstance(g, GeneratingMechanism) and g.path == "model.zip"
        assert "test-fixed" in generators.names()
        with pytest.raises(ConfigurationError, match="already registered"):
            generators.register("test-fixed", lambda **kw: Fixed("x"))
        with pytest.raises(ConfigurationError, match="factory"):
            generators.register("test-other", 42)  # type: ignore[arg-type]
    finally:
        generators._REGISTRY.pop("test-fixed", None)
    assert "test-fixed" not in generators.names()


def test_bad_arguments():
    with pytest.raises(ConfigurationError, match="elites"):
        generators.RandomSearchMechanism(population=2, elites=3)
    with pytest.raises(ConfigurationError, match="on_blocked"):
        generators.AnalyticMechanism(on_blocked="fly")
    with pytest.raises(ConfigurationError, match="max_steps"):
        Situation(None, {}, 0, np.zeros((3, 3)), np.random.default_rng(0), 0)


def test_analytic_mechanism_order_search_unblocks_a_start():
    """order="search" reaches the mechanism's solver: from this start green's target is under
    blue; the default order's recipe leaves green's move blocked, the searched order's does
    not.  Either way the mechanism places every block: where the recipe is blocked it falls
    back to the rearranging plan (alice_gym.core.rearrange)."""
    import gymnasium as gym

    start = np.array([[0.11991725, 0.18077175, 1.13312084], [0.29643579, 0.18854621, 1.79242911],
                      [0.42759457, 0.2117012, 2.77062134]])
    errors, blocked = {}, {}
    for order in ("dependency", "search"):
        env = gym.make("Jabberwocky-Manipulator-v0", granularity="end",
                       imitator_start=start).unwrapped
        env.reset(seed=0)
        mech = generators.AnalyticMechanism(order=order)
        blocked[order] = mech._plan(env, env.subgoals).info["blocked_moves"]
        sit = Situation(observation=env.observe(), snapshot=env.get_state(),
                        subgoal=env.subgoal_index, targets=env.targets,
                        rng=np.random.default_rng(0), max_steps=1000)
        for a in mech.propose(env, sit):
            env.step(a)
        poses = env.embodiment.object_poses()
        errors[order] = np.hypot(*(poses[:, :2] - env.targets[:, :2]).T)
    assert blocked["dependency"] > 0 and blocked["search"] == 0, blocked
    assert np.all(errors["dependency"] < 0.01) and np.all(errors["search"] < 0.01), errors
    with pytest.raises(ConfigurationError, match="'dependency', 'objects' or 'search'"):
        generators.AnalyticMechanism(order="random")


def test_analytic_mechanism_plans_with_the_bodys_blocked_move_policy():
    """"auto" takes the embodiment's policy (the arm lifts blocks over others, the robots drive
    around them); an explicit policy wins."""
    import gymnasium as gym

    manip = gym.make("Jabberwocky-Manipulator-v0").unwrapped
    robots = gym.make("Jabberwocky-Robots-v0").unwrapped
    auto = generators.AnalyticMechanism()
    assert auto.on_blocked == "auto"
    assert auto.blocked_policy(manip.embodiment) == "clamp"
    assert auto.blocked_policy(robots.embodiment) == "plan"
    assert generators.AnalyticMechanism(on_blocked="stop").blocked_policy(manip.embodiment) == "stop"
    with pytest.raises(ConfigurationError, match="'auto', 'stop', 'clamp' or 'plan'"):
        generators.AnalyticMechanism(on_blocked="fly")


@pytest.mark.parametrize("env_id", ["Jabberwocky-Robots-v0", "Jabberwocky-Manipulator-v0"])
def test_analytic_mechanism_gets_past_a_block_in_the_way(env_id):
    """Seed 0's second random start: sub-goal 9 moves a block along a line another block
    crosses.  On the manipulator the report's "stop" leaves that move short (the exposure
    fails) and the default ("auto": the body's own policy, "clamp") completes every sub-goal
    of both exposures.  On the robots both do: the plan that the demonstration's 8 x 5 cm
    footprints leave blocked is planned again with the robots' own 4 cm ones, whose lines
    are clear."""
    import gymnasium as gym

    from alice_gym.alice import loop

    kwargs = {"metrics": "relative_displacement+rotation"} if "Manipulator" in env_id else {}
    results = {}
    for policy in ("stop", "auto"):
        env = gym.make(env_id, scenario="report-run1", granularity="fine", **kwargs)
        record = loop.run(env, generators.AnalyticMechanism(on_blocked=policy), exposures=2,
                          history=False, seed=0, random_starts=True, progress=False)
        results[policy] = [r["subgoal_success"] for r in record.rows]
        env.close()
    assert all(all(row) for row in results["auto"]), results["auto"]
    if "Manipulator" in env_id:
        assert all(results["stop"][0]) and not results["stop"][1][9], results["stop"]
    else:
        assert all(all(row) for row in results["stop"]), results["stop"]


def test_analytic_mechanism_plans_with_the_robots_own_footprints_by_a_table_edge():
    """Green must drive 14 cm to 3.4 cm from the table's edge.  The 8 x 5 cm block green
    stands for does not fit there at its heading, so the plan with the demonstration's
    footprints stops 0.9 cm short (outside the 1 cm tolerance once the controller's own error
    adds); the robot (4 cm) fits, and the mechanism plans with its footprints instead."""
    from alice_gym.core.solver import solve

    e = gym.make("Jabberwocky-Robots-v0", scenario="report-run1", granularity="fine").unwrapped
    start = np.array([[0.19758, 0.24357, -2.17346], [0.32591, 0.17722, -2.14799],
                      [0.12353, 0.16249, -2.09383]])
    e.reset(seed=0, options={"imitator_start": start})
    sit = situation(e, k=7, max_steps=100)
    np.testing.assert_allclose(sit.targets[1, :2], [0.4659, 0.1773], atol=2e-4)
    sg = e.subgoals
    local = dataclasses.replace(sg, frames=sg.frames[[6, 7]], times=sg.times[[6, 7]],
                                poses=sg.poses[[6, 7]])
    mech = generators.AnalyticMechanism()
    with_blocks = solve(local, e.metric_spec, e.embodiment.object_poses(), e.workspace,
                        on_blocked=mech.blocked_policy(e.embodiment), footprints=e.footprints)
    assert with_blocks.info["blocked_moves"] == 1
    actions = mech.propose(e, sit)
    poses, fault = rollout_poses(e, sit, actions)
    assert not fault
    pos_err = np.hypot(*(poses[-1][:, :2] - sit.targets[:, :2]).T)
    assert pos_err.max() <= e.position_tolerance, pos_err
    e.close()
