"""Tests of the three-robots-as-objects embodiment (report 9.4.1) and its controller."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from alice_gym.bodies.robots.embodiment import (
    ORIENTATION_TOLERANCE,
    REACH_TOLERANCE,
    RobotsEmbodiment,
)
from alice_gym.core.errors import ConfigurationError, InputError
from alice_gym.core.recipe import Recipe
from alice_gym.core.workspace import footprint_corners

OBJECTS = ("red", "green", "blue")
START = np.array([[0.10, 0.10, 0.0], [0.25, 0.10, 0.5], [0.40, 0.10, 1.0]])


def make_recipe(start: np.ndarray, achieved: np.ndarray, points: int = 4) -> Recipe:
    """A hand-built recipe with straight paths of ``points`` way-points per sub-goal."""
    start = np.asarray(start, dtype=float)
    achieved = np.asarray(achieved, dtype=float)
    paths = []
    prev = start
    for k in range(len(achieved)):
        paths.append(tuple(np.linspace(prev[i], achieved[k, i], points) for i in range(3)))
        prev = achieved[k]
    return Recipe(
        objects=OBJECTS,
        metrics="absolute_displacement",
        granularity="fine",
        frames=np.arange(len(achieved)),
        start=start,
        targets=achieved.copy(),
        achieved=achieved,
        paths=tuple(paths),
        residuals=np.zeros(achieved.shape[:2]),
    )


RECIPE = make_recipe(
    START,
    np.array(
        [
            [[0.10, 0.30, 0.3], [0.25, 0.10, 0.5], [0.40, 0.20, 1.2]],
            [[0.20, 0.40, 0.6], [0.30, 0.25, -0.5], [0.40, 0.20, 1.2]],
            [[0.10, 0.40, 0.9], [0.30, 0.40, -1.0], [0.25, 0.25, 2.5]],
        ]
    ),
)


def run(emb: RobotsEmbodiment, controller, limit: int = 5000) -> int:
    """Execute a controller to the end; returns the number of steps."""
    steps = 0
    while (action := controller.act(emb)) is not None:
        emb.step(action)
        steps += 1
        assert steps < limit
        assert emb.fault() is None
    return steps


def min_clearance_overlap(emb: RobotsEmbodiment) -> float:
    """Largest pairwise overlap area (m^2) of the robots' squares."""
    poses = emb.object_poses()
    size = (emb.robot_size, emb.robot_size)
    polys = [Polygon(footprint_corners(p, size)) for p in poses]
    worst = 0.0
    for i in range(len(polys)):
        for j in range(i + 1, len(polys)):
            worst = max(worst, polys[i].intersection(polys[j]).area)
    return worst


def test_reset_places_robots_exactly_and_at_rest():
    emb = RobotsEmbodiment()
    emb.reset(START)
    np.testing.assert_array_equal(emb.object_poses(), START)
    prop = emb.proprioception()
    assert prop.shape == (18,)
    np.testing.assert_array_equal(prop.reshape(3, 6)[:, :3], START)
    np.testing.assert_array_equal(prop.reshape(3, 6)[:, 3:], 0.0)
    low, high = emb.proprioception_bounds
    assert np.all(np.isfinite(low)) and np.all(np.isfinite(high))
    assert np.all(low <= prop) and np.all(prop <= high)
    assert emb.action_low.shape == (6,) and np.all(emb.action_high == 1.0)
    assert emb.aspects == frozenset({"displacement"})
    with pytest.raises(ConfigurationError, match="does not fit"):
        emb.reset(np.array([[0.01, 0.1, 0.0], [0.25, 0.1, 0.0], [0.4, 0.1, 0.0]]))


def test_wheel_speed_limits_are_real():
    emb = RobotsEmbodiment()
    emb.reset(np.array([[0.05, 0.25, 0.0], [0.25, 0.40, 0.0], [0.40, 0.10, 0.0]]))
    # way beyond the limit: clipped to +-1
    action = np.array([5.0, 5.0, -1.0, 1.0, 1.0, -1.0], dtype=np.float32)
    for _ in range(4):  # accelerate (finite traction)
        emb.step(action)
    p0 = emb.object_poses()
    steps = 20
    for _ in range(steps):
        emb.step(action)
    p1 = emb.object_poses()
    t = steps * emb.control_dt
    speed = math.hypot(*(p1[0, :2] - p0[0, :2])) / t
    assert speed == pytest.approx(emb.max_wheel_speed, rel=1e-9)
    turn = float(emb.bodies[1].angle)  # unwrapped angle
    omega_max = 2 * emb.max_wheel_speed / emb.wheel_base
    assert turn == pytest.approx(omega_max * (steps + 4) * emb.control_dt, rel=1e-9)
    assert emb.bodies[2].angular_velocity == pytest.approx(-omega_max)
    # turning on the spot does not translate
    np.testing.assert_allclose(p1[1:, :2], p0[1:, :2], atol=1e-12)
    prop = emb.proprioception().reshape(3, 6)
    assert math.hypot(prop[0, 3], prop[0, 4]) == pytest.approx(emb.max_wheel_speed)


