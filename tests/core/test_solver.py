"""The analytic solver and the recipe format."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from alice_gym.core.errors import ConfigurationError, RecipeError, WorkspaceError
from alice_gym.core.metrics import parse_metrics
from alice_gym.core.recipe import Recipe
from alice_gym.core.solver import solve, solve_order
from alice_gym.core.types import Subgoals
from alice_gym.core.workspace import Workspace, configuration_problems, default_footprint

OBJECTS = ("red", "green", "blue")
SIZES = np.array([default_footprint(o) for o in OBJECTS])
MODEL = np.array(
    [
        [[0.10, 0.40, 0.0], [0.25, 0.40, 0.0], [0.40, 0.40, 0.0]],
        [[0.10, 0.30, 0.5], [0.25, 0.40, 0.0], [0.40, 0.40, 0.0]],
        [[0.10, 0.30, 0.5], [0.30, 0.40, 0.0], [0.40, 0.25, 0.0]],
    ]
)
START = np.array([[0.15, 0.35, math.pi / 2], [0.25, 0.20, 0.7], [0.40, 0.20, 0.0]])


def _subgoals(model=MODEL):
    return Subgoals(objects=OBJECTS, frames=np.arange(len(model)) * 10,
                    times=np.arange(len(model), dtype=float), poses=model)


def _valid_everywhere(recipe: Recipe, workspace: Workspace | None = None) -> bool:
    """Every way-point of every object, with the others where they are at that moment.

    Objects move one at a time in the recipe's ``order``.
    """
    workspace = workspace or Workspace()
    current = recipe.start.copy()
    order = [recipe.objects.index(o) for o in recipe.order]
    assert sorted(order) == list(range(len(recipe.objects)))
    for k in range(len(recipe)):
        for i in order:
            for w in recipe.paths[k][i]:
                conf = current.copy()
                conf[i] = w
                if configuration_problems(conf, SIZES, OBJECTS, workspace):
                    return False
            current[i] = recipe.achieved[k, i]
    return True


def test_relative_displacement_and_rotation_follow_the_model():
    r = solve(_subgoals(), "relative_displacement+rotation", START)
    # sub-goal 0 is a no-op under relative metrics
    np.testing.assert_allclose(r.achieved[0], START)
    # red moves by the model's (0, -0.1) and rotates by 0.5 rad
    np.testing.assert_allclose(r.achieved[1, 0], START[0] + [0.0, -0.1, 0.5])
    np.testing.assert_allclose(r.achieved[2, 1], START[1] + [0.05, 0.0, 0.0])
    np.testing.assert_allclose(r.residuals, 0.0, atol=1e-12)
    assert _valid_everywhere(r)


def test_absolute_displacement_makes_the_initial_adjustment():
    r = solve(_subgoals(), "absolute_displacement+orientation", START, on_blocked="plan")
    np.testing.assert_allclose(r.targets[0], MODEL[0])
    np.testing.assert_allclose(r.achieved[-1], MODEL[-1], atol=1e-9)
    assert _valid_everywhere(r)


def test_stop_policy_blocks_at_the_table_edge_with_residual():
    start = START.copy()
    start[2] = [0.44, 0.05, 0.0]  # blue near the bottom-right corner; its model move is 0.15 down
    model = MODEL.copy()
    model[2, 2] = [0.40, 0.25, 0.0]
    r = solve(_subgoals(model), "relative_displacement", start, on_blocked="stop")
    # blue's target would be y = 0.05 - 0.15 < 0: it stops at the edge (half width 0.025)
    assert r.targets[2, 2, 1] == pytest.approx(-0.10)
    assert r.achieved[2, 2, 1] == pytest.approx(0.025, abs=1e-3)
    assert r.residuals[2, 2] == pytest.approx(0.125, abs=1e-3)
    assert r.info["blocked_moves"] == 1
    assert _valid_everywhere(r)


def test_relative_position_solved_after_the_others():
    spec = parse_metrics("red=relative_position,green=relative_displacement,blue=relative_displacement", OBJECTS)
    assert solve_order(spec) == [1, 2, 0]


def test_recipe_json_round_trip_is_exact(tmp_path):
    r = solve(_subgoals(), "red=absolute_displacement+orientation,green=relative_displacement,"
              "blue=relative_position", START, on_blocked="plan")
    path = tmp_path / "recipe.json"
    r.to_json(path)
    back = Recipe.from_json(path)
    assert back == r
    data = json.loads(path.read_text())
    assert data["format"] == "alice-gym/recipe" and data["version"] == 1
    assert set(data["subgoals"][0]) == {"frame", "targets", "achieved", "paths", "residuals"}
    # a string works as well as a path
    assert Recipe.from_json(r.to_json()) == r


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d.update(format="other"), "format"),
        (lambda d: d.update(version=99), "version"),
        (lambda d: d.pop("subgoals"), "malformed"),
        (lambda d: d["subgoals"][0]["targets"].pop("red"), "malformed"),
    ],
)
def test_recipe_bad_files(tmp_path, mutate, match):
    data = solve(_subgoals(), "relative_displacement", START).to_dict()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(RecipeError, match=match):
        Recipe.from_json(path)


def test_recipe_invalid_json_names_file_and_line(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{\n "format": \n')
    with pytest.raises(RecipeError, match=r"broken.json:\d+"):
        Recipe.from_json(path)


def test_bad_arguments():
    with pytest.raises(ConfigurationError, match="'stop', 'clamp' or 'plan'"):
        solve(_subgoals(), "relative_displacement", START, on_blocked="fly")
    overlapping = START.copy()
    overlapping[1] = overlapping[0]
    with pytest.raises(WorkspaceError, match="overlap"):
        solve(_subgoals(), "relative_displacement", overlapping)
    with pytest.raises(WorkspaceError, match="outside"):
        solve(_subgoals(), "relative_displacement", START + [0.3, 0.0, 0.0])


_pose = st.tuples(st.floats(0.0, 0.5), st.floats(0.0, 0.5), st.floats(-math.pi, math.pi))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.lists(_pose, min_size=3, max_size=3), min_size=2, max_size=4),
    st.lists(_pose, min_size=3, max_size=3),
    st.sampled_from(["relative_displacement+rotation", "absolute_displacement+orientation",
                     "relative_position", "red=relative_position,*=mirror_displacement+mirror_rotation"]),
    st.sampled_from(["stop", "clamp", "plan"]),
)
def test_no_recipe_ever_overlaps_or_leaves_the_table(model, start, metrics, policy):
    start = np.array(start)
    if configuration_problems(start, SIZES, OBJECTS, Workspace()):
        return
    model = np.array(model)
    r = solve(_subgoals(model), metrics, start, on_blocked=policy)
    assert _valid_everywhere(r)
    assert np.all(np.isfinite(r.targets)) and np.all(r.residuals >= 0)


def test_bad_footprints_are_configuration_errors():
    with pytest.raises(ConfigurationError, match="footprints"):
        solve(_subgoals(), "relative_displacement", START, footprints=[[0.1, 0.1]])
    with pytest.raises(ConfigurationError, match="positive"):
        solve(_subgoals(), "relative_displacement", START, footprints=-SIZES)


def test_search_order_moves_the_occupier_first():
    """order="search": red's target is where green starts; the dependency order (red first)
    is blocked, the search moves green away first and then red, unblocked."""
    model = np.array([
        [[0.10, 0.25, 0.0], [0.25, 0.25, 0.0], [0.40, 0.10, 0.0]],
        [[0.25, 0.25, 0.0], [0.25, 0.40, 0.0], [0.40, 0.10, 0.0]],
    ])
    start = model[0].copy()
    plain = solve(_subgoals(model), "relative_displacement", start)
    found = solve(_subgoals(model), "relative_displacement", start, order="search")
    assert plain.order == OBJECTS and plain.info["blocked_moves"] >= 1
    assert found.order == ("green", "red", "blue") and found.info["blocked_moves"] == 0
    np.testing.assert_allclose(found.achieved[-1, :, :2], model[1, :, :2], atol=1e-9)
    assert float(np.max(found.residuals)) < 1e-9 < float(np.max(plain.residuals))
    assert _valid_everywhere(found)
    with pytest.raises(ConfigurationError, match="'dependency', 'objects' or 'search'"):
        solve(_subgoals(model), "relative_displacement", start, order="random")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.lists(_pose, min_size=3, max_size=3), min_size=2, max_size=3),
    st.lists(_pose, min_size=3, max_size=3),
    st.sampled_from(["relative_displacement+rotation", "absolute_displacement",
                     "red=relative_position,*=relative_displacement"]),
    st.sampled_from(["stop", "clamp"]),
)
def test_search_never_blocks_more_and_changes_nothing_unblocked(model, start, metrics, policy):
    start = np.array(start)
    if configuration_problems(start, SIZES, OBJECTS, Workspace()):
        return
    sg = _subgoals(np.array(model))
    plain = solve(sg, metrics, start, on_blocked=policy)
    found = solve(sg, metrics, start, on_blocked=policy, order="search")
    assert _valid_everywhere(found)
    assert found.info["blocked_moves"] <= plain.info["blocked_moves"]
    if plain.info["blocked_moves"] == 0:
        assert found.order == plain.order
        np.testing.assert_array_equal(found.achieved, plain.achieved)
    if "red=relative_position" in metrics:  # relative-position objects stay last
        assert found.order[-1] == "red"
