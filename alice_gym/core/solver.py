"""The analytic *how to imitate* solver (report 9.3).

:func:`solve` replays the model's sub-goals and, from the imitator's own start
configuration, produces for every sub-goal and object the pose that minimises
the given effect metric, the pose actually reachable in the 2D workspace (table
edges and block collisions), the path there, and the residual metric value.
The result is an embodiment-independent :class:`~alice_gym.core.recipe.Recipe`.

Sub-goal ``k`` is the model's change from critical frame ``k-1`` to ``k``.
Sub-goal 0 compares the model's first frame with itself: it is a no-op under
relative metrics, while absolute metrics (``absolute_displacement``,
``orientation``, ``parallel_orientation``) make the initial adjustment the
report describes in 10.1, and ``relative_position`` first forms the model's
arrangement.

Solving order and dependencies
------------------------------
(``order="dependency"``, the default; ``order="objects"`` is the report's;
``order="search"`` tries other orders when a move is blocked, see :func:`solve`.)
Within a sub-goal, objects are moved one at a time (as the report's single
manipulator does), each with the others as obstacles at their current poses.
An embodiment that moves one object at a time must follow the recipe's
``order`` for the recipe's collision-freeness to hold.
Objects whose metric does not involve ``relative_position`` go first, in the
demonstration's object order; then the ``relative_position`` objects, in object
order.  A ``relative_position`` object builds its triangle (similarity
transform) on the *achieved* poses of the objects already moved in this
sub-goal and the previous poses of those not yet moved.  A cycle among
some of the objects is thereby resolved in one Gauss-Seidel pass in object
order: a later one sees the earlier one's new pose, never the reverse.

When *every* object is under ``relative_position`` the metrics only ask that
the imitator's arrangement be a direct similarity image of the model's.  The
joint minimiser is then used instead of the one-pass cycle: the least-squares
similarity ``T`` that maps the model's configuration at the previous sub-goal
onto the imitator's, applied to the model's configuration at this one
(``target_i = T(model_after_i)``).  All objects' relative-position metrics are
zero there at once, since each object's triangle with the others is the
model's; the one-pass cycle would instead drift, each object fitting to
others that are about to move.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alice_gym.core.angles import angle_diff
from alice_gym.core.errors import ConfigurationError, MetricSpecError, choices_text
from alice_gym.core.metrics import (
    DEFAULT_ANGLE_WEIGHT,
    EffectContext,
    MetricSpec,
    parse_metrics,
    similarity_transform,
)
from alice_gym.core.metrics import _wrap1 as _wrap_scalar
from alice_gym.core.motion import BLOCKED_POLICIES, Move, Obstacles, move_object
from alice_gym.core.numeric import fmt
from alice_gym.core.recipe import Recipe
from alice_gym.core.types import Subgoals, check_poses_array
from alice_gym.core.validate import check_choice, resolve_options
from alice_gym.core.workspace import (
    MAX_TABLE_SIZE,
    Workspace,
    default_footprint,
    validate_configuration,
)

__all__ = ["solve", "SolveOptions", "solve_order", "ideal_targets", "ideal_targets_in", "target_function",
           "joint_similarity", "BLOCKED_POLICIES", "SOLVE_ORDERS", "SEARCH_MAX_OBJECTS"]


SOLVE_ORDERS = ("dependency", "objects", "search")


def _check_spec(spec: object) -> None:
    """Raise :class:`MetricSpecError` unless ``spec`` is a parsed :class:`MetricSpec`."""
    if not isinstance(spec, MetricSpec):
        raise MetricSpecError(f"must be a MetricSpec (from parse_metrics), got "
                              f"{type(spec).__name__} {spec!r:.40}", argument="spec")


def solve_order(spec: MetricSpec, mode: str = "dependency") -> list[int]:
    """Object indices in solving order (module docstring: dependencies).

    ``mode="objects"`` is the report's order (the demonstration's object order,
    whatever the metrics), ``"dependency"`` puts ``relative_position`` objects last;
    ``"search"`` starts from the dependency order (:func:`solve` may then pick another).
    """
    _check_spec(spec)
    if not isinstance(mode, str) or mode not in SOLVE_ORDERS:
        raise ConfigurationError(
            f"unknown solving order {mode!r:.40}; valid: {choices_text(SOLVE_ORDERS)}",
            argument="order",
        )
    n = len(spec.objects)
    if mode == "objects":
        return list(range(n))
    relative = [m.uses_relative_position for m in spec.per_object]
    return [i for i in range(n) if not relative[i]] + [i for i in range(n) if relative[i]]


def joint_similarity(
    spec: MetricSpec, model_before: NDArray[np.float64], imitator_before: NDArray[np.float64]
) -> tuple[complex, complex] | None:
    """``(a, b)`` of the joint relative-position solution, or None if some object is not under it.

    See the module docstring: the least-squares direct similarity mapping the
    model's positions at the previous sub-goal onto the imitator's.
    """
    n = len(spec.objects)
    if n < 3 or not all(m.uses_relative_position for m in spec.per_object):
        return None
    return similarity_transform(model_before[:, :2], imitator_before[:, :2])


def _apply_joint(
    target: NDArray[np.float64], joint: tuple[complex, complex], model_after_i: NDArray[np.float64]
) -> NDArray[np.float64]:
    a, b = joint
    z = a * complex(model_after_i[0], model_after_i[1]) + b
    out = target.copy()
    out[0], out[1] = z.real, z.imag
    return out


def ideal_targets(
    spec: MetricSpec,
    model_before: NDArray[np.float64],
    model_after: NDArray[np.float64],
    imitator_before: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The sub-goal's metric targets ``(N, 3)`` if no move were obstructed.

    Same order and dependency rules as :func:`solve`, with each
    ``relative_position`` object building on the targets solved before it.
    """
    _check_spec(spec)
    # validated (and angle-wrapped) once; the per-object contexts reuse the arrays
    return ideal_targets_in(spec, EffectContext(model_before=model_before,
                                                model_after=model_after,
                                                imitator_before=imitator_before))