def test_driving_into_an_edge_stops_there():
    emb = RobotsEmbodiment()
    emb.reset(np.array([[0.25, 0.25, 0.0], [0.25, 0.10, -math.pi / 2], [0.1, 0.4, 2.5]]))
    action = np.ones(6, dtype=np.float32)
    for _ in range(200):  # 30 m of driving: far more than the table
        emb.step(action)
        assert emb.fault() is None
        poses = emb.object_poses()
        half = emb.robot_size / 2
        for pose in poses:
            corners = footprint_corners(pose, (emb.robot_size, emb.robot_size))
            assert np.all(corners >= -1e-3) and np.all(corners <= 0.5 + 1e-3)
        assert np.all(poses[:, :2] >= half - 1e-3) and np.all(poses[:, :2] <= 0.5 - half + 1e-3)
    poses = emb.object_poses()
    assert poses[0, 0] == pytest.approx(0.5 - emb.robot_size / 2, abs=1e-3)
    assert poses[1, 1] == pytest.approx(emb.robot_size / 2, abs=1e-3)


def test_robots_collide_without_interpenetration():
    emb = RobotsEmbodiment()
    # red drives into a braked green, head on; blue drives into green from the side
    emb.reset(np.array([[0.10, 0.25, 0.0], [0.25, 0.25, 0.3], [0.25, 0.45, -math.pi / 2]]))
    action = np.array([1, 1, 0, 0, 1, 1], dtype=np.float32)
    worst = 0.0
    for _ in range(150):
        emb.step(action)
        worst = max(worst, min_clearance_overlap(emb))
        assert emb.fault() is None
    # contact overlap limited to pymunk's slop: well under 1 mm x 4 cm
    assert worst < 0.001 * emb.robot_size
    poses = emb.object_poses()
    assert math.hypot(*(poses[0, :2] - poses[1, :2])) >= emb.robot_size - 1e-3


@pytest.mark.parametrize("synchronised", [True, False])
def test_controller_reaches_every_subgoal(synchronised):
    emb = RobotsEmbodiment(synchronised=synchronised)
    emb.reset(RECIPE.start)
    commands = emb.commands(RECIPE)
    assert commands["synchronised"] is synchronised
    json.dumps(commands, allow_nan=False)
    for name, wps in commands["robots"].items():
        i = OBJECTS.index(name)
        assert len(wps) == sum(len(RECIPE.paths[k][i]) for k in range(3))
        finals = [
            w for j, w in enumerate(wps) if j == len(wps) - 1 or wps[j + 1]["subgoal"] != w["subgoal"]
        ]
        np.testing.assert_array_equal([f["xy"] for f in finals], RECIPE.achieved[:, i, :2])
        assert all(w["theta"] is None for w in wps)
    controller = emb.controller(commands)
    steps = run(emb, controller)
    assert controller.done and controller.failure is None
    assert controller.act(emb) is None
    err = np.hypot(*(controller.reached[..., :2] - RECIPE.achieved[..., :2]).transpose(2, 0, 1))
    assert np.all(err <= REACH_TOLERANCE + 1e-12)  # 2 mm, far inside the 1 cm requirement
    final = np.hypot(*(emb.object_poses()[:, :2] - RECIPE.achieved[-1, :, :2]).T)
    assert np.all(final < 3e-3)
    assert steps > 10
    # controller reset restarts from the first command
    emb.reset(RECIPE.start)
    controller.reset()
    assert not controller.done
    assert run(emb, controller) == steps


