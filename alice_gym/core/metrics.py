"""Effect metrics (report section 8): minimisers, combinations and spec parsing.

Every effect metric of the report is defined by its *minimiser*: the pose the
imitator's corresponding object should reach so that the metric is zero.
This module provides

* one plain function per metric returning its minimiser (``absolute_displacement``,
  ``relative_displacement``, ``relative_position``, ``mirror_displacement`` return
  a ``(2,)`` target position; ``rotation``, ``orientation``, ``mirror_rotation``,
  ``parallel_orientation`` return a target angle in radians);
* :class:`Term`, :class:`ObjectMetric` and :class:`MetricSpec`, which combine
  weighted terms per object (report 8.2) into one target pose and measure how far
  a proposed pose is from it;
* :func:`parse_metrics`, which reads the spec strings used throughout the project,
  e.g. ``"red=absolute_displacement+orientation,green=relative_displacement,
  blue=relative_position"`` or ``"relative_displacement+rotation"``.

Conventions: poses are ``(x, y, theta)`` in metres and radians with theta wrapped
to (-pi, pi]; configurations are ``(N, 3)`` arrays in object order. Each metric's
*value* is the distance from a proposed pose to its minimiser: a position error in
metres plus ``angle_weight`` times an angle error in radians; it is ``>= 0`` and is
exactly zero at the minimiser.
"""

from __future__ import annotations

import difflib
import math
import operator
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alice_gym.core.angles import angle_diff, circular_mean, wrap_angle
from alice_gym.core.errors import MetricSpecError, choices_text
from alice_gym.core.numeric import MAX_ANGLE, fmt, parse_number, quote

__all__ = [
    "DISPLACEMENT_METRICS",
    "ANGULAR_METRICS",
    "METRIC_NAMES",
    "COMBINATIONS",
    "DEFAULT_ANGLE_WEIGHT",
    "EffectContext",
    "absolute_displacement",
    "relative_displacement",
    "mirror_displacement",
    "relative_position",
    "rotation",
    "orientation",
    "mirror_rotation",
    "parallel_orientation",
    "similarity_transform",
    "relative_position_target",
    "metric_value",
    "Term",
    "ObjectMetric",
    "MetricSpec",
    "parse_metrics",
]

DISPLACEMENT_METRICS: tuple[str, ...] = (
    "absolute_displacement",
    "relative_displacement",
    "relative_position",
    "mirror_displacement",
)
ANGULAR_METRICS: tuple[str, ...] = (
    "rotation",
    "orientation",
    "mirror_rotation",
    "parallel_orientation",
)
METRIC_NAMES: tuple[str, ...] = DISPLACEMENT_METRICS + ANGULAR_METRICS
COMBINATIONS: tuple[str, ...] = ("vector", "polar")

#: Metres per radian: 1 cm of position error weighs as much as 5 degrees of angle
#: error (the project's default position and angle tolerances).
DEFAULT_ANGLE_WEIGHT: float = 0.01 / math.radians(5.0)

_NONE = "none"
_TERM_SPLIT = re.compile(r"(?<![0-9.][eE])\+")
_DEFAULT_KEY = "*"
# Source points closer together than this fraction of their magnitude count as
# coincident in :func:`similarity_transform`.
_COINCIDENT_RTOL = 1e-9
# Displacements shorter than this (metres) have no direction in the polar combination.
_ZERO_LENGTH = 1e-12
#: The smallest and largest term weight.
MIN_WEIGHT = 1e-100
MAX_WEIGHT = 1e100

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- context


def _wrap_if_needed(theta: FloatArray) -> FloatArray:
    """Wrap angles to (-pi, pi], leaving those already inside bit-for-bit unchanged."""
    theta = np.asarray(theta, dtype=np.float64)
    inside = (theta > -np.pi) & (theta <= np.pi)
    if inside.all():  # the usual case: nothing to wrap
        return theta.copy()
    return np.asarray(np.where(inside, theta, wrap_angle(theta)), dtype=np.float64)


def _wrap1(angle: float) -> float:
    """Scalar :func:`_wrap_if_needed`."""
    a = float(angle)
    if -math.pi < a <= math.pi:
        return a
    return float(wrap_angle(a))