def ideal_targets_in(spec: MetricSpec, base_ctx: EffectContext) -> NDArray[np.float64]:
    """:func:`ideal_targets` for an already validated context (e.g. one reused per sub-goal)."""
    _check_spec(spec)
    if not isinstance(base_ctx, EffectContext):
        raise MetricSpecError(f"must be an EffectContext, got {type(base_ctx).__name__}",
                              argument="base_ctx")
    working = np.array(base_ctx.imitator_before)
    targets = working.copy()
    joint = joint_similarity(spec, base_ctx.model_before, working)
    per = spec.per_object
    for i in solve_order(spec):
        ctx = base_ctx
        if per[i].uses_relative_position:  # builds on the targets solved so far
            reference = working.copy()
            reference.setflags(write=False)
            ctx = EffectContext.trusted(base_ctx.model_before, base_ctx.model_after,
                                        base_ctx.imitator_before, reference)
        targets[i] = per[i].target(ctx, i)
        if joint is not None:
            targets[i] = _apply_joint(targets[i], joint, base_ctx.model_after[i])
        working[i] = targets[i]
    return targets


# how one object's ideal target follows from the imitator's pose, per single term
_POSITION_FORMS = {"absolute_displacement": "const", "relative_displacement": "plus",
                   "mirror_displacement": "minus"}
_ANGLE_FORMS = {"orientation": "const", "parallel_orientation": "const", "rotation": "plus",
                "mirror_rotation": "minus"}


def _affine_plan(spec: MetricSpec, ctx: EffectContext
                 ) -> list[tuple[str, float, float, str, float]] | None:
    """Per object ``(position form, px, py, angle form, a)``, or None if some object's
    target is not one of the simple forms (several terms of a kind, ``relative_position``,
    ``symmetric``, a non-finite feature angle)."""
    plan = []
    mb, ma = ctx.model_before.tolist(), ctx.model_after.tolist()
    for i, m in enumerate(spec.per_object):
        if m.symmetric or m.uses_relative_position:
            return None
        pos, ang = m.displacement_terms, m.angular_terms
        if len(pos) > 1 or len(ang) > 1:
            return None
        pform, px, py = "keep", 0.0, 0.0
        if pos:
            pform = _POSITION_FORMS[pos[0].name]
            if pform == "const":
                px, py = ma[i][0], ma[i][1]
            else:  # the model's displacement, as the minimisers compute it
                px, py = ma[i][0] - mb[i][0], ma[i][1] - mb[i][1]
        aform, a = "keep", 0.0
        if ang:
            name = ang[0].name
            aform = _ANGLE_FORMS[name]
            if name == "orientation":
                a = ma[i][2]
            elif name == "parallel_orientation":
                if not math.isfinite(ang[0].feature_angle):
                    return None  # the general path raises the minimiser's error
                a = _wrap_scalar(ang[0].feature_angle)
            else:  # the model's smallest turn
                a = float(angle_diff(ctx.model_after[i, 2], ctx.model_before[i, 2]))
        plan.append((pform, px, py, aform, a))
    return plan