def test_synchronised_mode_waits_for_all_robots():
    emb = RobotsEmbodiment(synchronised=True)
    emb.reset(RECIPE.start)
    controller = emb.controller(emb.commands(RECIPE))
    run(emb, controller)
    finish = {(i, k): s for s, i, k, ev in controller.events if ev == "finish"}
    start = {(i, k): s for s, i, k, ev in controller.events if ev == "start"}
    assert len(finish) == 9 and len(start) == 9
    steps, trail = emb.trails()
    for k in range(2):
        all_done = max(finish[(i, k)] for i in range(3))
        assert min(start[(i, k + 1)] for i in range(3)) >= all_done
        # from the trails: no robot leaves its sub-goal k position before all are done
        for i in range(3):
            after = (steps >= finish[(i, k)]) & (steps <= all_done)
            dist = np.hypot(*(trail[after, i] - RECIPE.achieved[k, i, :2]).T)
            assert np.all(dist <= REACH_TOLERANCE + 1e-9)
    # independent mode does not wait: somebody starts sub-goal 1 before all finished 0
    emb2 = RobotsEmbodiment(synchronised=False)
    emb2.reset(RECIPE.start)
    c2 = emb2.controller(emb2.commands(RECIPE))
    run(emb2, c2)
    f2 = {(i, k): s for s, i, k, ev in c2.events if ev == "finish"}
    s2 = {(i, k): s for s, i, k, ev in c2.events if ev == "start"}
    assert min(s2[(i, 1)] for i in range(3)) < max(f2[(i, 0)] for i in range(3))


def test_match_orientation_turns_on_the_spot():
    emb = RobotsEmbodiment(match_orientation=True)
    assert emb.aspects == frozenset({"displacement", "orientation"})
    emb.reset(RECIPE.start)
    commands = emb.commands(RECIPE)
    thetas = [w["theta"] for w in commands["robots"]["red"]]
    assert sum(t is not None for t in thetas) == 3
    controller = emb.controller(commands)
    run(emb, controller)
    diff = np.remainder(controller.reached[..., 2] - RECIPE.achieved[..., 2] + np.pi, 2 * np.pi)
    assert np.all(np.abs(diff - np.pi) <= ORIENTATION_TOLERANCE + 1e-9)
    assert np.all(np.abs(diff - np.pi) < math.radians(5))
    err = np.hypot(*(controller.reached[..., :2] - RECIPE.achieved[..., :2]).transpose(2, 0, 1))
    assert np.all(err <= REACH_TOLERANCE + 1e-12)


def test_head_on_swap_and_standing_robot_do_not_deadlock():
    start = np.array([[0.1, 0.25, 0.0], [0.4, 0.25, 0.0], [0.25, 0.1, 0.0]])
    achieved = np.array(
        [
            [[0.4, 0.25, 0.0], [0.1, 0.25, 0.0], [0.25, 0.1, 0.0]],
            [[0.4, 0.05, 0.0], [0.1, 0.25, 0.0], [0.25, 0.1, 0.0]],
            [[0.1, 0.1, 0.0], [0.1, 0.4, 0.0], [0.25, 0.1, 0.0]],
        ]
    )
    recipe = make_recipe(start, achieved, points=2)
    for sync in (True, False):
        emb = RobotsEmbodiment()
        emb.reset(start)
        controller = emb.controller(emb.commands(recipe, synchronised=sync))
        run(emb, controller)
        assert controller.failure is None
        err = np.hypot(*(controller.reached[..., :2] - achieved[..., :2]).transpose(2, 0, 1))
        assert np.all(err <= REACH_TOLERANCE + 1e-12)


def test_angular_metrics_rejected_without_match_orientation():
    emb = RobotsEmbodiment()
    emb.check_metrics_aspects(False)
    with pytest.raises(ConfigurationError, match=r"cannot match orientation while moving"):
        emb.check_metrics_aspects(True)
    with pytest.raises(ConfigurationError, match="match_orientation=True"):
        emb.check_aspects({"displacement", "orientation"})
    RobotsEmbodiment(match_orientation=True).check_metrics_aspects(True)
    with pytest.raises(ConfigurationError, match="unknown aspect"):
        emb.check_aspects({"colour"})