def _pose_array(value: object, argument: str, n: int | None = None) -> FloatArray:
    """Validate an ``(N, 3)`` pose array and return a read-only float64 copy, theta wrapped."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MetricSpecError(f"must be numeric, got {value!r:.60}", argument=argument) from exc
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise MetricSpecError(f"must have shape (N, 3) with N >= 1, got {arr.shape}",
                              argument=argument)
    if n is not None and arr.shape[0] != n:
        raise MetricSpecError(f"has {arr.shape[0]} objects, expected {n}", argument=argument)
    if not np.isfinite(arr).all():
        raise MetricSpecError("contains NaN or infinity", argument=argument)
    theta = arr[:, 2]
    if not ((theta > -np.pi) & (theta <= np.pi)).all():
        arr[:, 2] = _wrap_if_needed(theta)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class EffectContext:
    """Everything a metric needs to compute its minimiser for one sub-goal.

    Attributes:
        model_before: ``(N, 3)`` model poses at the previous sub-goal.
        model_after: ``(N, 3)`` model poses at this sub-goal.
        imitator_before: ``(N, 3)`` imitator poses at the previous sub-goal (what it
            actually achieved); displacements are measured from here.
        imitator_reference: ``(N, 3)`` imitator poses of the *other* objects that
            ``relative_position`` builds on (the solver passes the poses already
            solved for this sub-goal); ``None`` means ``imitator_before``.

    Arrays are copied, made read-only and their angles wrapped to (-pi, pi].
    Shapes (same ``N``, three columns) and finiteness are validated, raising
    :class:`MetricSpecError` naming the argument.
    """

    model_before: FloatArray
    model_after: FloatArray
    imitator_before: FloatArray
    imitator_reference: FloatArray | None = None

    def __post_init__(self) -> None:
        """Validate and normalise the pose arrays."""
        mb = _pose_array(self.model_before, "model_before")
        n = mb.shape[0]
        object.__setattr__(self, "model_before", mb)
        object.__setattr__(self, "model_after", _pose_array(self.model_after, "model_after", n))
        object.__setattr__(
            self, "imitator_before", _pose_array(self.imitator_before, "imitator_before", n)
        )
        if self.imitator_reference is not None:
            object.__setattr__(
                self,
                "imitator_reference",
                _pose_array(self.imitator_reference, "imitator_reference", n),
            )

    @classmethod
    def trusted(
        cls,
        model_before: FloatArray,
        model_after: FloatArray,
        imitator_before: FloatArray,
        imitator_reference: FloatArray | None = None,
    ) -> EffectContext:
        """A context from arrays that are already valid, without copying or checking them.

        For internal hot paths (the solver building one context per object) whose
        inputs came out of a validated context: read-only float64 ``(N, 3)``
        arrays with angles in (-pi, pi].  Anything else is undefined behaviour;
        use the constructor.
        """
        ctx = object.__new__(cls)
        object.__setattr__(ctx, "model_before", model_before)
        object.__setattr__(ctx, "model_after", model_after)
        object.__setattr__(ctx, "imitator_before", imitator_before)
        object.__setattr__(ctx, "imitator_reference", imitator_reference)
        return ctx

    def with_imitator(self, imitator_before: ArrayLike) -> EffectContext:
        """This model effect for another imitator configuration (only that array is validated)."""
        return EffectContext.trusted(
            self.model_before, self.model_after,
            _pose_array(imitator_before, "imitator_before", self.n_objects))

    @property
    def n_objects(self) -> int:
        """Number of objects ``N``."""
        return int(self.model_before.shape[0])

    @property
    def reference(self) -> FloatArray:
        """The imitator poses ``relative_position`` builds on (reference or before)."""
        return self.imitator_before if self.imitator_reference is None else self.imitator_reference

    def _index(self, i: Any) -> int:
        try:
            k = operator.index(i)
        except TypeError as exc:
            raise MetricSpecError(f"object index must be an integer, got {i!r}",
                                  argument="i") from exc
        if isinstance(i, bool) or not 0 <= k < self.n_objects:
            raise MetricSpecError(f"object index {i!r} out of range 0..{self.n_objects - 1}",
                                  argument="i")
        return int(k)


# --------------------------------------------------------------------- minimisers


def absolute_displacement(ctx: EffectContext, i: int) -> FloatArray:
    """Minimiser of the *absolute displacement* effect metric (report 8.1.1).

    ``X'_I = X'_M``: the imitator's object goes to the model's object position,
    so that ``Delta X_I = X'_M - X_I``. Returns the ``(2,)`` target position.
    """
    k = ctx._index(i)
    return np.array(ctx.model_after[k, :2], dtype=np.float64)


def relative_displacement(ctx: EffectContext, i: int) -> FloatArray:
    """Minimiser of the *relative displacement* effect metric (report 8.1.1).

    ``Delta X_I = Delta X_M``, i.e. ``X'_I = X_I + (X'_M - X_M)``.
    Returns the ``(2,)`` target position.
    """
    k = ctx._index(i)
    delta = ctx.model_after[k, :2] - ctx.model_before[k, :2]
    return np.asarray(ctx.imitator_before[k, :2] + delta, dtype=np.float64)


def mirror_displacement(ctx: EffectContext, i: int) -> FloatArray:
    """Minimiser of the *mirror displacement* effect metric (report 8.1.3).

    ``Delta X_I = -Delta X_M``, i.e. ``X'_I = X_I - (X'_M - X_M)`` (point mirror of
    the displacement). Returns the ``(2,)`` target position.
    """
    k = ctx._index(i)
    delta = ctx.model_after[k, :2] - ctx.model_before[k, :2]
    return np.asarray(ctx.imitator_before[k, :2] - delta, dtype=np.float64)


def similarity_transform(src: ArrayLike, dst: ArrayLike) -> tuple[complex, complex]:
    """Least-squares *direct* similarity ``z -> a*z + b`` mapping ``src`` onto ``dst``.

    Points are complex numbers ``x + iy``; ``a`` encodes rotation and uniform scale
    (``|a|`` is the scale, ``arg a`` the rotation) and ``b`` the translation. A
    reflection is never returned, so handedness is preserved. With both sets centred,
    ``a = sum(conj(p_c) * q_c) / sum(|p_c|^2)`` and ``b = mean(q) - a * mean(p)``,
    which minimises ``sum |a*p + b - q|^2``; it is exact for ``M == 2`` distinct points
    and whenever ``dst`` is an exact direct-similarity image of ``src``.

    Degenerate cases (documented, always finite, never an exception):

    * ``M == 1``, or all ``src`` points coincident (``sum |p_c|^2`` below
      ``M * (1e-9 * max|src|)^2``): ``a = 1``, a pure translation of centroids.
    * All ``dst`` points coincident: ``a = 0`` (everything maps onto that point).

    Args:
        src: ``(M, 2)`` source points, ``M >= 1``.
        dst: ``(M, 2)`` destination points.

    Returns:
        ``(a, b)`` as Python complex numbers.
    """
    p_arr = np.asarray(src, dtype=np.float64)
    q_arr = np.asarray(dst, dtype=np.float64)
    if p_arr.ndim != 2 or p_arr.shape[1] != 2 or p_arr.shape[0] < 1:
        raise MetricSpecError(f"must have shape (M, 2) with M >= 1, got {p_arr.shape}",
                              argument="src")
    if q_arr.shape != p_arr.shape:
        raise MetricSpecError(f"must have the shape of src {p_arr.shape}, got {q_arr.shape}",
                              argument="dst")
    if not (np.all(np.isfinite(p_arr)) and np.all(np.isfinite(q_arr))):
        raise MetricSpecError("points contain NaN or infinity", argument="src")
    m = p_arr.shape[0]
    p = p_arr[:, 0] + 1j * p_arr[:, 1]
    q = q_arr[:, 0] + 1j * q_arr[:, 1]
    mp = complex(np.mean(p))
    mq = complex(np.mean(q))
    pc = p - mp
    qc = q - mq
    denom = float(np.sum(pc.real**2 + pc.imag**2))
    scale = float(np.max(np.abs(p_arr)))
    if m == 1 or denom <= m * (_COINCIDENT_RTOL * scale) ** 2:
        a = 1.0 + 0.0j
    else:
        a = complex(np.sum(np.conj(pc) * qc)) / denom
    b = mq - a * mp
    return a, b


def relative_position_target(
    model_xy: ArrayLike, model_others: ArrayLike, imitator_others: ArrayLike
) -> FloatArray:
    """Map ``model_xy`` by the similarity taking ``model_others`` onto ``imitator_others``.

    This is the core of the *relative position* metric (report 8.1.1 and footnote 11):
    the imitator's object is placed so that its position relative to the other
    objects is the model's, up to rotation, uniform scale and translation. See
    :func:`similarity_transform` for the fit and its degenerate cases.

    Args:
        model_xy: ``(2,)`` model position of the manipulated object.
        model_others: ``(M, 2)`` model positions of the other objects.
        imitator_others: ``(M, 2)`` imitator positions of the same other objects.

    Returns:
        The ``(2,)`` target position.
    """
    xy = np.asarray(model_xy, dtype=np.float64)
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
        raise MetricSpecError(f"must be a finite (2,) position, got {xy!r:.60}",
                              argument="model_xy")
    a, b = similarity_transform(model_others, imitator_others)
    z = a * complex(xy[0], xy[1]) + b
    return np.array([z.real, z.imag], dtype=np.float64)


def relative_position(ctx: EffectContext, i: int) -> FloatArray:
    """Minimiser of the *relative position* effect metric (report 8.1.1, footnote 11).

    The report asks that the triangle ``ABC`` formed by the manipulated object ``A``
    and the two others ``B, C`` in the imitator's workspace have the model's angles,
    i.e. be similar to the model's triangle. We compute the target as the direct
    similarity (rotation + uniform scale + translation) that maps the model's other
    objects (``model_after``, all ``j != i``) onto the imitator's other objects
    (``ctx.reference``: ``imitator_reference`` or else ``imitator_before``), applied
    to the model's position of object ``i``. Returns the ``(2,)`` target position.

    Deliberate departures from the report:

    * **Any number of objects from three up.** With more than two other objects
      the similarity is the least-squares fit (exact when the imitator's others are
      an exact similarity image of the model's); with exactly two it is exact,
      which is the footnote's triangle construction.
    * **Handedness is preserved.** Footnote 11 builds ``A`` from side lengths with a
      square root that always puts ``A`` on one side (positive y) of ``BC``, so it
      returns the *mirror image* of the model's triangle whenever the model's ``A``
      lies on the other side; its rotation uses ``tan^-1(dy/dx)``, which loses the
      quadrant. A direct similarity never reflects, so the sign of the cross
      product ``(B - A) x (C - A)`` matches the model's.
    * **Collinear objects are fine.** The footnote divides by ``sin(CAB)``, which is
      zero for collinear ``A, B, C``; the similarity places ``A`` on the imitator's
      line ``BC`` at the model's affine ratio.
    * **Degenerate cases** (documented in :func:`similarity_transform`): if the
      model's other objects coincide the target keeps the model's offset from
      their centroid (``a = 1``); with ``N == 2`` there is one other object and the
      target keeps the model's offset to it, ``X'_I = X_j,I + (X'_M - X'_j,M)``.

    Raises:
        MetricSpecError: if ``N == 1`` (there is no other object to relate to).
    """
    k = ctx._index(i)
    n = ctx.n_objects
    if n < 2:
        raise MetricSpecError(
            "relative_position needs at least 2 objects (it relates an object to the others)",
            argument="metrics",
        )
    others = [j for j in range(n) if j != k]
    return relative_position_target(
        ctx.model_after[k, :2], ctx.model_after[others, :2], ctx.reference[others, :2]
    )


def rotation(ctx: EffectContext, i: int) -> float:
    """Minimiser of the *rotation* effect metric (report 8.1.2).

    ``Delta theta_I = Delta theta_M``: ``theta'_I = theta_I + wrap(theta'_M - theta_M)``.
    The model's rotation is taken as the smallest signed turn (the report's
    difference is unwrapped); the result is wrapped to (-pi, pi].
    """
    k = ctx._index(i)
    turn = angle_diff(ctx.model_after[k, 2], ctx.model_before[k, 2])
    return _wrap1(float(ctx.imitator_before[k, 2] + turn))


def orientation(ctx: EffectContext, i: int) -> float:
    """Minimiser of the *orientation* effect metric (report 8.1.2): ``theta'_I = theta'_M``."""
    k = ctx._index(i)
    return float(ctx.model_after[k, 2])


def mirror_rotation(ctx: EffectContext, i: int) -> float:
    """Minimiser of the *mirror rotation* effect metric (report 8.1.3).

    ``Delta theta_I = -Delta theta_M``: ``theta'_I = theta_I - wrap(theta'_M - theta_M)``,
    wrapped to (-pi, pi]; as for :func:`rotation` the model's turn is the smallest one.
    """
    k = ctx._index(i)
    turn = angle_diff(ctx.model_after[k, 2], ctx.model_before[k, 2])
    return _wrap1(float(ctx.imitator_before[k, 2] - turn))


def parallel_orientation(ctx: EffectContext, i: int, feature_angle: float = 0.0) -> float:
    """Minimiser of the *parallel orientation* effect metric (report 8.1.3).

    ``theta'_I = vartheta``, the orientation (radians) of a feature of the imitator's
    environment such as a table edge; returned wrapped to (-pi, pi]. The model's
    poses are not used.
    """
    ctx._index(i)
    if not math.isfinite(feature_angle):
        raise MetricSpecError(f"feature angle must be finite, got {feature_angle!r}",
                              argument="feature_angle")
    return _wrap1(feature_angle)


_POSITION_MINIMISERS = {
    "absolute_displacement": absolute_displacement,
    "relative_displacement": relative_displacement,
    "relative_position": relative_position,
    "mirror_displacement": mirror_displacement,
}


def _term_angle(name: str, ctx: EffectContext, i: int, feature_angle: float) -> float:
    if name == "parallel_orientation":
        return parallel_orientation(ctx, i, feature_angle)
    return {"rotation": rotation, "orientation": orientation,
            "mirror_rotation": mirror_rotation}[name](ctx, i)


# ------------------------------------------------------------------- errors core


def _angle_error(delta: ArrayLike, symmetric: ArrayLike) -> FloatArray:
    """``|wrap(delta)|`` in [0, pi]; where ``symmetric``, the min over the half-turn pair."""
    d = np.asarray(delta, dtype=np.float64)
    # |wrap(d)| without the where() of wrap_angle: exact 0 at d == 0, in [0, pi]
    e = np.abs(np.remainder(d + np.pi, 2.0 * np.pi) - np.pi)
    return np.asarray(np.where(symmetric, np.minimum(e, np.pi - e), e), dtype=np.float64)


def _errors_core(
    proposed: FloatArray,
    target: FloatArray,
    use_pos: ArrayLike,
    use_ang: ArrayLike,
    symmetric: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """Position and angle errors over the last axis ``(x, y, theta)``, broadcasting masks."""
    pos = np.hypot(proposed[..., 0] - target[..., 0], proposed[..., 1] - target[..., 1])
    ang = _angle_error(proposed[..., 2] - target[..., 2], symmetric)
    pos = np.where(use_pos, pos, 0.0)
    ang = np.where(use_ang, ang, 0.0)
    return np.asarray(pos, dtype=np.float64), np.asarray(ang, dtype=np.float64)


def _check_angle_weight(angle_weight: float) -> float:
    w = float(angle_weight)
    if not (math.isfinite(w) and w >= 0.0):
        raise MetricSpecError(f"must be finite and >= 0, got {angle_weight!r}",
                              argument="angle_weight")
    return w


def _check_shape(value: ArrayLike, tail: tuple[int, ...], argument: str,
                 exact_ndim: int | None = None) -> FloatArray:
    """Convert to float64 and check the trailing shape (and, if given, the exact ndim)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MetricSpecError(f"must be numeric, got {value!r:.60}", argument=argument) from exc
    ok = arr.ndim >= len(tail) and arr.shape[arr.ndim - len(tail):] == tail
    if exact_ndim is not None:
        ok = ok and arr.ndim == exact_ndim
    if not ok:
        dims = ", ".join(map(str, tail))
        want = f"({dims})" if exact_ndim is not None else f"(..., {dims})"
        raise MetricSpecError(f"must have shape {want}, got {arr.shape}", argument=argument)
    return arr


