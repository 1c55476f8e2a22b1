"""Unit tests of alice_gym.core.metrics against the report's equations (section 8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from alice_gym.core.errors import MetricSpecError
from alice_gym.core.metrics import (
    ANGULAR_METRICS,
    DEFAULT_ANGLE_WEIGHT,
    DISPLACEMENT_METRICS,
    METRIC_NAMES,
    EffectContext,
    MetricSpec,
    ObjectMetric,
    Term,
    absolute_displacement,
    metric_value,
    mirror_displacement,
    mirror_rotation,
    orientation,
    parallel_orientation,
    parse_metrics,
    relative_displacement,
    relative_position,
    relative_position_target,
    rotation,
    similarity_transform,
)

RGB = ("red", "green", "blue")


def poses(*rows: tuple[float, float, float]) -> np.ndarray:
    return np.array(rows, dtype=np.float64)


def ctx_from_xy(model_after_xy, imitator_xy, model_before_xy=None, reference_xy=None):
    """Context whose angles are all zero, from lists of (x, y)."""
    ma = np.array([[x, y, 0.0] for x, y in model_after_xy])
    mb = ma.copy() if model_before_xy is None else np.array(
        [[x, y, 0.0] for x, y in model_before_xy])
    ib = np.array([[x, y, 0.0] for x, y in imitator_xy])
    ref = None if reference_xy is None else np.array([[x, y, 0.0] for x, y in reference_xy])
    return EffectContext(mb, ma, ib, ref)


def cross(a, b, c) -> float:
    """(B - A) x (C - A): positive when A, B, C run counter-clockwise."""
    a, b, c = (np.asarray(p, dtype=float) for p in (a, b, c))
    u, v = b - a, c - a
    return float(u[0] * v[1] - u[1] * v[0])


# One sub-goal for three objects, hand-picked numbers.
MB = poses((0.10, 0.20, 0.5), (0.0, 0.0, 3.0), (0.3, -0.1, 0.0))
MA = poses((0.30, 0.25, 1.0), (0.0, 0.0, -3.0), (0.3, -0.1, 0.0))
IB = poses((0.40, 0.10, -0.2), (0.1, 0.1, 3.0), (-0.2, 0.3, 1.0))
CTX = EffectContext(MB, MA, IB)


# ------------------------------------------------------------------- minimisers


def test_absolute_displacement_is_model_after_position():
    # X'_I = X'_M
    np.testing.assert_allclose(absolute_displacement(CTX, 0), [0.30, 0.25])


def test_relative_displacement_adds_model_displacement():
    # X'_I = X_I + (X'_M - X_M) = (0.4 + 0.2, 0.1 + 0.05)
    np.testing.assert_allclose(relative_displacement(CTX, 0), [0.60, 0.15])


def test_mirror_displacement_subtracts_model_displacement():
    # X'_I = X_I - (X'_M - X_M) = (0.4 - 0.2, 0.1 - 0.05)
    np.testing.assert_allclose(mirror_displacement(CTX, 0), [0.20, 0.05])


def test_rotation_adds_model_turn():
    # theta'_I = theta_I + (theta'_M - theta_M) = -0.2 + 0.5
    assert rotation(CTX, 0) == pytest.approx(0.3)


def test_rotation_uses_smallest_model_turn_and_wraps():
    # object 1: the model turns from 3.0 to -3.0, i.e. +(2 pi - 6), not -6.
    turn = 2 * math.pi - 6.0
    assert rotation(CTX, 1) == pytest.approx(float(np.mod(3.0 + turn + math.pi, 2 * math.pi)
                                                   - math.pi))
    assert -math.pi < rotation(CTX, 1) <= math.pi
    assert mirror_rotation(CTX, 1) == pytest.approx(3.0 - turn)


def test_orientation_is_model_after_angle():
    assert orientation(CTX, 0) == pytest.approx(1.0)
    assert orientation(CTX, 1) == pytest.approx(-3.0)


def test_mirror_rotation_subtracts_model_turn():
    # theta'_I = theta_I - (theta'_M - theta_M) = -0.2 - 0.5
    assert mirror_rotation(CTX, 0) == pytest.approx(-0.7)


def test_parallel_orientation_is_feature_angle_wrapped():
    assert parallel_orientation(CTX, 0, math.radians(30)) == pytest.approx(math.pi / 6)
    assert parallel_orientation(CTX, 0) == 0.0
    assert parallel_orientation(CTX, 0, 3 * math.pi) == pytest.approx(math.pi)
    assert parallel_orientation(CTX, 0, -math.pi) == pytest.approx(math.pi)


def test_bad_object_index_raises():
    for bad in (3, -1, 1.5, True):
        with pytest.raises(MetricSpecError):
            absolute_displacement(CTX, bad)


# ---------------------------------------------------------------- relative position


def test_relative_position_worked_triangle():
    # Model: B=(0,0), C=(1,0), A=(0.5,0.5). Imitator: B=(1,1), C=(1,3), i.e. the model's
    # BC rotated by +90 deg, scaled by 2 and moved. A goes to B + 2*rot90(0.5, 0.5) = (0, 2).
    ctx = ctx_from_xy([(0.5, 0.5), (0, 0), (1, 0)], [(9, 9), (1, 1), (1, 3)])
    np.testing.assert_allclose(relative_position(ctx, 0), [0.0, 2.0], atol=1e-12)
    # The triangles have equal angles (report 8.1.1): compare the angle at A.
    def angle_at(a, b, c):
        u, v = np.subtract(b, a), np.subtract(c, a)
        return math.acos(np.dot(u, v) / np.linalg.norm(u) / np.linalg.norm(v))
    a_i = relative_position(ctx, 0)
    assert angle_at(a_i, (1, 1), (1, 3)) == pytest.approx(angle_at((0.5, 0.5), (0, 0), (1, 0)))


def test_relative_position_uses_reference_for_other_objects():
    ctx = ctx_from_xy([(0.5, 0.5), (0, 0), (1, 0)], [(9, 9), (5, 5), (6, 5)],
                      reference_xy=[(7, 7), (1, 1), (1, 3)])
    np.testing.assert_allclose(relative_position(ctx, 0), [0.0, 2.0], atol=1e-12)


def footnote11(a_m, b_m, c_m, b_i, c_i):
    """The report's footnote-11 construction, transcribed literally."""
    a_m, b_m, c_m, b_i, c_i = (np.asarray(p, dtype=float) for p in (a_m, b_m, c_m, b_i, c_i))

    def cos_at(p, q, r):
        u, v = q - p, r - p
        return np.dot(u, v) / np.linalg.norm(u) / np.linalg.norm(v)

    cab, abc, bca = cos_at(a_m, c_m, b_m), cos_at(b_m, a_m, c_m), cos_at(c_m, b_m, a_m)
    bc = np.linalg.norm(c_i - b_i)
    ac = np.sqrt((1 - abc**2) * bc**2 / (1 - cab**2))
    ab = np.sqrt((1 - bca**2) * bc**2 / (1 - cab**2))
    x = (bc**2 - ac**2 + ab**2) / (2 * bc)
    y = np.sqrt((-bc + ac - ab) * (-bc - ac + ab) * (-bc + ac + ab) * (bc + ac + ab)) / (2 * bc)
    phi = np.arctan((c_i[1] - b_i[1]) / (c_i[0] - b_i[0]))
    rot = np.array([[np.cos(phi), np.sin(phi)], [-np.sin(phi), np.cos(phi)]])
    return rot @ np.array([x, y]) + b_i