def test_get_state_set_state_bit_identical_continuation():
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, size=(300, 6)).astype(np.float32)
    emb = RobotsEmbodiment()
    emb.reset(np.array([[0.2, 0.25, 0.0], [0.26, 0.25, 1.0], [0.05, 0.05, 2.0]]))
    for a in actions[:100]:  # robots touch each other and the edges by now
        emb.step(a)
    state = emb.get_state()
    cont = []
    for a in actions[100:]:
        emb.step(a)
        cont.append(emb.proprioception())
    end = emb.get_state(canonicalise=False)
    # restore in the same instance and in a fresh one
    for target in (emb, RobotsEmbodiment()):
        target.set_state(state)
        again = []
        for a in actions[100:]:
            target.step(a)
            again.append(target.proprioception())
        np.testing.assert_array_equal(np.array(again), np.array(cont))
        assert target.step_count == end["step_count"]
        np.testing.assert_array_equal(target.trails()[1], emb.trails()[1])
    # the snapshot is a copy
    state["positions"][0, 0] = 123.0
    assert emb.object_poses()[0, 0] != 123.0
    with pytest.raises(InputError, match="snapshot is of robots"):
        RobotsEmbodiment(objects=("a", "b", "c")).set_state(state)


def test_same_actions_same_poses_from_reset():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(200, 6)).astype(np.float32)
    runs = []
    for _ in range(2):
        emb = RobotsEmbodiment()
        emb.reset(START)
        for a in actions:
            emb.step(a)
        runs.append(emb.get_state(canonicalise=False)["positions"])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_render_and_trails():
    emb = RobotsEmbodiment()
    emb.reset(START)
    blank = emb.render(200, 160)
    assert blank.shape == (160, 200, 3) and blank.dtype == np.uint8
    assert blank.std() > 0
    action = np.array([1.0, 0.8, 0.6, 1.0, 1.0, 1.0], dtype=np.float32)
    for _ in range(25):
        emb.step(action)
    steps, trail = emb.trails()
    assert trail.shape == (26, 3, 2) and steps[0] == 0 and steps[-1] == 25
    np.testing.assert_array_equal(trail[0], START[:, :2])
    img = emb.render(200, 200)
    assert img.shape == (200, 200, 3)
    # the red robot's start square is now covered by its (lighter red) trail
    scale = (200 - 8) / 0.5
    x0, y0 = round(4 + 0.1 * scale), round(200 - 4 - 0.1 * scale)
    patch = img[y0 - 2 : y0 + 3, x0 - 2 : x0 + 3].reshape(-1, 3).astype(int)
    assert np.any((patch[:, 0] > patch[:, 1] + 40) & (patch[:, 0] > patch[:, 2] + 40))
    blank2 = RobotsEmbodiment()
    blank2.reset(START)
    assert not np.array_equal(img, blank2.render(200, 200))


def test_trail_buffer_is_bounded():
    emb = RobotsEmbodiment(trail_length=16)
    emb.reset(START)
    for _ in range(40):
        emb.step(np.zeros(6, dtype=np.float32))
    steps, trail = emb.trails()
    assert trail.shape == (16, 3, 2)
    np.testing.assert_array_equal(steps, np.arange(25, 41))


def test_fault_on_nan_and_tunnelling():
    emb = RobotsEmbodiment()
    emb.reset(START)
    assert emb.fault() is None
    emb.bodies[1].position = (float("nan"), 0.2)
    assert "non-finite" in emb.fault() and "green" in emb.fault()
    emb.reset(START)
    emb.bodies[0].position = (-0.05, 0.2)
    assert "edge" in emb.fault() and "red" in emb.fault()


def test_configuration_errors():
    with pytest.raises(ConfigurationError, match="tunnel"):
        RobotsEmbodiment(substeps=1, control_dt=0.2)
    with pytest.raises(ConfigurationError, match="unique"):
        RobotsEmbodiment(objects=("red", "red"))
    with pytest.raises(ConfigurationError, match=r"max_wheel_speed.*\(0, 2\] m/s, got 0"):
        RobotsEmbodiment(max_wheel_speed=0)
    emb = RobotsEmbodiment()
    with pytest.raises(ConfigurationError, match="objects"):
        emb.commands(make_recipe(START, RECIPE.achieved).__class__(
            objects=("a", "b", "c"), metrics="", granularity="fine", frames=np.arange(1),
            start=START, targets=RECIPE.achieved[:1], achieved=RECIPE.achieved[:1],
            paths=RECIPE.paths[:1], residuals=np.zeros((1, 3)),
        ))
    with pytest.raises(ConfigurationError, match="platform"):
        emb.controller({"platform": "manipulator"})
    with pytest.raises(ConfigurationError, match="wheel speeds"):
        emb.step(np.zeros(4, dtype=np.float32))