def metric_value(
    name: str,
    ctx: EffectContext,
    i: int,
    proposed_pose: ArrayLike,
    *,
    feature_angle: float = 0.0,
    symmetric: bool = False,
) -> float:
    """Value of the single metric ``name`` for object ``i`` at ``proposed_pose``.

    The value is the distance from the proposed pose to the metric's minimiser:
    the Euclidean position error (metres) for a displacement metric, the absolute
    wrapped angle error (radians, in [0, pi]; in [0, pi/2] if ``symmetric``) for an
    angular metric. It equals the matching aspect of a single-term
    :class:`ObjectMetric`'s errors, so it is exactly 0 at that metric's target. The report defines each metric only through its minimiser
    (section 8.1); this distance is our choice of value.

    Args:
        name: one of :data:`METRIC_NAMES`.
        ctx: the sub-goal's :class:`EffectContext`.
        i: object index.
        proposed_pose: ``(3,)`` proposed ``(x, y, theta)``.
        feature_angle: radians, for ``parallel_orientation`` only.
        symmetric: take angles modulo pi (half-turn-symmetric blocks).
    """
    pose = _check_shape(proposed_pose, (3,), "proposed_pose", exact_ndim=1)
    if name not in METRIC_NAMES:
        raise MetricSpecError(_unknown_metric_message(name), argument="metrics")
    m = ObjectMetric((Term(name, 1.0, feature_angle),), symmetric=symmetric)
    pos, ang = m.errors(pose, m.target(ctx, i))
    return pos if name in DISPLACEMENT_METRICS else ang


