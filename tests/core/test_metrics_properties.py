"""Property-based tests of alice_gym.core.metrics (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from alice_gym.core.metrics import (
    _ZERO_LENGTH,
    ANGULAR_METRICS,
    DISPLACEMENT_METRICS,
    METRIC_NAMES,
    EffectContext,
    ObjectMetric,
    Term,
    metric_value,
    parse_metrics,
    relative_displacement,
    relative_position,
)

SETTINGS = settings(max_examples=60, deadline=None)

coord = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False, allow_infinity=False)
weight = st.floats(0.01, 10.0, allow_nan=False, allow_infinity=False)


def pose_arrays(n: int):
    return arrays(np.float64, (n, 3), elements=coord).map(lambda a: a * [1.0, 1.0, math.pi])


@st.composite
def contexts(draw, n_min=1, n_max=5):
    n = draw(st.integers(n_min, n_max))
    return EffectContext(draw(pose_arrays(n)), draw(pose_arrays(n)), draw(pose_arrays(n)))


def cross(a, b, c) -> float:
    u, v = np.subtract(b, a), np.subtract(c, a)
    return float(u[0] * v[1] - u[1] * v[0])


def apply_similarity(xy: np.ndarray, a: complex, b: complex) -> np.ndarray:
    z = a * (xy[..., 0] + 1j * xy[..., 1]) + b
    return np.stack([z.real, z.imag], axis=-1)


@SETTINGS
@given(ctx=contexts(), shift=st.tuples(coord, coord))
def test_relative_displacement_invariant_to_translating_imitator_start(ctx, shift):
    moved = ctx.imitator_before.copy()
    moved[:, :2] += shift
    ctx2 = EffectContext(ctx.model_before, ctx.model_after, moved)
    for i in range(ctx.n_objects):
        np.testing.assert_allclose(
            relative_displacement(ctx2, i) - moved[i, :2],
            relative_displacement(ctx, i) - ctx.imitator_before[i, :2],
            atol=1e-12,
        )


@SETTINGS
@given(ctx=contexts(n_min=3, n_max=5), rot=angle, scale=st.floats(0.2, 5.0),
       tx=coord, ty=coord, data=st.data())
def test_relative_position_equivariant_under_direct_similarity(ctx, rot, scale, tx, ty, data):
    i = data.draw(st.integers(0, ctx.n_objects - 1))
    others = [j for j in range(ctx.n_objects) if j != i]
    model_others = ctx.model_after[others, :2]
    spread = np.sum((model_others - model_others.mean(axis=0)) ** 2)
    assume(spread > 1e-4)  # non-degenerate: a = 1 fallback is not equivariant by design
    a, b = scale * complex(math.cos(rot), math.sin(rot)), complex(tx, ty)
    moved = ctx.imitator_before.copy()
    moved[:, :2] = apply_similarity(moved[:, :2], a, b)
    ctx2 = EffectContext(ctx.model_before, ctx.model_after, ctx.imitator_before, moved)
    np.testing.assert_allclose(relative_position(ctx2, i),
                               apply_similarity(relative_position(ctx, i), a, b), atol=1e-8)


@SETTINGS
@given(model=arrays(np.float64, (3, 2), elements=coord),
       imitator=arrays(np.float64, (3, 2), elements=coord))
def test_relative_position_preserves_handedness(model, imitator):
    model_cross = cross(model[0], model[1], model[2])
    assume(abs(model_cross) > 1e-3)
    assume(np.linalg.norm(imitator[1] - imitator[2]) > 0.05)
    z = np.zeros((3, 1))
    ctx = EffectContext(np.hstack([model, z]), np.hstack([model, z]), np.hstack([imitator, z]))
    target = relative_position(ctx, 0)
    assert np.sign(cross(target, imitator[1], imitator[2])) == np.sign(model_cross)
    # And it is the exact similar triangle: the angles at A match.
    def angle_at(p, q, r):
        u, v = np.subtract(q, p), np.subtract(r, p)
        return math.atan2(u[0] * v[1] - u[1] * v[0], float(np.dot(u, v)))
    assert math.isclose(angle_at(target, imitator[1], imitator[2]),
                        angle_at(model[0], model[1], model[2]), abs_tol=1e-6)


@SETTINGS
@given(ctx=contexts(), name=st.sampled_from(ANGULAR_METRICS), theta=angle,
       feature=angle, symmetric=st.booleans())
def test_angle_errors_wrap_around(ctx, name, theta, feature, symmetric):
    fa = feature if name == "parallel_orientation" else 0.0
    m = ObjectMetric((Term(name, 1.0, fa),), symmetric=symmetric)
    target = m.target(ctx, 0)
    p1 = np.array([0.0, 0.0, theta])
    p2 = p1 + [0.0, 0.0, 2 * math.pi]
    p3 = p1 - [0.0, 0.0, 4 * math.pi]
    e1, e2, e3 = m.errors(p1, target)[1], m.errors(p2, target)[1], m.errors(p3, target)[1]
    assert math.isclose(e1, e2, abs_tol=1e-12) and math.isclose(e1, e3, abs_tol=1e-12)
    assert 0.0 <= e1 <= (math.pi / 2 if symmetric else math.pi)
    v = metric_value(name, ctx, 0, p2, feature_angle=fa, symmetric=symmetric)
    assert 0.0 <= v <= math.pi
    assert math.isclose(v, e1, abs_tol=1e-12)


@SETTINGS
@given(ctx=contexts(n_min=2), name=st.sampled_from(METRIC_NAMES), w=weight, feature=angle,
       combination=st.sampled_from(("vector", "polar")), data=st.data())
def test_single_term_combination_equals_metric(ctx, name, w, feature, combination, data):
    i = data.draw(st.integers(0, ctx.n_objects - 1))
    fa = feature if name == "parallel_orientation" else 0.0
    m = ObjectMetric((Term(name, w, fa),), combination=combination)
    target = m.target(ctx, i)
    start = ctx.imitator_before[i]
    if name in DISPLACEMENT_METRICS:
        assert metric_value(name, ctx, i, target) == 0.0
        assert target[2] == start[2]
    else:
        assert metric_value(name, ctx, i, target, feature_angle=fa) == 0.0
        np.testing.assert_array_equal(target[:2], start[:2])


@SETTINGS
@given(ctx=contexts(n_min=2), name=st.sampled_from(METRIC_NAMES), feature=angle,
       symmetric=st.booleans(), dx=coord, dy=coord, dtheta=st.floats(0.001, 1.5),
       data=st.data())
def test_value_zero_at_minimiser_positive_elsewhere(ctx, name, feature, symmetric, dx, dy,
                                                     dtheta, data):
    i = data.draw(st.integers(0, ctx.n_objects - 1))
    fa = feature if name == "parallel_orientation" else 0.0
    m = ObjectMetric((Term(name, 1.0, fa),), symmetric=symmetric)
    target = m.target(ctx, i)
    assert m.value(target, target) == 0.0
    assert metric_value(name, ctx, i, target, feature_angle=fa, symmetric=symmetric) == 0.0
    if name in DISPLACEMENT_METRICS:
        assume(math.hypot(dx, dy) > 1e-6)
        off = target + [dx, dy, 0.0]
        assert m.value(off, target) > 0.0
        assert metric_value(name, ctx, i, off) > 0.0
        # Angle is not used by a displacement-only metric.
        assert m.value(target + [0.0, 0.0, dtheta], target) == 0.0
    else:
        off = target + [0.0, 0.0, dtheta]
        assert m.value(off, target) > 0.0
        assert metric_value(name, ctx, i, off, feature_angle=fa, symmetric=symmetric) > 0.0
        assert m.value(target + [dx, dy, 0.0], target) == 0.0


@st.composite
def object_metrics(draw):
    names = draw(st.lists(st.sampled_from(METRIC_NAMES), unique=True, max_size=4))
    terms = []
    for name in names:
        w = draw(st.one_of(st.just(1.0), weight))
        fa = math.radians(draw(st.floats(-360, 360))) if name == "parallel_orientation" else 0.0
        terms.append(Term(name, w, fa))
    return ObjectMetric(tuple(terms), draw(st.sampled_from(("vector", "polar"))),
                        draw(st.booleans()))


@SETTINGS
@given(metrics=st.lists(object_metrics(), min_size=3, max_size=3),
       proposed=arrays(np.float64, (4, 3, 3), elements=st.floats(-7.0, 7.0)),
       targets=arrays(np.float64, (4, 3, 3), elements=st.floats(-7.0, 7.0)),
       angle_weight=st.floats(0.0, 10.0))
def test_batch_values_equal_looping_values(metrics, proposed, targets, angle_weight):
    from alice_gym.core.metrics import MetricSpec

    spec = MetricSpec(("red", "green", "blue"), tuple(metrics))
    batch = spec.batch_values(proposed, targets, angle_weight)
    assert batch.shape == (4, 3)
    looped = np.array([spec.values(p, t, angle_weight) for p, t in zip(proposed, targets)])
    np.testing.assert_allclose(batch, looped, rtol=1e-12, atol=1e-15)
    per_object = np.array([[m.value(p[k], t[k], angle_weight) for k, m in enumerate(metrics)]
                           for p, t in zip(proposed, targets)])
    np.testing.assert_allclose(batch, per_object, rtol=1e-12, atol=1e-15)
    assert np.all(batch >= 0.0)


@SETTINGS
@given(metrics=st.lists(object_metrics(), min_size=3, max_size=3),
       proposed=arrays(np.float64, (3, 3), elements=st.floats(-7.0, 7.0)),
       targets=arrays(np.float64, (3, 3), elements=st.floats(-7.0, 7.0)),
       angle_weight=st.floats(0.0, 10.0),
       tolerances=st.tuples(st.floats(0.0, 3.0), st.floats(0.0, 3.2)))
def test_cost_function_equals_values_and_tolerance_test(metrics, proposed, targets, angle_weight,
                                                        tolerances):
    """The loop's plain-Python cost is the vectorised metric sum and the sub-goal test."""
    from alice_gym.core.metrics import MetricSpec

    spec = MetricSpec(("red", "green", "blue"), tuple(metrics))
    cost = spec.cost_function(angle_weight, *tolerances)
    value, ok = cost(proposed, targets)
    np.testing.assert_allclose(value, np.sum(spec.values(proposed, targets, angle_weight)),
                               rtol=1e-12, atol=1e-12)
    pos, ang = spec.errors(proposed, targets)
    # the same test up to rounding at the boundary (math.hypot and np.hypot may differ by an ulp)
    margin = 1e-12
    if np.all(pos <= tolerances[0] - margin) and np.all(ang <= tolerances[1] - margin):
        assert ok
    if np.any(pos > tolerances[0] + margin) or np.any(ang > tolerances[1] + margin):
        assert not ok


