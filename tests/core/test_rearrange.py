"""The rearranging planner (alice_gym.core.rearrange): orders, parking, the recipe it returns."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alice_gym.core.metrics import parse_metrics
from alice_gym.core.rearrange import goal_poses, rearrange
from alice_gym.core.workspace import Workspace, configuration_problems

WS = Workspace(0.5, 0.5)
OBJECTS = ("red", "green")
SIZES = np.array([[0.08, 0.05], [0.08, 0.05]])


def _spec(text: str = "absolute_displacement", objects: tuple[str, ...] = OBJECTS):
    return parse_metrics(text, objects)


def _check_steps(recipe, sizes, objects):
    """Every configuration the recipe passes through is on the table with no two blocks
    overlapping."""
    for k in range(len(recipe)):
        assert not configuration_problems(recipe.achieved[k], sizes, objects, WS), k


def test_a_cycle_is_resolved_by_parking_one_block():
    # each block's target is the other's place: no order of two straight moves works
    start = np.array([[0.15, 0.25, 0.0], [0.35, 0.25, 0.0]])
    targets = start[::-1].copy()
    recipe = rearrange(_spec(), start, targets, SIZES, WS, policy="clamp")
    assert recipe.info["parked"] == 1
    assert recipe.info["blocked_moves"] == 0
    assert len(recipe) == 3  # park one, move the other, move the parked one
    np.testing.assert_allclose(recipe.achieved[-1, :, :2], targets[:, :2], atol=1e-9)
    _check_steps(recipe, SIZES, OBJECTS)


def test_an_occupied_target_is_freed_by_ordering_alone():
    # red's target is green's place, green's target is free: green first, no parking
    start = np.array([[0.15, 0.25, 0.0], [0.35, 0.25, 0.0]])
    targets = np.array([[0.35, 0.25, 0.0], [0.35, 0.40, 0.0]])
    recipe = rearrange(_spec(), start, targets, SIZES, WS)
    assert recipe.info == {"blocked_moves": 0, "parked": 0}
    assert [recipe.moves(k) for k in range(len(recipe))] == [[1], [0]]


def test_nothing_to_do_is_one_still_subgoal():
    start = np.array([[0.15, 0.25, 0.0], [0.35, 0.25, 0.0]])
    recipe = rearrange(_spec(), start, start, SIZES, WS)
    assert len(recipe) == 1 and recipe.moves(0) == []


def test_goal_keeps_what_the_metric_ignores():
    spec = _spec("red=absolute_displacement,green=orientation")
    now = np.array([[0.1, 0.1, 0.3], [0.2, 0.2, 0.4]])
    targets = np.array([[0.3, 0.3, 1.0], [0.4, 0.4, -1.0]])
    goal = goal_poses(spec, now, targets)
    np.testing.assert_allclose(goal, [[0.3, 0.3, 0.3], [0.2, 0.2, -1.0]])


def test_a_symmetric_angle_takes_the_nearer_orientation():
    spec = _spec("orientation", ("red",))
    spec = replace(spec, per_object=(replace(spec.per_object[0], symmetric=True),))
    goal = goal_poses(spec, np.array([[0.1, 0.1, 0.0]]), np.array([[0.1, 0.1, np.pi - 0.1]]))
    assert goal[0, 2] == pytest.approx(-0.1)


def test_an_unreachable_target_stays_blocked_not_raised():
    start = np.array([[0.15, 0.25, 0.0], [0.35, 0.25, 0.0]])
    targets = np.array([[0.9, 0.25, 0.0], [0.35, 0.25, 0.0]])  # off the table
    recipe = rearrange(_spec(), start, targets, SIZES, WS)
    assert recipe.info["blocked_moves"] >= 1
    _check_steps(recipe, SIZES, OBJECTS)


_coord = st.floats(0.06, 0.44)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(_coord, _coord), min_size=6, max_size=6))
def test_every_step_is_collision_free(points):
    objects = ("a", "b", "c")
    sizes = np.full((3, 2), 0.05)
    start = np.array([[x, y, 0.0] for x, y in points[:3]])
    targets = np.array([[x, y, 0.0] for x, y in points[3:]])
    if configuration_problems(start, sizes, objects, WS):
        return  # overlapping starts are not a valid problem
    recipe = rearrange(_spec("absolute_displacement", objects), start, targets, sizes, WS)
    _check_steps(recipe, sizes, objects)
    if recipe.info["blocked_moves"] == 0:  # then every block reached its target
        np.testing.assert_allclose(recipe.achieved[-1, :, :2], targets[:, :2], atol=1e-9)