# ------------------------------------------------------------------ combinations


def _unknown_metric_message(name: str) -> str:
    msg = f"unknown metric {quote(name)}; expected {choices_text(METRIC_NAMES + (_NONE,))}"
    close = difflib.get_close_matches(name, METRIC_NAMES, n=1)
    return msg + (f" (did you mean {close[0]!r}?)" if close else "")


@dataclass(frozen=True)
class Term:
    """One weighted metric term of an object's combined metric.

    Attributes:
        name: one of :data:`METRIC_NAMES`.
        weight: relative weight in ``[MIN_WEIGHT, MAX_WEIGHT]`` (1e-100 to 1e100, so that
            sums and products of weights stay finite; weights are normalised per kind).
        feature_angle: the feature orientation in radians, within
            ``+-alice_gym.core.numeric.MAX_ANGLE``; only for ``parallel_orientation`` (must be 0
            for every other metric).
    """

    name: str
    weight: float = 1.0
    feature_angle: float = 0.0

    def __post_init__(self) -> None:
        """Validate the name, weight and feature angle."""
        if self.name not in METRIC_NAMES:
            raise MetricSpecError(_unknown_metric_message(str(self.name)), argument="metrics")
        try:
            w = float(self.weight)
            fa = float(self.feature_angle)
        except (TypeError, ValueError) as exc:
            raise MetricSpecError(f"weight and feature angle of {self.name} must be numbers",
                                  argument="metrics") from exc
        if not (math.isfinite(w) and w > 0.0):
            raise MetricSpecError(f"weight of {self.name} must be finite and > 0, got {w!r}",
                                  argument="metrics")
        if not MIN_WEIGHT <= w <= MAX_WEIGHT:
            raise MetricSpecError(f"weight of {self.name} {fmt(w)} is out of range: must lie "
                                  f"in [{fmt(MIN_WEIGHT)}, {fmt(MAX_WEIGHT)}]",
                                  argument="metrics")
        if not math.isfinite(fa):
            raise MetricSpecError(f"feature angle of {self.name} must be finite, got {fa!r}",
                                  argument="metrics")
        if abs(fa) > MAX_ANGLE:
            raise MetricSpecError(f"feature angle of {self.name} {fmt(fa)} rad is out of range: "
                                  f"must lie within +-{fmt(MAX_ANGLE)} rad", argument="metrics")
        if fa != 0.0 and self.name != "parallel_orientation":
            raise MetricSpecError(
                f"only 'parallel_orientation' takes a feature angle, not {self.name!r}",
                argument="metrics",
            )
        object.__setattr__(self, "weight", w)
        object.__setattr__(self, "feature_angle", fa)

    @property
    def kind(self) -> str:
        """``"displacement"`` or ``"angular"``."""
        return "displacement" if self.name in DISPLACEMENT_METRICS else "angular"

    def to_string(self) -> str:
        """Canonical text: ``NAME``, ``WEIGHT*NAME``, ``parallel_orientation(DEG)``."""
        text = self.name
        if self.name == "parallel_orientation":
            text += f"({_format_degrees(self.feature_angle)})"
        if self.weight != 1.0:
            text = f"{_format_number(self.weight, float)}*{text}"
        return text


def _number_text(x: float) -> list[str]:
    """Candidate texts for ``x``, shortest first, none containing ``+`` (a term separator)."""
    out = []
    for digits in range(0, 18):
        s = f"{x:.{digits}f}"
        if "." in s:
            s = s.rstrip("0").rstrip(".")
        out.append(s)
    for digits in range(1, 18):
        out.append(format(x, f".{digits}g").replace("e+", "e"))
    out.append(repr(x).replace("e+", "e"))
    return out


