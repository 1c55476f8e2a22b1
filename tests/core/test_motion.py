"""Collision-checked motion of one block (alice_gym.core.motion)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from alice_gym.core.errors import ConfigurationError
from alice_gym.core.motion import Obstacles, move_object, segment_poses
from alice_gym.core.workspace import Workspace, configuration_problems

WS = Workspace()
BLOCK = np.array([0.08, 0.05])
WALL = ([[0.25, 0.25, 0.0]], [[0.10, 0.08]])


def _path_valid(path, size, obs_poses, obs_sizes):
    poses = np.vstack([np.asarray(obs_poses).reshape(-1, 3)])
    for w in path:
        conf = np.vstack([poses, w[None]])
        sizes = np.vstack([np.asarray(obs_sizes).reshape(-1, 2), size[None]])
        names = [f"o{j}" for j in range(len(conf))]
        if configuration_problems(conf, sizes, names, WS):
            return False
    return True


def test_free_move_reaches_target_exactly():
    obs = Obstacles(*WALL, WS)
    for policy in ("stop", "clamp", "plan"):
        m = move_object([0.05, 0.05, 0.0], [0.15, 0.10, 0.5], BLOCK, obs, policy)
        assert not m.blocked
        np.testing.assert_array_equal(m.achieved, [0.15, 0.10, 0.5])
        assert len(m.path) == 2


def test_stop_halts_at_contact():
    obs = Obstacles(*WALL, WS)
    m = move_object([0.05, 0.25, 0.0], [0.45, 0.25, 0.0], BLOCK, obs, "stop")
    assert m.blocked
    # contact: the moving block's right edge (x + 0.04) meets the wall's left edge (0.20)
    assert m.achieved[0] == pytest.approx(0.16, abs=2e-4)
    assert m.achieved[0] + 0.04 <= 0.20 + 1e-6
    assert _path_valid(m.path, BLOCK, *WALL)


def test_clamp_passes_over_obstacle_to_free_target():
    obs = Obstacles(*WALL, WS)
    m = move_object([0.05, 0.25, 0.0], [0.45, 0.25, 0.0], BLOCK, obs, "clamp")
    assert not m.blocked
    np.testing.assert_allclose(m.achieved, [0.45, 0.25, 0.0])
    # target occupied by the wall: the free pose on the segment nearest the target
    m = move_object([0.45, 0.25, 0.0], [0.27, 0.25, 0.0], BLOCK, obs, "clamp")
    assert m.blocked and m.achieved[0] == pytest.approx(0.34, abs=2e-4)
    # target free but beyond the wall, and the segment's far part free: hop over it
    m = move_object([0.05, 0.25, 0.0], [0.40, 0.25, 0.0], BLOCK, obs, "clamp")
    assert not m.blocked and m.achieved[0] == pytest.approx(0.40)
    assert _path_valid(m.path, BLOCK, *WALL)


def test_plan_goes_around_and_every_segment_is_free():
    obs = Obstacles(*WALL, WS)
    m = move_object([0.05, 0.25, 0.0], [0.45, 0.25, 0.3], BLOCK, obs, "plan")
    assert not m.blocked
    np.testing.assert_allclose(m.achieved, [0.45, 0.25, 0.3], atol=1e-12)
    assert len(m.path) > 2
    for a, b in zip(m.path[:-1], m.path[1:]):
        s = np.linspace(0, 1, 200)
        for w in segment_poses(a, b, s):
            assert _path_valid([w], BLOCK, *WALL)


def test_plan_off_table_target_goes_to_nearest_reachable():
    obs = Obstacles(*WALL, WS)
    m = move_object([0.05, 0.25, 0.0], [0.60, 0.25, 0.0], BLOCK, obs, "plan")
    assert m.blocked
    assert m.achieved[0] == pytest.approx(0.46, abs=1e-3)  # the right edge minus half a length
    assert _path_valid(m.path, BLOCK, *WALL)


def test_stop_at_table_edge():
    obs = Obstacles(np.empty((0, 3)), np.empty((0, 2)), WS)
    m = move_object([0.25, 0.25, 0.0], [0.25, 0.60, 0.0], BLOCK, obs, "stop")
    assert m.blocked and m.achieved[1] == pytest.approx(0.475, abs=2e-4)


def test_unknown_policy():
    obs = Obstacles(*WALL, WS)
    with pytest.raises(ConfigurationError, match="'stop', 'clamp' or 'plan'"):
        move_object([0.05, 0.05, 0], [0.1, 0.1, 0], BLOCK, obs, "teleport")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.tuples(st.floats(0.06, 0.44), st.floats(0.06, 0.44), st.floats(-3.1, 3.1)),
             min_size=1, max_size=3),
    st.tuples(st.floats(-0.1, 0.6), st.floats(-0.1, 0.6), st.floats(-math.pi, math.pi)),
    st.sampled_from(["stop", "clamp", "plan"]),
)
def test_any_policy_never_overlaps_or_leaves_table(obstacles, target, policy):
    start = np.array([0.06, 0.06, 0.0])
    obs_p = np.array(obstacles)
    obs_s = np.tile([0.08, 0.05], (len(obs_p), 1))
    names = [f"o{j}" for j in range(len(obs_p) + 1)]
    conf = np.vstack([obs_p, start[None]])
    sizes = np.vstack([obs_s, BLOCK[None]])
    if configuration_problems(conf, sizes, names, WS):
        return  # start not valid: nothing to test
    m = move_object(start, target, BLOCK, Obstacles(obs_p, obs_s, WS), policy)
    assert _path_valid(m.path, BLOCK, obs_p, obs_s)
    np.testing.assert_array_equal(m.path[-1], m.achieved)
    np.testing.assert_array_equal(m.path[0], start)