def target_function(
    spec: MetricSpec, model_before: NDArray[np.float64], model_after: NDArray[np.float64]
) -> Callable[[ArrayLike], NDArray[np.float64]]:
    """``f(imitator_before) -> (N, 3)``: :func:`ideal_targets` of one model effect, for any
    imitator configuration, prepared once.

    Where every object's metric is at most one displacement and one angular
    term that do not depend on the other objects (no ``relative_position``,
    not ``symmetric``) -- the report's single metrics and their pairs, e.g.
    ``relative_displacement+rotation`` -- each target is the imitator's pose
    plus, minus or replaced by a constant of the model's effect, and ``f``
    computes it in plain Python with the same floating-point operations as the
    minimisers (so the same numbers, bit for bit; tested).  Otherwise ``f`` is
    :func:`ideal_targets_in` on the prepared context.  The model's poses are
    validated here, the imitator's at each call.
    """
    _check_spec(spec)
    ctx = EffectContext(model_before=model_before, model_after=model_after,
                        imitator_before=model_before)  # fmt: skip
    plan = _affine_plan(spec, ctx)
    if plan is None:
        return lambda imitator_before: ideal_targets_in(spec, ctx.with_imitator(imitator_before))
    wrap = _wrap_scalar
    shape = ctx.model_before.shape
    pi = math.pi

    def targets(imitator_before: ArrayLike) -> NDArray[np.float64]:
        try:
            arr = np.asarray(imitator_before, dtype=np.float64)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != shape or not np.isfinite(arr).all():
            arr = ctx.with_imitator(imitator_before).imitator_before  # (raises the error)
        out = []
        for (pform, px, py, aform, a), (x, y, t) in zip(plan, arr.tolist()):
            if not -pi < t <= pi:  # as the validated context wraps it
                t = wrap(t)
            if pform == "plus":
                x, y = x + px, y + py
            elif pform == "minus":
                x, y = x - px, y - py
            elif pform == "const":
                x, y = px, py
            if aform == "plus":
                t = wrap(t + a)
            elif aform == "minus":
                t = wrap(t - a)
            elif aform == "const":
                t = a
            out.append((x, y, t))
        return np.array(out, dtype=np.float64)

    return targets



_Solved = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                list[tuple[NDArray[np.float64], ...]], int]

#: ``order="search"`` tries every order of at most this many objects outside
#: ``relative_position`` (6! = 720 solves), and the dependency order beyond
SEARCH_MAX_OBJECTS = 6


@dataclass(frozen=True)
class _Problem:
    """What :func:`solve` solves: the sub-goals, the parsed metrics, the imitator's start,
    block sizes and table, the blocked-move policy and the residual's metres per radian."""

    subgoals: Subgoals
    spec: MetricSpec
    start: NDArray[np.float64]
    sizes: NDArray[np.float64]
    workspace: Workspace
    on_blocked: str
    angle_weight: float


def _search_order(problem: _Problem) -> tuple[list[int], _Solved]:
    """``order="search"``: the dependency order, unless another order of the objects outside
    ``relative_position`` (those keep their place at the end) blocks strictly fewer moves;
    then the order with the fewest blocked moves, the smallest total residual among those,
    the first in lexicographic order among equals."""
    spec = problem.spec
    base = solve_order(spec, "dependency")
    solved = _solve_sequence(problem, base, use_joint=True)
    free = [i for i in base if not spec[i].uses_relative_position]
    tail = base[len(free):]
    if solved[4] == 0 or len(free) < 2 or len(free) > SEARCH_MAX_OBJECTS:
        return base, solved
    best: tuple[tuple[int, float], list[int], _Solved] | None = None
    for perm in itertools.permutations(free):
        sequence = [*perm, *tail]
        if sequence == base:
            continue
        candidate = _solve_sequence(problem, sequence, use_joint=True)
        key = (candidate[4], float(np.sum(candidate[2])))
        if candidate[4] < solved[4] and (best is None or key < best[0]):
            best = (key, sequence, candidate)
    return (base, solved) if best is None else (best[1], best[2])