def _format_number(x: float, parse: Any) -> str:
    """Shortest text ``s`` of ``x`` with ``parse(float(s)) == target``; ``parse`` maps back."""
    target = parse(x)
    good = [s for s in _number_text(x) if parse(float(s)) == target]
    return min(good, key=len) if good else repr(x).replace("e+", "e")


def _format_degrees(rad: float) -> str:
    """Degrees text that parses (via ``math.radians``) back to exactly ``rad`` if possible.

    Only if no float's radians equal ``rad`` exactly (possible for a hand-made
    :class:`Term`, never for a parsed one) is the nearest degree text returned.
    """
    deg = math.degrees(rad)
    candidates = [deg]
    lo = hi = deg
    for _ in range(4):
        lo, hi = math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf)
        candidates += [lo, hi]
    for cand in candidates:
        if math.radians(cand) == rad:
            return _format_number(cand, math.radians)
    return _format_number(deg, float)


@dataclass(frozen=True)
class ObjectMetric:
    """The combined metric of one object: weighted displacement and angular terms.

    Combination (report 8.2): all displacement terms combine into one target
    position, all angular terms into one target angle. Each displacement term's
    minimiser gives a displacement vector ``dX_k`` from the imitator's pose at the
    previous sub-goal; weights are normalised to sum 1 within each kind.

    * ``combination="vector"`` (default): ``dX = sum w_k dX_k``, the average of the
      displacement vectors the report describes in words.
    * ``combination="polar"``: the report's polar formula done correctly:
      ``|dX| = sum w_k |dX_k|`` and the direction is the weighted *circular* mean
      (``atan2`` of the mean unit vector) of the terms' directions, zero-length
      terms excluded from the direction; when that mean is undefined (directions
      cancel) we fall back to the vector average. Departures: the report's
      ``phi = sum w_k tan^-1(dy_k/dx_k)`` loses the quadrant (``tan^-1`` folds
      left-pointing vectors onto right-pointing ones), divides by zero at
      ``dx = 0``, averages 179 and -179 degrees to 0 instead of 180, and does not
      normalise the weights.
    * Angular terms always combine by the weighted circular mean of their target
      angles; when it is undefined (e.g. two opposite targets of equal weight) the
      target of the highest-weight term (the first on ties) is used.
    * A single term of a kind gives exactly that metric's minimiser.
    * No displacement term: the position stays at the imitator's previous pose
      (report 10.1, "the objects will simply stay still"); no angular term: the
      angle stays likewise. An aspect without terms contributes 0 to the errors.
    * ``symmetric=True``: rectangular blocks look the same after a half turn, so
      angles are taken modulo pi: the angular terms' targets are averaged as axes
      (circular mean of doubled angles, halved), the target is the equivalent angle
      nearest the imitator's previous angle, and the angle error is the smaller of
      the errors to the two equivalents (so it lies in [0, pi/2]).

    Attributes:
        terms: the terms, in spec order; empty means ``"none"``.
        combination: ``"vector"`` or ``"polar"``.
        symmetric: angles modulo pi.
    """

    terms: tuple[Term, ...] = ()
    combination: str = "vector"
    symmetric: bool = False

    def __post_init__(self) -> None:
        """Validate terms (no metric twice), combination and symmetric flag."""
        terms = tuple(self.terms)
        for t in terms:
            if not isinstance(t, Term):
                raise MetricSpecError(f"terms must be Term objects, got {t!r:.60}",
                                      argument="metrics")
        names = [t.name for t in terms]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise MetricSpecError(f"metric listed twice for one object: {choices_text(dup)}",
                                  argument="metrics")
        if self.combination not in COMBINATIONS:
            raise MetricSpecError(
                f"unknown combination {self.combination!r}; expected {choices_text(COMBINATIONS)}",
                argument="combination",
            )
        if not isinstance(self.symmetric, (bool, np.bool_)):
            raise MetricSpecError(f"must be True or False, got {self.symmetric!r}",
                                  argument="symmetric")
        object.__setattr__(self, "terms", terms)
        object.__setattr__(self, "symmetric", bool(self.symmetric))
        # derived, cached (the dataclass is frozen): the solver asks for them per object
        object.__setattr__(self, "_displacement_terms",
                           tuple(t for t in terms if t.kind == "displacement"))
        object.__setattr__(self, "_angular_terms", tuple(t for t in terms if t.kind == "angular"))
        object.__setattr__(self, "_uses_relative_position",
                           any(t.name == "relative_position" for t in terms))

    @property
    def displacement_terms(self) -> tuple[Term, ...]:
        """The displacement terms, in spec order."""
        return self._displacement_terms  # type: ignore[attr-defined,no-any-return]

    @property
    def angular_terms(self) -> tuple[Term, ...]:
        """The angular terms, in spec order."""
        return self._angular_terms  # type: ignore[attr-defined,no-any-return]

    @property
    def uses_displacement(self) -> bool:
        """Whether any displacement term is present."""
        return bool(self.displacement_terms)

    @property
    def uses_angle(self) -> bool:
        """Whether any angular term is present."""
        return bool(self.angular_terms)

    @property
    def uses_relative_position(self) -> bool:
        """Whether a ``relative_position`` term is present (it depends on other objects)."""
        return self._uses_relative_position  # type: ignore[attr-defined,no-any-return]

    def _target_position(self, ctx: EffectContext, i: int) -> FloatArray:
        start = np.asarray(ctx.imitator_before[i, :2], dtype=np.float64)
        terms = self.displacement_terms
        if not terms:
            return start.copy()
        targets = [_POSITION_MINIMISERS[t.name](ctx, i) for t in terms]
        if len(terms) == 1:
            return targets[0]
        w = np.array([t.weight for t in terms], dtype=np.float64)
        w = w / np.sum(w)
        d = np.array(targets) - start  # (K, 2)
        vector = np.sum(w[:, None] * d, axis=0)
        if self.combination == "vector":
            return np.asarray(start + vector, dtype=np.float64)
        lengths = np.hypot(d[:, 0], d[:, 1])
        length = float(np.sum(w * lengths))
        moving = lengths > _ZERO_LENGTH
        if not np.any(moving):
            return start.copy()
        phi = circular_mean(np.arctan2(d[moving, 1], d[moving, 0]), w[moving])
        if phi is None:
            return np.asarray(start + vector, dtype=np.float64)
        return np.asarray(start + length * np.array([math.cos(phi), math.sin(phi)]),
                          dtype=np.float64)

    def _target_angle(self, ctx: EffectContext, i: int) -> float:
        start = float(ctx.imitator_before[i, 2])
        terms = self.angular_terms
        if not terms:
            return start
        angles = np.array([_term_angle(t.name, ctx, i, t.feature_angle) for t in terms])
        if len(terms) == 1:
            theta = float(angles[0])
        else:
            w = np.array([t.weight for t in terms], dtype=np.float64)
            factor = 2.0 if self.symmetric else 1.0
            mean = circular_mean(factor * angles, w)
            if mean is None:
                theta = float(angles[int(np.argmax(w))])
            else:
                theta = _wrap1(mean / factor)
        if self.symmetric:
            d = float(angle_diff(theta, start))
            if d > math.pi / 2:
                d -= math.pi
            elif d <= -math.pi / 2:
                d += math.pi
            theta = _wrap1(start + d)
        return theta

    def target(self, ctx: EffectContext, i: int) -> FloatArray:
        """The ``(3,)`` pose ``(x, y, theta)`` minimising this combined metric for object ``i``."""
        k = ctx._index(i)
        xy = self._target_position(ctx, k)
        return np.array([xy[0], xy[1], self._target_angle(ctx, k)], dtype=np.float64)

    def errors(self, proposed: ArrayLike, target: ArrayLike) -> tuple[float, float]:
        """``(position error [m], |angle error| [rad])`` of ``proposed`` against ``target``.

        The angle error is in [0, pi] ([0, pi/2] if ``symmetric``); an aspect the
        metric does not use (no displacement or no angular term) reports 0.
        """
        p = _check_shape(proposed, (3,), "proposed", exact_ndim=1)
        t = _check_shape(target, (3,), "target", exact_ndim=1)
        pos, ang = _errors_core(p, t, self.uses_displacement, self.uses_angle, self.symmetric)
        return float(pos), float(ang)

    def value(self, proposed: ArrayLike, target: ArrayLike,
              angle_weight: float = DEFAULT_ANGLE_WEIGHT) -> float:
        """``position error + angle_weight * angle error``: ``>= 0``, exactly 0 at ``target``.

        ``angle_weight`` is in metres per radian (default: 1 cm weighs as 5 degrees).
        """
        w = _check_angle_weight(angle_weight)
        pos, ang = self.errors(proposed, target)
        return pos + w * ang

    def to_string(self) -> str:
        """Canonical spec text, e.g. ``"absolute_displacement+orientation"`` or ``"none"``.

        Only the terms are written; ``combination`` and ``symmetric`` are not part
        of the text (they are arguments of :func:`parse_metrics`).
        """
        if not self.terms:
            return _NONE
        return "+".join(t.to_string() for t in self.terms)