def test_footnote11_transcription_agrees_when_handedness_is_positive():
    # A left of B->C (counter-clockwise), imitator's BC on the +x axis: footnote is right.
    a_m, b_m, c_m = (0.0, 1.0), (-1.0, 0.0), (1.0, 0.0)
    b_i, c_i = (0.0, 0.0), (2.0, 0.0)
    ours = relative_position_target(a_m, [b_m, c_m], [b_i, c_i])
    np.testing.assert_allclose(footnote11(a_m, b_m, c_m, b_i, c_i), [1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ours, [1.0, 1.0], atol=1e-12)


def test_footnote11_mirror_image_case_ours_keeps_handedness():
    # The model's A lies to the right of B->C (clockwise triangle); the footnote's
    # square root always puts A on the left: the mirror image.
    a_m, b_m, c_m = (0.0, -1.0), (-1.0, 0.0), (1.0, 0.0)
    b_i, c_i = (0.0, 0.0), (2.0, 0.0)
    model_sign = np.sign(cross(a_m, b_m, c_m))
    assert model_sign == -1
    theirs = footnote11(a_m, b_m, c_m, b_i, c_i)
    ours = relative_position_target(a_m, [b_m, c_m], [b_i, c_i])
    np.testing.assert_allclose(theirs, [1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ours, [1.0, -1.0], atol=1e-12)
    assert np.sign(cross(theirs, b_i, c_i)) == -model_sign
    assert np.sign(cross(ours, b_i, c_i)) == model_sign


def test_footnote11_rotation_loses_quadrant_ours_does_not():
    # Imitator's B->C points left (phi from tan^-1 is 0, not pi): the footnote's
    # point is on the wrong side; ours matches the model's handedness.
    a_m, b_m, c_m = (0.0, 1.0), (-1.0, 0.0), (1.0, 0.0)
    b_i, c_i = (0.0, 0.0), (-2.0, 0.0)
    theirs = footnote11(a_m, b_m, c_m, b_i, c_i)
    ours = relative_position_target(a_m, [b_m, c_m], [b_i, c_i])
    np.testing.assert_allclose(ours, [-1.0, -1.0], atol=1e-12)
    assert np.sign(cross(ours, b_i, c_i)) == np.sign(cross(a_m, b_m, c_m)) == 1
    assert np.sign(cross(theirs, b_i, c_i)) == -1


def test_collinear_model_footnote_divides_by_zero_ours_is_finite():
    a_m, b_m, c_m = (0.5, 0.0), (0.0, 0.0), (1.0, 0.0)
    b_i, c_i = (1.0, 1.0), (1.0, 3.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        theirs = footnote11(a_m, b_m, c_m, b_i, c_i)
    assert not np.all(np.isfinite(theirs))
    # A stays on the imitator's line BC at the model's affine ratio.
    np.testing.assert_allclose(relative_position_target(a_m, [b_m, c_m], [b_i, c_i]),
                               [1.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(relative_position_target((2.0, 0.0), [b_m, c_m], [b_i, c_i]),
                               [1.0, 5.0], atol=1e-12)


def test_coincident_model_others_keep_offset_from_centroid():
    # Model B = C: no rotation or scale is defined; a = 1 (documented): the target is the
    # imitator's centroid of B, C plus the model's offset A - centroid.
    target = relative_position_target((0.5, 0.3), [(0.3, 0.3), (0.3, 0.3)],
                                      [(0.0, 0.0), (0.0, 0.2)])
    np.testing.assert_allclose(target, [0.2, 0.1], atol=1e-12)
    a, b = similarity_transform([(0.3, 0.3), (0.3, 0.3)], [(0.0, 0.0), (0.0, 0.2)])
    assert a == 1.0


def test_coincident_imitator_others_collapse_onto_them():
    target = relative_position_target((0.5, 0.3), [(0.0, 0.0), (1.0, 0.0)],
                                      [(0.1, 0.1), (0.1, 0.1)])
    np.testing.assert_allclose(target, [0.1, 0.1], atol=1e-12)


def test_all_at_origin_is_finite():
    target = relative_position_target((0.0, 0.0), [(0.0, 0.0), (0.0, 0.0)],
                                      [(0.0, 0.0), (0.0, 0.0)])
    np.testing.assert_array_equal(target, [0.0, 0.0])


def test_two_objects_keep_offset_to_the_other():
    # N == 2: X'_I = X_other,I + (X'_M - X'_other,M) = (0, 0.4) + (-0.3, 0.2)
    ctx = ctx_from_xy([(0.2, 0.3), (0.5, 0.1)], [(9.0, 9.0), (0.0, 0.4)])
    np.testing.assert_allclose(relative_position(ctx, 0), [-0.3, 0.6], atol=1e-12)


def test_one_object_raises():
    ctx = ctx_from_xy([(0.2, 0.3)], [(0.0, 0.0)])
    with pytest.raises(MetricSpecError, match="at least 2 objects"):
        relative_position(ctx, 0)


def test_many_objects_exact_similarity_image():
    rng = np.random.default_rng(3)
    model = rng.uniform(-1, 1, size=(5, 2))
    a, b = 0.8 * np.exp(0.7j), 0.1 - 0.2j
    z = a * (model[:, 0] + 1j * model[:, 1]) + b
    imitator = np.column_stack([z.real, z.imag])
    ctx = ctx_from_xy(model, imitator)  # each object's others are the exact image
    for i in range(5):
        np.testing.assert_allclose(relative_position(ctx, i), imitator[i], atol=1e-12)


def test_many_objects_least_squares_matches_real_solver():
    rng = np.random.default_rng(4)
    src = rng.uniform(-1, 1, size=(4, 2))
    dst = rng.uniform(-1, 1, size=(4, 2))
    a, b = similarity_transform(src, dst)
    # Direct similarity u' = p*u - q*v + s, v' = q*u + p*v + t as a real least-squares problem.
    rows, rhs = [], []
    for (u, v), (u2, v2) in zip(src, dst):
        rows += [[u, -v, 1, 0], [v, u, 0, 1]]
        rhs += [u2, v2]
    p, q, s, t = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    assert a == pytest.approx(complex(p, q), abs=1e-12)
    assert b == pytest.approx(complex(s, t), abs=1e-12)
    # Not an exact fit here, so the residual is positive.
    fit = a * (src[:, 0] + 1j * src[:, 1]) + b
    assert np.sum(np.abs(fit - (dst[:, 0] + 1j * dst[:, 1])) ** 2) > 1e-6


def test_similarity_transform_single_point_and_exact_pair():
    a, b = similarity_transform([(1.0, 2.0)], [(4.0, 0.0)])
    assert (a, b) == (1.0, complex(3.0, -2.0))
    a, b = similarity_transform([(0.0, 0.0), (1.0, 0.0)], [(1.0, 1.0), (1.0, 3.0)])
    assert a == pytest.approx(2j)
    assert b == pytest.approx(1 + 1j)


def test_similarity_transform_never_reflects():
    # dst is the mirror image of src: the best direct similarity cannot reproduce it.
    src = np.array([(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)])
    dst = src * [1.0, -1.0]
    a, b = similarity_transform(src, dst)
    fit = a * (src[:, 0] + 1j * src[:, 1]) + b
    assert np.max(np.abs(fit - (dst[:, 0] + 1j * dst[:, 1]))) > 0.1


@pytest.mark.parametrize("src,dst", [
    (np.zeros((0, 2)), np.zeros((0, 2))),
    (np.zeros((2, 3)), np.zeros((2, 3))),
    (np.zeros((2, 2)), np.zeros((3, 2))),
    (np.array([[np.nan, 0.0]]), np.zeros((1, 2))),
])
def test_similarity_transform_bad_input(src, dst):
    with pytest.raises(MetricSpecError):
        similarity_transform(src, dst)


# ------------------------------------------------------------------ combinations


def combo_ctx(d_rel, d_abs):
    """One object at the origin; relative term gives d_rel, absolute term gives d_abs."""
    ib = poses((0.0, 0.0, 0.0), (5.0, 5.0, 0.0))
    ma = poses((d_abs[0], d_abs[1], 0.0), (5.0, 5.0, 0.0))
    mb = poses((d_abs[0] - d_rel[0], d_abs[1] - d_rel[1], 0.0), (5.0, 5.0, 0.0))
    return EffectContext(mb, ma, ib)


def report_polar(ds, ws):
    """Report 8.2 formula as printed: tan^-1 of dy/dx, weights not normalised."""
    length = sum(w * math.hypot(*d) for d, w in zip(ds, ws))
    phi = sum(w * math.atan(d[1] / d[0]) for d, w in zip(ds, ws))
    return np.array([length * math.cos(phi), length * math.sin(phi)])


def polar_of(deg, length=1.0):
    return (length * math.cos(math.radians(deg)), length * math.sin(math.radians(deg)))


def test_combo_ctx_gives_intended_displacements():
    ctx = combo_ctx((1.0, 0.0), (0.0, 3.0))
    np.testing.assert_allclose(relative_displacement(ctx, 0), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(absolute_displacement(ctx, 0), [0.0, 3.0], atol=1e-12)


def test_vector_and_polar_combination_hand_computed():
    ctx = combo_ctx((1.0, 0.0), (0.0, 3.0))
    terms = (Term("relative_displacement"), Term("absolute_displacement"))
    vec = ObjectMetric(terms).target(ctx, 0)
    np.testing.assert_allclose(vec, [0.5, 1.5, 0.0], atol=1e-12)
    pol = ObjectMetric(terms, combination="polar").target(ctx, 0)
    np.testing.assert_allclose(pol, [math.sqrt(2), math.sqrt(2), 0.0], atol=1e-12)
    # Weights 3:1 are normalised: vector (0.75, 0.75); polar length 0.75*1 + 0.25*3 = 1.5,
    # direction atan2(0.25, 0.75).
    terms = (Term("relative_displacement", 3.0), Term("absolute_displacement", 1.0))
    np.testing.assert_allclose(ObjectMetric(terms).target(ctx, 0)[:2], [0.75, 0.75])
    phi = math.atan2(0.25, 0.75)
    np.testing.assert_allclose(ObjectMetric(terms, "polar").target(ctx, 0)[:2],
                               [1.5 * math.cos(phi), 1.5 * math.sin(phi)], atol=1e-12)


def test_polar_across_pi_points_left_where_report_points_right():
    d1, d2 = polar_of(179.0), polar_of(-179.0)
    ctx = combo_ctx(d1, d2)
    terms = (Term("relative_displacement", 0.5), Term("absolute_displacement", 0.5))
    ours = ObjectMetric(terms, "polar").target(ctx, 0)[:2]
    np.testing.assert_allclose(ours, [-1.0, 0.0], atol=1e-12)
    theirs = report_polar([d1, d2], [0.5, 0.5])
    np.testing.assert_allclose(theirs, [1.0, 0.0], atol=1e-12)
    # The vector average also points left (shorter: cos 1 deg).
    vec = ObjectMetric(terms).target(ctx, 0)[:2]
    np.testing.assert_allclose(vec, [-math.cos(math.radians(1.0)), 0.0], atol=1e-12)


def test_polar_second_quadrant_directions():
    d1, d2 = polar_of(100.0, 1.0), polar_of(140.0, 1.0)
    ctx = combo_ctx(d1, d2)
    terms = (Term("relative_displacement"), Term("absolute_displacement"))
    ours = ObjectMetric(terms, "polar").target(ctx, 0)[:2]
    np.testing.assert_allclose(ours, polar_of(120.0), atol=1e-12)
    theirs = report_polar([d1, d2], [0.5, 0.5])
    np.testing.assert_allclose(theirs, polar_of(-60.0), atol=1e-12)


def test_polar_vertical_directions():
    ctx = combo_ctx((0.0, 1.0), (0.0, 2.0))
    terms = (Term("relative_displacement"), Term("absolute_displacement"))
    np.testing.assert_allclose(ObjectMetric(terms, "polar").target(ctx, 0)[:2], [0.0, 1.5],
                               atol=1e-12)
    ctx = combo_ctx((0.0, -1.0), (0.0, -2.0))
    np.testing.assert_allclose(ObjectMetric(terms, "polar").target(ctx, 0)[:2], [0.0, -1.5],
                               atol=1e-12)


def test_polar_opposite_directions_fall_back_to_vector_average():
    ctx = combo_ctx((0.0, 1.0), (0.0, -3.0))
    terms = (Term("relative_displacement"), Term("absolute_displacement"))
    # Circular mean of up and down is undefined: vector average (0, -1).
    np.testing.assert_allclose(ObjectMetric(terms, "polar").target(ctx, 0)[:2], [0.0, -1.0],
                               atol=1e-12)


def test_polar_zero_length_term_has_no_direction():
    ctx = combo_ctx((0.0, 0.0), (0.0, 2.0))
    terms = (Term("relative_displacement"), Term("absolute_displacement"))
    # Length 0.5*0 + 0.5*2 = 1; direction only from the non-zero term: straight up.
    np.testing.assert_allclose(ObjectMetric(terms, "polar").target(ctx, 0)[:2], [0.0, 1.0],
                               atol=1e-12)
    ctx = combo_ctx((0.0, 0.0), (0.0, 0.0))
    np.testing.assert_array_equal(ObjectMetric(terms, "polar").target(ctx, 0)[:2], [0.0, 0.0])


def angle_ctx(model_after_theta, imitator_theta=0.0, model_before_theta=0.0):
    return EffectContext(poses((0.0, 0.0, model_before_theta)),
                         poses((0.0, 0.0, model_after_theta)),
                         poses((0.0, 0.0, imitator_theta)))


def test_angular_terms_circular_mean():
    # rotation target 0.1 (imitator 0, model turns 0.1), orientation target 0.1 too; add
    # parallel_orientation at 0.5 rad with equal weight -> mean of 0.1, 0.5 is 0.3.
    ctx = angle_ctx(0.1)
    m = ObjectMetric((Term("orientation"), Term("parallel_orientation", 1.0, 0.5)))
    assert m.target(ctx, 0)[2] == pytest.approx(0.3)


def test_angular_mean_across_pi():
    ctx = angle_ctx(math.radians(179.0))
    m = ObjectMetric((Term("orientation"),
                      Term("parallel_orientation", 1.0, math.radians(-179.0))))
    assert abs(m.target(ctx, 0)[2]) == pytest.approx(math.pi)


def test_angular_mean_undefined_falls_back_to_highest_weight():
    ctx = angle_ctx(0.0)
    terms = (Term("orientation"), Term("parallel_orientation", 1.0, math.pi))
    assert ObjectMetric(terms).target(ctx, 0)[2] == 0.0  # tie: first term
    terms = (Term("orientation", 1.0), Term("parallel_orientation", 2.0, math.pi))
    assert abs(ObjectMetric(terms).target(ctx, 0)[2]) == pytest.approx(math.pi)


def test_no_term_stays_still():
    m = ObjectMetric(())
    np.testing.assert_array_equal(m.target(CTX, 0), IB[0])
    assert m.errors([1.0, 1.0, 1.0], IB[0]) == (0.0, 0.0)
    # Only angular: position stays, angle follows the metric.
    m = ObjectMetric((Term("orientation"),))
    np.testing.assert_array_equal(m.target(CTX, 0), [0.40, 0.10, 1.0])
    assert m.errors([1.0, 1.0, 1.0], m.target(CTX, 0)) == (0.0, 0.0)
    # Only displacement: angle stays at the imitator's.
    m = ObjectMetric((Term("absolute_displacement"),))
    np.testing.assert_array_equal(m.target(CTX, 0), [0.30, 0.25, -0.2])


def test_symmetric_target_nearest_equivalent_and_error_modulo_pi():
    ctx = angle_ctx(3.0, imitator_theta=0.0)
    plain = ObjectMetric((Term("orientation"),))
    sym = ObjectMetric((Term("orientation"),), symmetric=True)
    assert plain.target(ctx, 0)[2] == pytest.approx(3.0)
    assert sym.target(ctx, 0)[2] == pytest.approx(3.0 - math.pi)
    pose = np.array([0.0, 0.0, 0.3])
    flipped = pose + [0.0, 0.0, math.pi]
    t = np.array([0.0, 0.0, 0.1])
    assert sym.errors(flipped, t)[1] == pytest.approx(sym.errors(pose, t)[1])
    assert sym.errors(flipped, t)[1] == pytest.approx(0.2)
    assert plain.errors(flipped, t)[1] == pytest.approx(math.pi - 0.2)
    assert sym.errors([0.0, 0.0, math.pi / 2 + 0.1], [0.0, 0.0, 0.0])[1] == pytest.approx(
        math.pi / 2 - 0.1)


def test_symmetric_angular_terms_average_as_axes():
    # Axes at 80 and -80 deg (== 100 deg) average to 90 deg modulo pi; as plain angles 0.
    ctx = angle_ctx(math.radians(80.0), imitator_theta=0.3)
    terms = (Term("orientation"), Term("parallel_orientation", 1.0, math.radians(-80.0)))
    assert ObjectMetric(terms, symmetric=True).target(ctx, 0)[2] == pytest.approx(math.pi / 2)
    assert ObjectMetric(terms).target(ctx, 0)[2] == pytest.approx(0.0, abs=1e-12)


def test_value_and_default_angle_weight():
    m = ObjectMetric((Term("absolute_displacement"), Term("orientation")))
    t = np.array([0.1, 0.2, 0.3])
    assert m.value(t, t) == 0.0
    one_cm = m.value(t + [0.01, 0.0, 0.0], t)
    five_deg = m.value(t + [0.0, 0.0, math.radians(5.0)], t)
    assert one_cm == pytest.approx(0.01)
    assert five_deg == pytest.approx(one_cm)
    assert DEFAULT_ANGLE_WEIGHT == pytest.approx(0.01 / math.radians(5.0))
    assert m.value(t + [0.03, 0.04, 0.5], t, angle_weight=2.0) == pytest.approx(0.05 + 1.0)
    for bad in (-1.0, math.inf, math.nan):
        with pytest.raises(MetricSpecError):
            m.value(t, t, angle_weight=bad)


def test_errors_angle_wraps():
    m = ObjectMetric((Term("orientation"),))
    pos, ang = m.errors([0.0, 0.0, 3.1], [0.0, 0.0, -3.1])
    assert pos == 0.0
    assert ang == pytest.approx(2 * math.pi - 6.2)


def test_metric_value_is_distance_to_minimiser():
    pose = np.array([0.0, 0.0, 0.0])
    assert metric_value("absolute_displacement", CTX, 0, pose) == pytest.approx(
        math.hypot(0.30, 0.25))
    assert metric_value("relative_displacement", CTX, 0, pose) == pytest.approx(
        math.hypot(0.60, 0.15))
    assert metric_value("rotation", CTX, 0, pose) == pytest.approx(0.3)
    assert metric_value("parallel_orientation", CTX, 0, pose,
                        feature_angle=math.radians(-30)) == pytest.approx(math.pi / 6)
    # target -3.0; the half-turn equivalent is -3.0 + pi, 0.1 away from the proposal
    assert metric_value("orientation", CTX, 1, [0, 0, -3.0 + math.pi + 0.1],
                        symmetric=True) == pytest.approx(0.1)
    assert metric_value("orientation", CTX, 1, [0, 0, -3.0 + math.pi + 0.1]) == pytest.approx(
        math.pi - 0.1)
    with pytest.raises(MetricSpecError, match="unknown metric"):
        metric_value("speed", CTX, 0, pose)


def test_term_and_object_metric_validation():
    assert Term("rotation").kind == "angular"
    assert Term("relative_position").kind == "displacement"
    for kwargs in ({"name": "spin"}, {"name": "rotation", "weight": 0.0},
                   {"name": "rotation", "weight": -2.0}, {"name": "rotation", "weight": math.inf},
                   {"name": "rotation", "feature_angle": 0.1},
                   {"name": "parallel_orientation", "feature_angle": math.nan}):
        with pytest.raises(MetricSpecError):
            Term(**kwargs)
    with pytest.raises(MetricSpecError, match="twice"):
        ObjectMetric((Term("rotation"), Term("rotation", 2.0)))
    with pytest.raises(MetricSpecError, match="combination"):
        ObjectMetric((Term("rotation"),), combination="average")
    m = ObjectMetric((Term("relative_position"), Term("rotation")))
    assert m.uses_displacement and m.uses_angle and m.uses_relative_position
    assert m.displacement_terms == (Term("relative_position"),)
    assert m.angular_terms == (Term("rotation"),)
    empty = ObjectMetric(())
    assert not (empty.uses_displacement or empty.uses_angle or empty.uses_relative_position)


# ------------------------------------------------------------------ context


def test_context_validation_and_wrapping():
    with pytest.raises(MetricSpecError, match="model_after"):
        EffectContext(MB, MA[:2], IB)
    with pytest.raises(MetricSpecError, match="imitator_before"):
        EffectContext(MB, MA, IB[:, :2])
    bad = IB.copy()
    bad[0, 0] = np.nan
    with pytest.raises(MetricSpecError, match="imitator_before"):
        EffectContext(MB, MA, bad)
    with pytest.raises(MetricSpecError, match="imitator_reference"):
        EffectContext(MB, MA, IB, IB[:1])
    with pytest.raises(MetricSpecError, match="model_before"):
        EffectContext(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    ctx = EffectContext(MB + [0.0, 0.0, 2 * math.pi], MA, IB)
    np.testing.assert_allclose(ctx.model_before[:, 2], MB[:, 2], atol=1e-12)
    assert ctx.reference is ctx.imitator_before
    with pytest.raises(ValueError):
        ctx.model_after[0, 0] = 1.0


# ------------------------------------------------------------------ MetricSpec


def test_spec_errors_values_batch():
    spec = parse_metrics("red=absolute_displacement+orientation,green=relative_displacement,"
                         "blue=none", RGB)
    targets = spec.targets(CTX)
    np.testing.assert_allclose(targets[0], [0.30, 0.25, 1.0])
    np.testing.assert_allclose(targets[1], [0.1, 0.1, 3.0])
    np.testing.assert_array_equal(targets[2], IB[2])
    proposed = targets + [[0.03, 0.04, 0.1], [0.0, 0.1, 0.2], [1.0, 1.0, 1.0]]
    pos, ang = spec.errors(proposed, targets)
    np.testing.assert_allclose(pos, [0.05, 0.1, 0.0])
    np.testing.assert_allclose(ang, [0.1, 0.0, 0.0])
    vals = spec.values(proposed, targets, angle_weight=1.0)
    np.testing.assert_allclose(vals, [0.15, 0.1, 0.0])
    np.testing.assert_array_equal(spec.values(targets, targets), [0.0, 0.0, 0.0])
    batch = spec.batch_values(np.stack([proposed, targets]), np.stack([targets, targets]), 1.0)
    assert batch.shape == (2, 3)
    np.testing.assert_allclose(batch, [[0.15, 0.1, 0.0], [0.0, 0.0, 0.0]])
    # Targets broadcast against a batch.
    np.testing.assert_allclose(spec.batch_values(np.stack([proposed, targets]), targets, 1.0),
                               batch)
    with pytest.raises(MetricSpecError):
        spec.values(proposed[:2], targets[:2])
    with pytest.raises(MetricSpecError):
        spec.errors(np.stack([proposed]), np.stack([targets]))
    with pytest.raises(MetricSpecError):
        spec.batch_values(np.zeros((2, 3, 3)), np.zeros((3, 3, 3)))


def test_spec_properties_and_indexing():
    spec = parse_metrics("red=relative_position,*=none", RGB)
    assert spec["red"] == spec[0] == ObjectMetric((Term("relative_position"),))
    assert spec["blue"] == ObjectMetric(())
    assert len(spec) == 3
    assert spec.uses_displacement and not spec.uses_angle
    assert spec.aspects == frozenset({"effects"})
    assert parse_metrics("none", RGB).aspects == frozenset()
    with pytest.raises(MetricSpecError, match="'red', 'green' or 'blue'"):
        spec["purple"]
    with pytest.raises(MetricSpecError, match="2 object metrics for 3 objects"):
        MetricSpec(RGB, spec.per_object[:2])


# ------------------------------------------------------------------ parsing


@pytest.mark.parametrize("text", [
    "red=absolute_displacement+orientation,green=relative_displacement,blue=relative_position",
    "red=0.5*relative_displacement+0.5*absolute_displacement,green=none,blue=rotation",
    "red=parallel_orientation(30),green=parallel_orientation(-12.5)+relative_position,"
    "blue=2*mirror_displacement+0.25*mirror_rotation",
    "red=none,green=none,blue=none",
])
def test_canonical_round_trip(text):
    spec = parse_metrics(text, RGB)
    assert spec.to_string() == text
    assert parse_metrics(spec.to_string(), RGB) == spec


def test_single_spec_applies_to_all_and_whitespace():
    spec = parse_metrics("  relative_displacement + rotation ", RGB)
    assert spec.to_string() == ("red=relative_displacement+rotation,"
                                "green=relative_displacement+rotation,"
                                "blue=relative_displacement+rotation")
    spaced = parse_metrics(" red = 0.5 * absolute_displacement , * = parallel_orientation( 30 )",
                           RGB)
    assert spaced.to_string() == ("red=0.5*absolute_displacement,green=parallel_orientation(30),"
                                  "blue=parallel_orientation(30)")
    assert spaced["green"].terms[0].feature_angle == pytest.approx(math.radians(30))
    assert parse_metrics("parallel_orientation", RGB)["red"].terms[0].feature_angle == 0.0


def test_default_and_mapping_and_spec_inputs():
    text = parse_metrics("green=rotation,*=relative_displacement", RGB)
    mapping = parse_metrics({"green": "rotation", "*": "relative_displacement"}, RGB)
    assert text == mapping
    assert parse_metrics(text, RGB) is text
    reordered = parse_metrics(text, ("blue", "green", "red"))
    assert reordered.objects == ("blue", "green", "red")
    assert reordered["green"] == text["green"]
    with pytest.raises(MetricSpecError, match="expected"):
        parse_metrics(text, ("red", "green"))


def test_combination_and_symmetric_keywords():
    spec = parse_metrics("relative_displacement+absolute_displacement+rotation", RGB,
                         combination="polar", symmetric=True)
    assert all(m.combination == "polar" and m.symmetric for m in spec.per_object)
    assert parse_metrics(spec.to_string(), RGB, combination="polar", symmetric=True) == spec
    with pytest.raises(MetricSpecError, match="'vector' or 'polar'"):
        parse_metrics("rotation", RGB, combination="mean")


def test_weight_text_round_trips_exactly():
    for w in (0.1, 1 / 3, 2.5e-7, 1e20, 7.0):
        spec = parse_metrics(f"{w!r}*rotation", ("a", "b"))
        assert spec["a"].terms[0].weight == w
        assert "+" not in spec.to_string().replace(",", "")
        assert parse_metrics(spec.to_string(), ("a", "b")) == spec
    assert parse_metrics("1e+3*rotation+relative_displacement", ("a",))["a"].terms[0].weight \
        == 1000.0


def _error(spec, objects=RGB, **kw):
    with pytest.raises(MetricSpecError) as info:
        parse_metrics(spec, objects, **kw)
    assert info.value.argument in ("metrics", "objects", "combination")
    return str(info.value)


def test_unknown_metric_lists_choices():
    msg = _error("red=absolute_displacement,green=spin,blue=none")
    assert "'spin'" in msg
    for name in METRIC_NAMES:
        assert repr(name) in msg
    assert "did you mean 'rotation'" in _error("rotaton")


def test_unknown_object_lists_objects():
    msg = _error("purple=rotation,*=none")
    assert "'purple'" in msg and "'red', 'green', 'blue'" in msg


def test_missing_objects_named():
    msg = _error("red=rotation")
    assert "'green' or 'blue'" in msg


def test_duplicate_object():
    assert "twice" in _error("red=rotation,red=orientation,*=none")
    assert "twice" in _error("*=rotation,*=orientation")


@pytest.mark.parametrize("spec", ["", "   ", "red=,green=none,blue=none", {}, "red=rotation,,"
                                  "green=none", "rotation++orientation"])
def test_empty_spec(spec):
    assert "empty" in _error(spec)


@pytest.mark.parametrize("term", ["x*rotation", "0*rotation", "-1*rotation", "nan*rotation",
                                  "inf*rotation", "*rotation"])
def test_bad_weight(term):
    assert "weight" in _error(term)


def test_bad_feature_angle_and_arguments():
    assert "feature angle" in _error("parallel_orientation(north)")
    assert "feature angle" in _error("parallel_orientation(inf)")
    assert "parenthesis" in _error("parallel_orientation(30")
    assert "only 'parallel_orientation" in _error("rotation(30)")


def test_relative_position_needs_two_objects():
    assert "at least 2 objects" in _error("relative_position", ("red",))
    assert parse_metrics("rotation", ("red",))["red"].uses_angle


def test_metric_listed_twice():
    assert "twice" in _error("rotation+0.5*rotation")
    assert "twice" in _error("parallel_orientation(10)+parallel_orientation(20)")


def test_other_syntax_errors():
    assert "'none' cannot be combined" in _error("none+rotation")
    assert "separates per-object" in _error("rotation,orientation")
    assert "object=terms" in _error("red=rotation=orientation,*=none")
    assert _error("rotation", ("red", "red"))
    assert _error("rotation", ())
    assert _error(42)  # type: ignore[arg-type]


def test_metric_name_tuples():
    assert METRIC_NAMES == DISPLACEMENT_METRICS + ANGULAR_METRICS
    assert len(set(METRIC_NAMES)) == 8
