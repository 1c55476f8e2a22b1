"""The report's two experiments (section 10) end to end through the analytic path.

Numeric checks of what section 10 says happens, on the bundled scenarios.
"""

from __future__ import annotations

import numpy as np
import pytest

import alice_gym
from alice_gym.core.angles import angle_diff


def _angles(a, b, c):
    """Interior angles at A, B, C of triangle ABC, and the sign of its orientation."""
    def ang(p, q, r):
        u, v = q - p, r - p
        return np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1))

    cross = (b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0]
    return np.array([ang(a, b, c), ang(b, c, a), ang(c, a, b)]), np.sign(cross)


def _solve(run, spec, granularity=None, on_blocked="stop"):
    sc = alice_gym.scenarios.load(run)
    sg = alice_gym.extract_subgoals(sc.demonstration, granularity=granularity or sc.granularity)
    recipe = alice_gym.solve(sg, spec, sc.imitator_start, sc.workspace, on_blocked=on_blocked)
    return sc, sg, recipe


# ---------------------------------------------------------------- run 1 (10.1)
@pytest.mark.parametrize("spec", alice_gym.scenarios.load("report-run1").metrics)
def test_run1_every_combination_is_met_exactly(spec):
    _, _, recipe = _solve("report-run1", spec)
    assert recipe.residuals.max() < 1e-9
    assert recipe.info["blocked_moves"] == 0


def test_run1_absolute_displacement_matches_the_model_positions():
    sc, sg, r = _solve("report-run1", "absolute_displacement")
    # an initial adjustment to the model's initial positions, then the model's positions
    np.testing.assert_allclose(r.achieved[..., :2], sg.poses[..., :2], atol=1e-12)
    assert np.linalg.norm(r.achieved[0, :, :2] - sc.imitator_start[:, :2]) > 0.05


def test_run1_relative_displacement_translates_the_model_paths():
    sc, sg, r = _solve("report-run1", "relative_displacement")
    np.testing.assert_allclose(r.achieved[..., :2] - sc.imitator_start[None, :, :2],
                               sg.poses[..., :2] - sg.poses[0:1, :, :2], atol=1e-12)
    # no angular metric: the blocks keep their initial orientation (report 10.1)
    np.testing.assert_allclose(r.achieved[..., 2], np.broadcast_to(sc.imitator_start[:, 2],
                                                                    r.achieved[..., 2].shape))


def test_run1_rotation_offsets_and_orientation_aligns():
    sc, sg, r = _solve("report-run1", "relative_displacement+rotation")
    rot_model = angle_diff(sg.poses[..., 2], sg.poses[0:1, :, 2])
    rot_imit = angle_diff(r.achieved[..., 2], sc.imitator_start[None, :, 2])
    np.testing.assert_allclose(rot_imit, rot_model, atol=1e-9)
    # red starts at a right angle to the model's red and stays at a right angle (report 10)
    offset = angle_diff(r.achieved[:, 0, 2], sg.poses[:, 0, 2])
    np.testing.assert_allclose(np.abs(offset), np.pi / 2, atol=0.02)
    _, _, r = _solve("report-run1", "relative_displacement+orientation")
    np.testing.assert_allclose(angle_diff(r.achieved[..., 2], sg.poses[..., 2]), 0.0, atol=1e-9)


def test_run1_relative_position_keeps_the_model_triangle():
    _, sg, r = _solve("report-run1", "relative_position")
    for k in range(len(sg)):
        am, sm = _angles(*sg.poses[k, :, :2])
        ai, si = _angles(*r.achieved[k, :, :2])
        np.testing.assert_allclose(ai, am, atol=1e-6)
        assert si == sm
    # ... which distorts the trajectories relative to the captured ones (report 10.1)
    d_model = sg.poses[-1, :, :2] - sg.poses[0, :, :2]
    d_imit = r.achieved[-1, :, :2] - r.achieved[0, :, :2]
    assert np.abs(d_imit - d_model).max() > 0.005


# ---------------------------------------------------------------- run 2 (10.2)
SPECS2 = alice_gym.scenarios.load("report-run2").metrics


def test_run2_uses_the_three_report_combinations():
    assert SPECS2 == (
        "red=absolute_displacement,green=relative_displacement,blue=relative_position",
        "red=relative_displacement,green=relative_displacement,blue=relative_position",
        "red=relative_position,green=relative_displacement,blue=relative_displacement",
    )