def _solve_sequence(problem: _Problem, sequence: list[int], use_joint: bool) -> _Solved:
    """Targets, achieved poses, residuals, paths and the blocked-move count of every sub-goal,
    moving the objects one at a time in ``sequence`` (``use_joint``: the joint
    relative-position minimiser when every object is under it)."""
    subgoals, spec, sizes, workspace = problem.subgoals, problem.spec, problem.sizes, \
        problem.workspace
    on_blocked, angle_weight = problem.on_blocked, problem.angle_weight
    n = len(spec.objects)
    k_count = len(subgoals)
    targets = np.zeros((k_count, n, 3))
    achieved = np.zeros((k_count, n, 3))
    residuals = np.zeros((k_count, n))
    paths: list[tuple[NDArray[np.float64], ...]] = []
    blocked_count = 0
    previous = problem.start.copy()
    for k in range(k_count):
        model_before, model_after = subgoals.model_pair(k)
        working = previous.copy()
        joint = joint_similarity(spec, model_before, previous) if use_joint else None
        step_paths: list[NDArray[np.float64]] = [np.empty((0, 3))] * n
        base_ctx = EffectContext(model_before=model_before, model_after=model_after,
                                 imitator_before=previous)
        for i in sequence:
            ctx = base_ctx
            if spec[i].uses_relative_position:  # builds on the poses solved so far
                ctx = EffectContext(model_before=model_before, model_after=model_after,
                                    imitator_before=previous, imitator_reference=working)
            target = spec[i].target(ctx, i)
            if joint is not None:
                target = _apply_joint(target, joint, model_after[i])
            others = [j for j in range(n) if j != i]
            if np.array_equal(target, working[i]):
                move = Move(target.copy(), np.stack([target, target]), False)
            else:
                obstacles = Obstacles(working[others], sizes[others], workspace)
                move = move_object(working[i], target, sizes[i], obstacles, on_blocked)
            working[i] = move.achieved
            targets[k, i] = target
            residuals[k, i] = spec[i].value(move.achieved, target, angle_weight=angle_weight)
            step_paths[i] = move.path
            blocked_count += int(move.blocked)
        achieved[k] = working
        paths.append(tuple(step_paths))
        previous = working
    return targets, achieved, residuals, paths, blocked_count

def _check_solve_args(subgoals: object, workspace: object, on_blocked: object, order: object,
                      angle_weight: object) -> None:
    """The project's error for a wrong-type or unknown argument of :func:`solve`."""
    if not isinstance(subgoals, Subgoals):
        raise ConfigurationError(f"must be alice_gym.core.types.Subgoals (from extract_subgoals), "
                                 f"got {type(subgoals).__name__} {subgoals!r:.40}",
                                 argument="subgoals")
    if workspace is not None and not isinstance(workspace, Workspace):
        raise ConfigurationError(f"must be an alice_gym.core.workspace.Workspace or None, got "
                                 f"{type(workspace).__name__} {workspace!r:.40}",
                                 argument="workspace")
    check_choice(on_blocked, BLOCKED_POLICIES, "on_blocked", "blocked-move policy")
    check_choice(order, SOLVE_ORDERS, "order", "solving order")
    if isinstance(angle_weight, bool) or \
            not isinstance(angle_weight, (int, float, np.integer, np.floating)) or \
            not (math.isfinite(angle_weight) and 0 <= angle_weight <= MAX_ANGLE_WEIGHT):
        raise ConfigurationError(f"must be a number of metres per radian in [0, "
                                 f"{fmt(MAX_ANGLE_WEIGHT)}], got {angle_weight!r:.40}",
                                 argument="angle_weight")


def _solve_footprints(footprints: ArrayLike | None, subgoals: Subgoals) -> NDArray[np.float64]:
    """The ``(N, 2)`` block sizes :func:`solve` uses, validated."""
    objects = subgoals.objects
    n = len(objects)
    if footprints is None:
        footprints = (
            subgoals.footprints
            if subgoals.footprints is not None
            else [default_footprint(o) for o in objects]
        )
    try:
        sizes = np.asarray(footprints, dtype=np.float64).reshape(n, 2)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"must be ({n}, 2) lengths in metres, got {footprints!r:.40}",
                                 argument="footprints") from exc
    if not (np.all(np.isfinite(sizes)) and np.all(sizes > 0)
            and np.all(sizes <= MAX_TABLE_SIZE)):
        raise ConfigurationError(f"must be positive finite (length, width) in metres, at most "
                                 f"{fmt(MAX_TABLE_SIZE)} m", argument="footprints")
    return sizes


#: The largest ``angle_weight`` (metres per radian) :func:`solve` accepts: beyond it the
#: position error no longer counts in a residual.
MAX_ANGLE_WEIGHT = 1e6


@dataclass(frozen=True)
class SolveOptions:
    """The keyword-only options of :func:`solve` (see it for their meaning)."""

    footprints: ArrayLike | None = None
    combination: str = "vector"
    symmetric: bool = False
    angle_weight: float = DEFAULT_ANGLE_WEIGHT
    order: str = "dependency"