@dataclass(frozen=True)
class MetricSpec:
    """The metrics of every object of a scenario, in object order.

    Attributes:
        objects: object names (unique).
        per_object: one :class:`ObjectMetric` per object.
    """

    objects: tuple[str, ...]
    per_object: tuple[ObjectMetric, ...]
    _index: dict[str, int] = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        """Validate names, lengths and the object count ``relative_position`` needs."""
        objects = tuple(self.objects)
        per_object = tuple(self.per_object)
        _check_objects(objects)
        if len(per_object) != len(objects):
            raise MetricSpecError(
                f"{len(per_object)} object metrics for {len(objects)} objects",
                argument="metrics",
            )
        for m in per_object:
            if not isinstance(m, ObjectMetric):
                raise MetricSpecError(f"per_object must hold ObjectMetric, got {m!r:.60}",
                                      argument="metrics")
        if len(objects) < 2:
            for name, m in zip(objects, per_object):
                if m.uses_relative_position:
                    raise MetricSpecError(
                        f"relative_position (object {name!r}) needs at least 2 objects, "
                        f"got {len(objects)}",
                        argument="metrics",
                    )
        object.__setattr__(self, "objects", objects)
        object.__setattr__(self, "per_object", per_object)
        object.__setattr__(self, "_index", {n: k for k, n in enumerate(objects)})

    def __getitem__(self, key: str | int) -> ObjectMetric:
        """The :class:`ObjectMetric` of an object, by name or index."""
        if isinstance(key, str):
            if key not in self._index:
                raise MetricSpecError(
                    f"unknown object {key!r}; expected {choices_text(self.objects)}",
                    argument="metrics",
                )
            return self.per_object[self._index[key]]
        return self.per_object[operator.index(key)]

    def __len__(self) -> int:
        """Number of objects."""
        return len(self.objects)

    def to_string(self) -> str:
        """Canonical per-object text ``"red=...,green=...,blue=..."``.

        ``parse_metrics(spec.to_string(), spec.objects) == spec`` holds for specs with
        the default ``combination`` and ``symmetric`` (pass the same keywords otherwise).
        """
        return ",".join(f"{n}={m.to_string()}" for n, m in zip(self.objects, self.per_object))

    def __str__(self) -> str:
        """Same as :meth:`to_string`."""
        return self.to_string()

    @property
    def uses_angle(self) -> bool:
        """Whether any object has an angular term."""
        return any(m.uses_angle for m in self.per_object)

    @property
    def uses_displacement(self) -> bool:
        """Whether any object has a displacement term."""
        return any(m.uses_displacement for m in self.per_object)

    @property
    def aspects(self) -> frozenset[str]:
        """Aspects of behaviour measured (Table 2): ``{"effects"}``, or empty if all ``none``.

        The library only defines effect metrics (report section 8); the return type
        is a set so that :mod:`alice_gym.core.taxonomy` can stay general.
        """
        return frozenset({"effects"}) if any(m.terms for m in self.per_object) else frozenset()

    def targets(self, ctx: EffectContext) -> FloatArray:
        """``(N, 3)`` target poses of every object, each from its own metric and ``ctx``."""
        if ctx.n_objects != len(self.objects):
            raise MetricSpecError(
                f"context has {ctx.n_objects} objects, spec has {len(self.objects)}",
                argument="ctx",
            )
        return np.array([m.target(ctx, k) for k, m in enumerate(self.per_object)])

    def _masks(self) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]]:
        use_pos = np.array([m.uses_displacement for m in self.per_object], dtype=bool)
        use_ang = np.array([m.uses_angle for m in self.per_object], dtype=bool)
        sym = np.array([m.symmetric for m in self.per_object], dtype=bool)
        return use_pos, use_ang, sym

    def _pair(self, proposed: ArrayLike, targets: ArrayLike,
              ndim: int | None) -> tuple[FloatArray, FloatArray]:
        n = len(self.objects)
        p = _check_shape(proposed, (n, 3), "proposed", exact_ndim=ndim)
        t = _check_shape(targets, (n, 3), "targets", exact_ndim=ndim)
        try:
            np.broadcast_shapes(p.shape, t.shape)
        except ValueError as exc:
            raise MetricSpecError(f"shapes {p.shape} and {t.shape} do not match",
                                  argument="targets") from exc
        return p, t

    def aspect_masks(self) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_]]:
        """Per object: uses displacement, uses an angle, symmetric (``(N,)`` bools each)."""
        use_pos, use_ang, sym = self._masks()
        return use_pos.copy(), use_ang.copy(), sym.copy()

    def error_function(self) -> Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]:
        """A fast ``(proposed, targets) -> (pos_err, ang_err)`` for trusted float64 arrays.

        The same computation as :meth:`errors` and :meth:`batch_values` (any
        leading shape), without input validation: for environments' hot loops.
        """
        use_pos, use_ang, sym = self._masks()

        def errors(proposed: FloatArray, targets: FloatArray) -> tuple[FloatArray, FloatArray]:
            return _errors_core(proposed, targets, use_pos, use_ang, sym)

        return errors

    def cost_function(
        self, angle_weight: float, position_tolerance: float, angle_tolerance: float
    ) -> Callable[[FloatArray, FloatArray], tuple[float, bool]]:
        """A fast ``(proposed, targets) -> (summed value, within tolerances)`` for one configuration.

        ``proposed`` and ``targets`` are trusted ``(N, 3)`` float64 arrays.  The
        value is ``sum(pos + angle_weight * ang)`` and the flag says whether every
        object's errors are within both tolerances, with the formulas of
        :func:`_errors_core` written in plain Python (faster than numpy for a
        handful of objects); the ALICE loop scores sequences with it.
        """
        w = _check_angle_weight(angle_weight)
        masks = [tuple(bool(v) for v in m) for m in zip(*(x.tolist() for x in self._masks()))]
        p_tol, a_tol = float(position_tolerance), float(angle_tolerance)
        hypot, pi, two_pi = math.hypot, math.pi, 2.0 * math.pi

        def cost(proposed: FloatArray, targets: FloatArray) -> tuple[float, bool]:
            total, ok = 0.0, True
            for (use_pos, use_ang, sym), (x, y, t), (tx, ty, tt) in zip(
                masks, proposed.tolist(), targets.tolist()
            ):
                pos = hypot(x - tx, y - ty) if use_pos else 0.0
                ang = 0.0
                if use_ang:
                    ang = abs((t - tt + pi) % two_pi - pi)
                    if sym:
                        ang = min(ang, pi - ang)
                total += pos + w * ang
                ok = ok and pos <= p_tol and ang <= a_tol
            return total, ok

        return cost

    def errors(self, proposed: ArrayLike, targets: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Per-object ``(position errors (N,), angle errors (N,))`` of ``(N, 3)`` poses.

        Each object's errors are its :meth:`ObjectMetric.errors`.
        """
        p, t = self._pair(proposed, targets, 2)
        return _errors_core(p, t, *self._masks())

    def values(self, proposed: ArrayLike, targets: ArrayLike,
               angle_weight: float = DEFAULT_ANGLE_WEIGHT) -> FloatArray:
        """Per-object values ``(N,)``: ``position error + angle_weight * angle error``."""
        w = _check_angle_weight(angle_weight)
        pos, ang = self.errors(proposed, targets)
        return np.asarray(pos + w * ang, dtype=np.float64)

    def batch_values(self, proposed: ArrayLike, targets: ArrayLike,
                     angle_weight: float = DEFAULT_ANGLE_WEIGHT) -> FloatArray:
        """Vectorised :meth:`values` over leading axes: ``(B, N, 3)`` -> ``(B, N)``.

        Any leading shape ``(..., N, 3)`` works and the two arguments broadcast
        (e.g. one ``(N, 3)`` target against a batch). No Python loop over the batch,
        so a Gymnasium ``compute_reward`` for HER can call it directly.
        """
        w = _check_angle_weight(angle_weight)
        p, t = self._pair(proposed, targets, None)
        pos, ang = _errors_core(p, t, *self._masks())
        return np.asarray(pos + w * ang, dtype=np.float64)


# ----------------------------------------------------------------------- parsing


def _check_objects(objects: Sequence[str]) -> None:
    if len(objects) == 0:
        raise MetricSpecError("there must be at least one object", argument="objects")
    seen: set[str] = set()
    for name in objects:
        if not isinstance(name, str) or not name.strip() or name != name.strip():
            raise MetricSpecError(f"object names must be non-empty trimmed strings, got {name!r:.60}",
                                  argument="objects")
        if any(c in name for c in "=,+*()"):
            raise MetricSpecError(f"object name {name!r:.60} must not contain '=,+*()'",
                                  argument="objects")
        if name in seen:
            raise MetricSpecError(f"duplicate object name {name!r:.60}", argument="objects")
        seen.add(name)


def _parse_float(text: str, what: str) -> float:
    """A spec number, by the project's one grammar (:func:`alice_gym.core.numeric.parse_number`:
    ASCII sign, digits, point, exponent; no ``1_0``, no non-ASCII digits, no inf/nan)."""
    return parse_number(text, what, argument="metrics", error=MetricSpecError)


def _parse_term(text: str) -> Term:
    body = text.strip()
    weight = 1.0
    if "*" in body:
        w_text, body = body.split("*", 1)
        weight = _parse_float(w_text.strip(), "weight")
        if weight <= 0.0:
            raise MetricSpecError(f"weight {quote(w_text)} must be > 0", argument="metrics")
        body = body.strip()
    feature = 0.0
    if "(" in body:
        if not body.endswith(")"):
            raise MetricSpecError(f"unbalanced parenthesis in term {quote(text)}",
                                  argument="metrics")
        name, arg = body[:-1].split("(", 1)
        name = name.strip()
        if name != "parallel_orientation":
            if name not in METRIC_NAMES:
                raise MetricSpecError(_unknown_metric_message(name), argument="metrics")
            raise MetricSpecError(
                f"only 'parallel_orientation(DEGREES)' takes an argument, not {quote(name)}",
                argument="metrics",
            )
        feature = math.radians(_parse_float(arg.strip(), "feature angle (degrees)"))
    else:
        name = body
    if name == _NONE:
        raise MetricSpecError("'none' cannot be combined with other terms", argument="metrics")
    if name not in METRIC_NAMES:
        raise MetricSpecError(_unknown_metric_message(name), argument="metrics")
    return Term(name, weight, feature)


def _parse_object_metric(text: str, combination: str, symmetric: bool,
                         who: str = "") -> ObjectMetric:
    body = text.strip()
    where = f" for object {who!r}" if who else ""
    if not body:
        raise MetricSpecError(f"empty metric spec{where} (write 'none' for no metric)",
                              argument="metrics")
    if body == _NONE:
        return ObjectMetric((), combination, symmetric)
    parts = _TERM_SPLIT.split(body)  # "+" separates terms, except in exponents like 1e+3
    if any(not p.strip() for p in parts):
        raise MetricSpecError(f"empty term in {quote(body)}{where}", argument="metrics")
    return ObjectMetric(tuple(_parse_term(p) for p in parts), combination, symmetric)


def parse_metrics(
    spec: str | MetricSpec | Mapping[str, str],
    objects: Sequence[str],
    *,
    combination: str = "vector",
    symmetric: bool = False,
) -> MetricSpec:
    """Parse a metric spec into a :class:`MetricSpec` for ``objects``.

    Grammar (whitespace around tokens is ignored)::

        spec      := terms | object "=" terms ("," object "=" terms)*
        object    := an object name | "*"             ("*" = default for the rest)
        terms     := "none" | term ("+" term)*
        term      := [WEIGHT "*"] NAME | [WEIGHT "*"] "parallel_orientation(" DEGREES ")"

    A spec without ``=`` applies to every object. ``parallel_orientation`` without
    an argument means a feature angle of 0; the angle is given in degrees and stored
    in radians. A mapping ``{object or "*": terms}`` is accepted as well; a
    :class:`MetricSpec` is returned as is (reordered to ``objects`` if needed; its
    own combination and symmetric settings are kept).

    Args:
        spec: the spec text, mapping or parsed spec.
        objects: object names in order.
        combination: ``"vector"`` or ``"polar"`` for every object (see :class:`ObjectMetric`).
        symmetric: take angles modulo pi for every object.

    Raises:
        MetricSpecError: (argument ``"metrics"``) for an empty spec, an unknown
            metric or object, an object given twice, objects missing without a ``*``
            default, a bad weight or feature angle, a metric listed twice for one
            object, or ``relative_position`` with fewer than 2 objects.
    """
    if isinstance(objects, str) or not isinstance(objects, Iterable):
        raise MetricSpecError(f"must be a sequence of object names, got {objects!r:.40}",
                              argument="objects")
    objects = tuple(objects)
    _check_objects(objects)
    if combination not in COMBINATIONS:
        raise MetricSpecError(
            f"unknown combination {combination!r}; expected {choices_text(COMBINATIONS)}",
            argument="combination",
        )
    if isinstance(spec, MetricSpec):
        if spec.objects == objects:
            return spec
        if sorted(spec.objects) != sorted(objects):
            raise MetricSpecError(
                f"spec is for objects {choices_text(spec.objects)}, "
                f"expected {choices_text(objects)}",
                argument="metrics",
            )
        return MetricSpec(objects, tuple(spec[n] for n in objects))

    entries: list[tuple[str, str]]
    if isinstance(spec, Mapping):
        entries = _mapping_entries(spec)
    elif isinstance(spec, str):
        text = spec.strip()
        if not text:
            raise MetricSpecError(
                f"empty metric spec; expected terms from {choices_text(METRIC_NAMES)}",
                argument="metrics",
            )
        if "=" not in text:
            if "," in text:
                raise MetricSpecError(
                    f"',' separates per-object specs 'object=terms' (objects "
                    f"{choices_text(objects)}); join terms of one object with '+': {quote(text)}",
                    argument="metrics",
                )
            m = _parse_object_metric(text, combination, symmetric)
            return MetricSpec(objects, tuple(m for _ in objects))
        entries = _text_entries(text, objects)
    else:
        raise MetricSpecError(f"must be a string, mapping or MetricSpec, got {spec!r:.60}",
                              argument="metrics")
    return _per_object_spec(entries, objects, combination, symmetric)


def _mapping_entries(spec: Mapping[Any, Any]) -> list[tuple[str, str]]:
    """The ``(object or "*", terms text)`` entries of a mapping spec."""
    entries = []
    for key, value in spec.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise MetricSpecError(
                f"mapping must be object name -> spec text, got {key!r:.40}: {value!r:.40}",
                argument="metrics",
            )
        entries.append((key.strip(), value))
    if not entries:
        raise MetricSpecError("empty metric spec", argument="metrics")
    return entries


def _text_entries(text: str, objects: tuple[str, ...]) -> list[tuple[str, str]]:
    """The ``(object or "*", terms text)`` entries of ``"object=terms,object=terms"``."""
    entries = []
    for part in text.split(","):
        if not part.strip():
            raise MetricSpecError(f"empty entry in {quote(text)}", argument="metrics")
        if part.count("=") != 1:
            raise MetricSpecError(
                f"entry {quote(part)} must read 'object=terms' "
                f"(objects {choices_text(objects)} or '*')",
                argument="metrics",
            )
        key, value = part.split("=")
        entries.append((key.strip(), value))
    return entries


def _per_object_spec(entries: list[tuple[str, str]], objects: tuple[str, ...],
                     combination: str, symmetric: bool) -> MetricSpec:
    """The :class:`MetricSpec` of per-object entries (``"*"``: the default for the rest)."""
    given: dict[str, ObjectMetric] = {}
    default: ObjectMetric | None = None
    for key, value in entries:
        if key == _DEFAULT_KEY:
            if default is not None:
                raise MetricSpecError("default '*' given twice", argument="metrics")
            default = _parse_object_metric(value, combination, symmetric, "*")
            continue
        if key not in objects:
            raise MetricSpecError(
                f"unknown object {quote(key)}; expected {choices_text(objects + (_DEFAULT_KEY,))}",
                argument="metrics",
            )
        if key in given:
            raise MetricSpecError(f"object {quote(key)} given twice", argument="metrics")
        given[key] = _parse_object_metric(value, combination, symmetric, key)
    missing = [n for n in objects if n not in given]
    if missing and default is None:
        raise MetricSpecError(
            f"no metric for object(s) {choices_text(missing)}; give them or a default '*=...'",
            argument="metrics",
        )
    per_object = tuple(given[n] if n in given else default for n in objects)
    return MetricSpec(objects, per_object)  # type: ignore[arg-type]