def test_run2_first_combination():
    sc, sg, r = _solve("report-run2", SPECS2[0])
    assert r.residuals.max() < 1e-9
    # red: its final position is the demonstrator's red final position
    np.testing.assert_allclose(r.targets[-1, 0, :2], sg.poses[-1, 0, :2], atol=1e-12)
    np.testing.assert_allclose(r.achieved[-1, 0, :2], sg.poses[-1, 0, :2], atol=1e-12)
    # green: the model's displacement, translated (it starts higher up)
    np.testing.assert_allclose(r.achieved[-1, 1, :2] - sc.imitator_start[1, :2],
                               sg.poses[-1, 1, :2] - sg.poses[0, 1, :2], atol=1e-12)
    # blue: the same triangles, same handedness, at every critical point, including the
    # right triangle and the isosceles one at the last two
    for k in range(len(sg)):
        am, sm = _angles(*sg.poses[k, :, :2])
        ai, si = _angles(*r.achieved[k, :, :2])
        np.testing.assert_allclose(ai, am, atol=1e-6)
        assert si == sm
    # the blue block also moves early on, while the model's blue stays still (report 10.2)
    blue_model_still = np.linalg.norm(sg.poses[1:4, 2, :2] - sg.poses[0, 2, :2], axis=1).max()
    blue_imit_moves = np.linalg.norm(r.achieved[1:4, 2, :2] - r.achieved[0, 2, :2], axis=1).max()
    assert blue_model_still < 0.005 < blue_imit_moves


def test_run2_triangles_of_the_demonstration():
    _, sg, _ = _solve("report-run2", SPECS2[0])
    angles = np.array([_angles(*sg.poses[k, :, :2])[0] for k in range(len(sg))])
    right = np.flatnonzero(np.isclose(angles, np.pi / 2, atol=np.radians(2)).any(axis=1))
    assert right.size  # blue first forms a right triangle ...
    last = angles[-1]
    diffs = np.abs(last[:, None] - last[None, :])[np.triu_indices(3, 1)]
    assert diffs.min() < np.radians(2)  # ... and finally an isosceles one
    assert right.max() < len(sg) - 1


def test_run2_second_combination_red_moves_a_shorter_distance():
    _, sg, r1 = _solve("report-run2", SPECS2[0])
    _, _, r2 = _solve("report-run2", SPECS2[1])
    red1 = np.linalg.norm(r1.achieved[-1, 0, :2] - r1.start[0, :2])
    red2 = np.linalg.norm(r2.achieved[-1, 0, :2] - r2.start[0, :2])
    assert red2 < red1
    np.testing.assert_allclose(r2.achieved[-1, 0, :2] - r2.start[0, :2],
                               sg.poses[-1, 0, :2] - sg.poses[0, 0, :2], atol=1e-12)
    # blue still forms the model's triangles, but along another trajectory
    for k in (len(sg) - 2, len(sg) - 1):
        np.testing.assert_allclose(_angles(*r2.achieved[k, :, :2])[0],
                                   _angles(*sg.poses[k, :, :2])[0], atol=1e-6)
    assert np.abs(r2.achieved[:, 2, :2] - r1.achieved[:, 2, :2]).max() > 0.005


def test_run2_third_combination_in_dependency_order_forms_the_triangles():
    """Our solver moves a relative-position object after the others (module docstring of
    alice_gym.core.solver), so red re-forms the model's triangle at every sub-goal."""
    sc, sg, r = _solve("report-run2", SPECS2[2])
    assert r.residuals.max() < 1e-9
    # blue copies the model's blue trajectory exactly (same start: relative displacement)
    np.testing.assert_allclose(sc.imitator_start[2], sg.poses[0, 2], atol=0.01)
    np.testing.assert_allclose(r.achieved[:, 2, :2] - r.start[2, :2],
                               sg.poses[:, 2, :2] - sg.poses[0, 2, :2], atol=1e-12)
    # red moves more than once to keep its relative position (report 10.2)
    red_steps = np.linalg.norm(np.diff(r.achieved[:, 0, :2], axis=0), axis=1)
    assert (red_steps > 1e-4).sum() >= 2
    np.testing.assert_allclose(_angles(*r.achieved[-1, :, :2])[0],
                               _angles(*sg.poses[-1, :, :2])[0], atol=1e-6)


def test_run2_third_combination_in_report_order_does_not_form_the_triangles():
    """With the report's processing order (red, green, blue, each seeing the others where
    they are when its turn comes), red fits its triangle before blue moves: "the same
    right and isosceles triangles will not be formed in the last case" (report 10.2).

    Red catches up at the next sub-goal (the still frame after blue's move), so the
    check is at the sub-goals where blue arrives."""
    sc = alice_gym.scenarios.load("report-run2")
    sg = alice_gym.extract_subgoals(sc.demonstration, granularity=sc.granularity)
    r = alice_gym.solve(sg, SPECS2[2], sc.imitator_start, sc.workspace, order="objects")
    assert r.order == ("red", "green", "blue")
    blue_moved = np.linalg.norm(np.diff(sg.poses[:, 2, :2], axis=0), axis=1) > 0.01
    arrivals = np.flatnonzero(blue_moved) + 1
    assert len(arrivals) == 2  # the right-triangle point, then the isosceles point
    for k in arrivals:
        gap = np.abs(_angles(*r.achieved[k, :, :2])[0] - _angles(*sg.poses[k, :, :2])[0])
        assert gap.max() > np.radians(3)
    # while the first combination (blue, solved last either way) still forms them
    r1 = alice_gym.solve(sg, SPECS2[0], sc.imitator_start, sc.workspace, order="objects")
    for k in arrivals:
        np.testing.assert_allclose(_angles(*r1.achieved[k, :, :2])[0],
                                   _angles(*sg.poses[k, :, :2])[0], atol=1e-6)