@SETTINGS
@given(metrics=st.lists(object_metrics(), min_size=3, max_size=3))
def test_spec_string_round_trip(metrics):
    from alice_gym.core.metrics import MetricSpec

    metrics = [ObjectMetric(m.terms) for m in metrics]  # default combination and symmetry
    spec = MetricSpec(("red", "green", "blue"), tuple(metrics))
    assert parse_metrics(spec.to_string(), spec.objects) == spec


@SETTINGS
@given(ctx=contexts(n_min=2), ws=st.lists(weight, min_size=2, max_size=2), data=st.data())
def test_polar_length_is_weighted_mean_of_lengths(ctx, ws, data):
    i = data.draw(st.integers(0, ctx.n_objects - 1))
    names = data.draw(st.lists(st.sampled_from(DISPLACEMENT_METRICS), min_size=2, max_size=2,
                               unique=True))
    terms = tuple(Term(n, w) for n, w in zip(names, ws))
    start = ctx.imitator_before[i, :2]
    ds = [ObjectMetric((t,)).target(ctx, i)[:2] - start for t in terms]
    lengths = [float(np.linalg.norm(d)) for d in ds]
    expected = float(np.dot(ws, lengths) / sum(ws))
    # the implementation's own notion of a zero-length displacement
    units = [w * d / n for w, d, n in zip(ws, ds, lengths) if n > _ZERO_LENGTH]
    got = ObjectMetric(terms, "polar").target(ctx, i)[:2] - start
    vec = ObjectMetric(terms).target(ctx, i)[:2] - start
    resultant = np.linalg.norm(np.sum(units, axis=0)) if units else 0.0
    if resultant > 1e-6:
        assert math.isclose(float(np.linalg.norm(got)), expected, rel_tol=1e-9, abs_tol=1e-12)
        # direction is the weighted circular mean of the (non-zero) directions
        mean_dir = np.sum(units, axis=0) / resultant
        if expected > 1e-9:
            np.testing.assert_allclose(got / np.linalg.norm(got), mean_dir, atol=1e-6)
    elif not units:
        np.testing.assert_allclose(got, [0.0, 0.0], atol=1e-12)
    else:
        assume(resultant < 1e-12)  # only exact cancellation is a guaranteed fallback
        np.testing.assert_allclose(got, vec, atol=1e-12)