def solve(
    subgoals: Subgoals,
    metrics: str | MetricSpec | Mapping[str, str],
    imitator_start: ArrayLike,
    workspace: Workspace | None = None,
    on_blocked: str = "stop",
    *,
    options: SolveOptions | None = None,
    **overrides: Any,
) -> Recipe:
    """Produce the embodiment-independent recipe for imitating ``subgoals``.

    The keyword-only arguments below (``footprints`` to ``order``) are the fields of
    :class:`SolveOptions`: give them one by one, or as ``options`` (a keyword given as
    well overrides its field).

    Args:
        subgoals: the model's critical points (:func:`alice_gym.extract_subgoals`).
        metrics: a metric spec string (e.g. ``"relative_displacement+rotation"`` or
            ``"red=absolute_displacement,green=relative_displacement,blue=relative_position"``),
            a per-object mapping, or a parsed :class:`~alice_gym.core.metrics.MetricSpec`.
        imitator_start: ``(N, 3)`` the imitator's initial configuration (metres,
            radians), objects in ``subgoals.objects`` order.
        workspace: the imitator's table; defaults to the demonstration's, else
            the report's 0.5 m x 0.5 m.
        on_blocked: ``"stop"`` (the report's: move until contact), ``"clamp"``
            or ``"plan"``; see :mod:`alice_gym.core.motion`.
        footprints: ``(N, 2)`` block sizes; defaults to ``subgoals.footprints``,
            else the report's sizes by object name.
        combination: how several displacement terms of one object combine
            (``"vector"`` or ``"polar"``, see :mod:`alice_gym.core.metrics`), used
            when ``metrics`` is a string or mapping.
        symmetric: treat blocks as symmetric under a half turn for angular metrics.
        angle_weight: metres per radian in the residual (default: 1 cm ~ 5 deg).
        order: ``"dependency"`` (default: ``relative_position`` objects after the
            others, which they build on) or ``"objects"`` (the report's order:
            each object in turn sees the others where they are when its turn
            comes, so a relative-position object lags one move behind those
            moved after it; this reproduces report 10.2's third case) or
            ``"search"``: the dependency order unless another order of the objects
            outside ``relative_position`` blocks strictly fewer moves (all orders
            of up to :data:`SEARCH_MAX_OBJECTS` such objects are tried, only when
            the dependency order is blocked; the fewest blocked moves, then the
            smallest total residual, wins).  One order serves every sub-goal.  A
            departure from the report, whose solver moves the objects in a fixed
            order until contact; results are those of ``"dependency"`` wherever it
            is not blocked.

    Returns:
        A :class:`~alice_gym.core.recipe.Recipe` with ``K = len(subgoals)`` sub-goals.

    Raises:
        ConfigurationError: a wrong-type ``subgoals`` or ``workspace``, unknown
            ``on_blocked`` or ``order``, bad ``footprints`` or ``angle_weight``.
        MetricSpecError: a bad metric spec.
        WorkspaceError: the start configuration is off the table or overlapping.
    """
    opts = resolve_options("solve", SolveOptions, options, overrides)
    order, angle_weight = opts.order, opts.angle_weight
    _check_solve_args(subgoals, workspace, on_blocked, order, angle_weight)
    objects = tuple(subgoals.objects)
    n = len(objects)
    spec = parse_metrics(metrics, objects, combination=opts.combination,
                         symmetric=opts.symmetric)
    start = check_poses_array(imitator_start, n, ndim=2, argument="imitator_start")
    if workspace is None:
        workspace = subgoals.workspace or Workspace()
    sizes = _solve_footprints(opts.footprints, subgoals)
    validate_configuration(
        start, sizes, objects, workspace, what="imitator start", argument="imitator_start"
    )

    problem = _Problem(subgoals, spec, start, sizes, workspace, on_blocked, angle_weight)
    if order == "search":
        sequence, (targets, achieved, residuals, paths, blocked_count) = _search_order(problem)
    else:
        sequence = solve_order(spec, order)
        targets, achieved, residuals, paths, blocked_count = _solve_sequence(
            problem, sequence, use_joint=order == "dependency")
    info: dict[str, Any] = {"blocked_moves": blocked_count}
    return Recipe(
        objects=objects,
        metrics=spec.to_string(),
        granularity=subgoals.granularity,
        frames=subgoals.frames.copy(),
        start=start,
        targets=targets,
        achieved=achieved,
        paths=tuple(paths),
        residuals=residuals,
        on_blocked=on_blocked,
        order=tuple(objects[i] for i in sequence),
        info=info,
    )