@st.composite
def simple_object_metrics(draw):
    """At most one displacement and one angular term, not symmetric: target_function's fast
    forms (relative_position excluded)."""
    pos = draw(st.sampled_from([None, "absolute_displacement", "relative_displacement",
                                "mirror_displacement"]))
    ang = draw(st.sampled_from([None, "rotation", "orientation", "mirror_rotation",
                                "parallel_orientation"]))
    terms = []
    if pos:
        terms.append(Term(pos, draw(st.one_of(st.just(1.0), weight))))
    if ang:
        fa = math.radians(draw(st.floats(-720, 720))) if ang == "parallel_orientation" else 0.0
        terms.append(Term(ang, draw(st.one_of(st.just(1.0), weight)), fa))
    return ObjectMetric(tuple(terms), draw(st.sampled_from(("vector", "polar"))), False)


@SETTINGS
@given(metrics=st.lists(st.one_of(simple_object_metrics(), object_metrics()), min_size=3,
                        max_size=3),
       poses=arrays(np.float64, (3, 3, 3), elements=st.floats(-7.0, 7.0)))
def test_target_function_equals_ideal_targets_bit_for_bit(metrics, poses):
    """solver.target_function, prepared once per model effect (plain Python for the simple
    forms, the general solver otherwise), gives exactly solver.ideal_targets's numbers."""
    from alice_gym.core.metrics import MetricSpec
    from alice_gym.core.solver import _affine_plan, ideal_targets, target_function

    spec = MetricSpec(("red", "green", "blue"), tuple(metrics))
    model_before, model_after, imitator = poses
    f = target_function(spec, model_before, model_after)
    expected = ideal_targets(spec, model_before, model_after, imitator)
    got = f(imitator)
    assert got.shape == (3, 3) and got.dtype == np.float64
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(f(imitator + 0.25), ideal_targets(spec, model_before,
                                                                    model_after, imitator + 0.25))
    simple = all(len(m.displacement_terms) <= 1 and len(m.angular_terms) <= 1
                 and not m.symmetric and not m.uses_relative_position for m in metrics)
    from alice_gym.core.metrics import EffectContext

    assert (_affine_plan(spec, EffectContext(model_before, model_after, model_before))
            is not None) == simple


def test_target_function_validates_the_imitator_poses():
    from alice_gym.core.metrics import MetricSpec, MetricSpecError
    from alice_gym.core.solver import target_function

    spec = MetricSpec(("red", "green", "blue"),
                      tuple(ObjectMetric((Term("relative_displacement", 1.0),)) for _ in range(3)))
    f = target_function(spec, np.zeros((3, 3)), np.ones((3, 3)))
    np.testing.assert_array_equal(f(np.zeros((3, 3)))[:, :2], 1.0)
    with pytest.raises(MetricSpecError, match="imitator_before"):
        f(np.full((3, 3), np.nan))
    with pytest.raises(MetricSpecError, match="imitator_before"):
        f(np.zeros((2, 3)))
