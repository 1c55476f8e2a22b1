"""Moving one block through the 2D workspace (report 9.3): collision-checked motion.

The report's "simple simulation of the 2D workspace" moves (and rotates) a block
along a straight line "until it reaches an obstacle ... and then stops".  This
module offers that policy and two more, for a move that is blocked:

``stop``
    the report's behaviour: move along the straight segment (position and
    angle interpolated together) until first contact, and stay there.
``clamp``
    stop at the free pose on the straight segment that is nearest to the
    target, even if an obstacle lies between.  This models an embodiment
    that lifts blocks over others (the manipulator); the recorded path has
    only the two end way-points, both free.
``plan``
    find a collision-free path around obstacles to the target on a grid of
    the configuration space (fixed orientation while translating, rotating
    at the start or the end), or to the nearest reachable pose when the
    target itself is occupied or off the table; then shortcut the grid path
    to a few straight, swept-checked segments.

Whatever the policy, every returned way-point is free: footprint on the table
and overlap with every obstacle below
:data:`~alice_gym.core.workspace.OVERLAP_AREA_TOLERANCE`.  Straight segments are
checked by sampling poses at most :data:`SWEEP_STEP` metres and
:data:`SWEEP_ANGLE_STEP` radians apart (blocks are at least 5 cm wide, so no
obstacle can hide between samples), after a fast conservative test on the
convex hull of the swept footprints.

Geometry goes through shapely's vectorised functions; shortest paths through
scipy's sparse-graph Dijkstra.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from alice_gym.core.angles import angle_diff, wrap_angle
from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.workspace import (
    EDGE_TOLERANCE,
    OVERLAP_AREA_TOLERANCE,
    Workspace,
    footprint_corners,
)

__all__ = [
    "BLOCKED_POLICIES",
    "Obstacles",
    "Move",
    "move_object",
    "segment_poses",
    "SWEEP_STEP",
    "SWEEP_ANGLE_STEP",
    "PLAN_RESOLUTION",
]

BLOCKED_POLICIES = ("stop", "clamp", "plan")
#: Largest distance (m) between two checked poses along a straight segment.
SWEEP_STEP = 0.002
#: Largest angle (rad) between two checked poses along a straight segment.
SWEEP_ANGLE_STEP = math.radians(2.0)
#: Grid spacing (m) of the ``plan`` policy's configuration-space search.
PLAN_RESOLUTION = 0.005
#: Bisection steps used to locate the contact pose on a segment (2 mm / 2**12).
_BISECTION_STEPS = 12
#: The motion module's own notion of "free" is stricter than the validation's
#: (:func:`~alice_gym.core.workspace.configuration_problems`), so that every pose it
#: returns passes validation with margin, whatever the floating-point noise of
#: the polygon operations.
_STRICT_AREA = OVERLAP_AREA_TOLERANCE * 0.01
_STRICT_EDGE = -EDGE_TOLERANCE

_UNIT_RECT = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])


def _corners_many(poses: NDArray[np.float64], size: NDArray[np.float64]) -> NDArray[np.float64]:
    """Corners ``(M, 4, 2)`` of one footprint size at ``M`` poses (vectorised)."""
    local = _UNIT_RECT * size[:2]
    c = np.cos(poses[:, 2])[:, None]
    s = np.sin(poses[:, 2])[:, None]
    x = local[None, :, 0] * c - local[None, :, 1] * s + poses[:, 0:1]
    y = local[None, :, 0] * s + local[None, :, 1] * c + poses[:, 1:2]
    return np.stack([x, y], axis=-1)


class Obstacles:
    """The other blocks' footprints, prepared for fast repeated queries.

    Args:
        poses: ``(M, 3)`` obstacle poses.
        sizes: ``(M, 2)`` obstacle footprints (length, width).
        workspace: the table whose edges confine the moving block.
    """

    def __init__(self, poses: ArrayLike, sizes: ArrayLike, workspace: Workspace) -> None:
        if not isinstance(workspace, Workspace):
            raise ConfigurationError(f"must be an alice_gym.core.workspace.Workspace, got "
                                     f"{type(workspace).__name__} {workspace!r:.40}",
                                     argument="workspace")
        self.workspace = workspace
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(sizes, dtype=np.float64).reshape(-1, 2)
        self.count = len(p)
        if self.count:
            polys = shapely.polygons([footprint_corners(p[j], f[j]) for j in range(self.count)])
            self.union = shapely.union_all(polys)
            shapely.prepare(self.union)
        else:
            self.union = None

    def free(self, poses: ArrayLike, size: ArrayLike) -> NDArray[np.bool_]:
        """For each pose ``(M, 3)``: is the footprint on the table and clear of obstacles?"""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        corners = _corners_many(p, np.asarray(size, dtype=np.float64))
        t = _STRICT_EDGE
        ws = self.workspace
        ok = (
            (corners[..., 0].min(axis=1) >= -t)
            & (corners[..., 0].max(axis=1) <= ws.width + t)
            & (corners[..., 1].min(axis=1) >= -t)
            & (corners[..., 1].max(axis=1) <= ws.height + t)
        )
        if self.union is None or not ok.any():
            return ok
        idx = np.flatnonzero(ok)
        polys = shapely.polygons(corners[idx])
        touching = shapely.intersects(self.union, polys)
        if touching.any():
            hit = idx[touching]
            area = shapely.area(shapely.intersection(polys[touching], self.union))
            ok[hit[area > _STRICT_AREA]] = False
        return ok

    def hull_clear(self, poses: NDArray[np.float64], size: NDArray[np.float64]) -> bool:
        """Conservative fast test: the convex hull of the footprints at ``poses`` is free.

        ``poses`` must sample the segment's rotation finely enough (see
        :func:`_hull_samples`); the hull is grown by the chord error of the
        rotation between samples.
        """
        corners = _corners_many(poses, size).reshape(-1, 2)
        ws = self.workspace
        radius = 0.5 * float(np.hypot(*size[:2]))
        dtheta = float(np.max(np.abs(np.diff(poses[:, 2])))) if len(poses) > 1 else 0.0
        grow = radius * (1.0 - math.cos(min(dtheta, math.pi) / 2.0)) + 1e-9
        t = _STRICT_EDGE
        if (
            corners[:, 0].min() - grow < -t
            or corners[:, 0].max() + grow > ws.width + t
            or corners[:, 1].min() - grow < -t
            or corners[:, 1].max() + grow > ws.height + t
        ):
            return False
        if self.union is None:
            return True
        hull = shapely.convex_hull(shapely.multipoints(corners))
        if grow > 1e-9:
            hull = shapely.buffer(hull, grow)
        if not shapely.intersects(self.union, hull):
            return True
        return bool(shapely.area(shapely.intersection(hull, self.union)) <= _STRICT_AREA)


def segment_poses(start: ArrayLike, end: ArrayLike, s: ArrayLike) -> NDArray[np.float64]:
    """Poses at fractions ``s`` along the straight segment (angle by its shortest turn)."""
    a = np.asarray(start, dtype=np.float64)
    b = np.asarray(end, dtype=np.float64)
    frac = np.asarray(s, dtype=np.float64).reshape(-1, 1)
    delta = np.array([b[0] - a[0], b[1] - a[1], float(angle_diff(b[2], a[2]))])
    out = a[None, :] + frac * delta[None, :]
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def _n_samples(start: NDArray[np.float64], end: NDArray[np.float64]) -> int:
    dist = float(np.hypot(end[0] - start[0], end[1] - start[1]))
    turn = abs(float(angle_diff(end[2], start[2])))
    return max(2, int(math.ceil(max(dist / SWEEP_STEP, turn / SWEEP_ANGLE_STEP))) + 1)


def _hull_samples(start: NDArray[np.float64], end: NDArray[np.float64]) -> NDArray[np.float64]:
    turn = abs(float(angle_diff(end[2], start[2])))
    n = max(2, int(math.ceil(turn / math.radians(5.0))) + 1)
    return segment_poses(start, end, np.linspace(0.0, 1.0, n))


def _sample_segment(
    start: NDArray[np.float64], end: NDArray[np.float64], size: NDArray[np.float64], obs: Obstacles
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Fractions along the segment at the sweep resolution, and whether each pose is free."""
    s = np.linspace(0.0, 1.0, _n_samples(start, end))
    ok = obs.free(segment_poses(start, end, s), size)
    ok[0] = True  # the start is free by precondition (it may touch within tolerance)
    return s, ok


def segment_free(
    start: NDArray[np.float64], end: NDArray[np.float64], size: NDArray[np.float64], obs: Obstacles
) -> bool:
    """Is every pose along the straight segment free?"""
    if obs.hull_clear(_hull_samples(start, end), size):
        return True
    if not obs.free(end, size)[0]:  # e.g. a far target: no need to sample the way there
        return False
    return bool(_sample_segment(start, end, size, obs)[1].all())


def _bisect(
    start: NDArray[np.float64],
    end: NDArray[np.float64],
    size: NDArray[np.float64],
    obs: Obstacles,
    s_free: float,
    s_blocked: float,
) -> float:
    """Refine the boundary between a free fraction and a blocked one; returns a free fraction."""
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (s_free + s_blocked)
        if obs.free(segment_poses(start, end, [mid]), size)[0]:
            s_free = mid
        else:
            s_blocked = mid
    return s_free


@dataclass(frozen=True)
class Move:
    """Result of moving one block.

    Attributes:
        achieved: ``(3,)`` the pose reached.
        path: ``(P, 3)`` way-points from the start to ``achieved`` (P >= 2).
        blocked: True when the target could not be reached exactly.
    """

    achieved: NDArray[np.float64]
    path: NDArray[np.float64]
    blocked: bool


def _clip_to_table(
    start: NDArray[np.float64], target: NDArray[np.float64], size: NDArray[np.float64],
    workspace: Workspace,
) -> NDArray[np.float64]:
    """``target``, or the pose on the segment beyond which the block lies wholly off the table.

    Keeps the number of swept samples bounded by the table's size, whatever the
    target's distance; the pose returned is itself off the table (not free).
    """
    r = 0.5 * float(np.hypot(size[0], size[1])) + 1e-3
    lo = np.array([-r, -r])
    hi = np.array([workspace.width + r, workspace.height + r])
    if np.all(target[:2] >= lo) and np.all(target[:2] <= hi):
        return target
    d = target[:2] - start[:2]
    s_max = 1.0
    for axis in range(2):
        if d[axis] > 0 and target[axis] > hi[axis]:
            s_max = min(s_max, (hi[axis] - start[axis]) / d[axis])
        elif d[axis] < 0 and target[axis] < lo[axis]:
            s_max = min(s_max, (lo[axis] - start[axis]) / d[axis])
    if s_max >= 1.0:
        return target
    return segment_poses(start, target, [max(s_max, 0.0)])[0]


def _straight(
    start: NDArray[np.float64],
    target: NDArray[np.float64],
    size: NDArray[np.float64],
    obs: Obstacles,
    policy: str,
) -> Move:
    if obs.hull_clear(_hull_samples(start, target), size):
        return Move(target.copy(), np.stack([start, target]), False)
    end = _clip_to_table(start, target, size, obs.workspace)
    s, ok = _sample_segment(start, end, size, obs)
    if ok.all() and end is target:
        return Move(target.copy(), np.stack([start, target]), False)
    target = end  # poses beyond ``end`` lie off the table: the search stops there
    if policy == "stop":
        first_bad = int(np.argmin(ok))  # ok[0] is True: the start is free
        s_free = _bisect(start, target, size, obs, float(s[first_bad - 1]), float(s[first_bad]))
    else:  # clamp: the free pose nearest the target on the segment
        if ok[-1]:
            return Move(target.copy(), np.stack([start, target]), False)
        good = np.flatnonzero(ok)
        last = int(good[-1])
        s_free = _bisect(start, target, size, obs, float(s[last]), float(s[last + 1]))
    achieved = segment_poses(start, target, [s_free])[0]
    return Move(achieved, np.stack([start, achieved]), True)


def _plan(
    start: NDArray[np.float64],
    target: NDArray[np.float64],
    size: NDArray[np.float64],
    obs: Obstacles,
) -> Move:
    if segment_free(start, target, size, obs):
        return Move(target.copy(), np.stack([start, target]), False)
    best: Move | None = None
    best_cost = math.inf
    # Translate at the start orientation and rotate at the end, or rotate first.
    for theta, rotate_first in ((start[2], False), (target[2], True)):
        move = _plan_at_orientation(start, target, size, obs, float(theta), rotate_first)
        if move is None:
            continue
        cost = float(np.hypot(*(move.achieved[:2] - target[:2]))) + 0.05 * abs(
            float(angle_diff(move.achieved[2], target[2]))
        )
        if cost < best_cost - 1e-12:
            best, best_cost = move, cost
        if not move.blocked:
            break
    assert best is not None  # translating at the start orientation always yields a move
    return best


def _plan_at_orientation(
    start: NDArray[np.float64],
    target: NDArray[np.float64],
    size: NDArray[np.float64],
    obs: Obstacles,
    theta: float,
    rotate_first: bool,
) -> Move | None:
    origin = np.array([start[0], start[1], theta])
    if rotate_first and not segment_free(start, origin, size, obs):
        return None
    h = PLAN_RESOLUTION
    ws = obs.workspace
    # grid nodes start + (i, j) * h so that the start is a node
    i_lo = -int(math.floor(start[0] / h))
    i_hi = int(math.floor((ws.width - start[0]) / h))
    j_lo = -int(math.floor(start[1] / h))
    j_hi = int(math.floor((ws.height - start[1]) / h))
    ii, jj = np.meshgrid(np.arange(i_lo, i_hi + 1), np.arange(j_lo, j_hi + 1), indexing="ij")
    nx, ny = ii.shape
    xs = start[0] + ii.ravel() * h
    ys = start[1] + jj.ravel() * h
    nodes = np.column_stack([xs, ys, np.full(xs.shape, theta)])
    free = obs.free(nodes, size)
    start_id = (0 - i_lo) * ny + (0 - j_lo)
    free[start_id] = True  # the start pose itself is free by precondition
    graph = _grid_graph(free.reshape(nx, ny), h)
    dist, pred = dijkstra(graph, directed=False, indices=start_id, return_predecessors=True)
    reachable = np.flatnonzero(np.isfinite(dist))
    # Reachable nodes nearest the target first: finish with a straight segment
    # to the target if one is free, else go as close as the nearest node allows.
    d_target = np.hypot(nodes[reachable, 0] - target[0], nodes[reachable, 1] - target[1])
    order = reachable[np.argsort(d_target, kind="stable")]
    goal = np.array([target[0], target[1], theta])
    chosen = int(order[0])
    final: NDArray[np.float64] | None = None
    for cand in order[:64]:
        if segment_free(nodes[cand], goal, size, obs):
            chosen, final = int(cand), goal
            break
    if final is None:
        final = _straight(nodes[chosen], goal, size, obs, "stop").achieved
    chain = [chosen]
    while chain[-1] != start_id:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()
    waypoints = [origin] + [nodes[k] for k in chain[1:]]
    if not np.allclose(waypoints[-1], final):
        waypoints.append(final)
    waypoints = _shortcut(waypoints, size, obs)
    pts = [start] if rotate_first else []
    pts.extend(waypoints)
    end = pts[-1]
    if not rotate_first:
        turned = np.array([end[0], end[1], target[2]])
        rot = _straight(end, turned, size, obs, "stop")
        if not np.allclose(rot.achieved, end):
            pts.append(rot.achieved)
    achieved = np.asarray(pts[-1], dtype=np.float64)
    blocked = bool(
        np.hypot(*(achieved[:2] - target[:2])) > 1e-9
        or abs(float(angle_diff(achieved[2], target[2]))) > 1e-9
    )
    path = _dedupe(pts)
    return Move(achieved, path, blocked)


def _grid_graph(grid_free: NDArray[np.bool_], h: float) -> csr_matrix:
    """8-connected graph over free grid cells; diagonal steps need both side cells free."""
    nx, ny = grid_free.shape
    ids = np.arange(nx * ny).reshape(nx, ny)
    flat = grid_free.ravel()
    rows, cols, weights = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        i0, j0 = 0, max(0, -dj)
        a = ids[i0 : nx - di, j0 : ny - max(0, dj)]
        b = ids[i0 + di : nx, j0 + dj : j0 + dj + a.shape[1]]
        ok = flat[a.ravel()] & flat[b.ravel()]
        if di and dj:
            side1 = ids[i0 + di : nx, j0 : j0 + a.shape[1]]
            side2 = ids[i0 : nx - di, j0 + dj : j0 + dj + a.shape[1]]
            ok &= flat[side1.ravel()] & flat[side2.ravel()]
        rows.append(a.ravel()[ok])
        cols.append(b.ravel()[ok])
        weights.append(np.full(int(ok.sum()), h * math.hypot(di, dj)))
    return coo_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
        shape=(nx * ny, nx * ny),
    ).tocsr()


def _shortcut(
    points: Sequence[NDArray[np.float64]], size: NDArray[np.float64], obs: Obstacles
) -> list[NDArray[np.float64]]:
    """Greedy shortcutting: from each kept way-point jump to the farthest visible one."""
    pts = [np.asarray(p, dtype=np.float64) for p in points]
    if len(pts) <= 2:
        return pts
    out = [pts[0]]
    i = 0
    while i < len(pts) - 1:
        j = len(pts) - 1
        while j > i + 1 and not segment_free(pts[i], pts[j], size, obs):
            j -= 1
        out.append(pts[j])
        i = j
    return out


def _dedupe(points: Sequence[NDArray[np.float64]]) -> NDArray[np.float64]:
    out = [np.asarray(points[0], dtype=np.float64)]
    for p in points[1:]:
        if not np.allclose(p, out[-1], atol=1e-12):
            out.append(np.asarray(p, dtype=np.float64))
    if len(out) == 1:
        out.append(out[0].copy())
    return np.stack(out)


def move_object(
    start: ArrayLike,
    target: ArrayLike,
    size: ArrayLike,
    obstacles: Obstacles,
    policy: str = "stop",
) -> Move:
    """Move one block from ``start`` toward ``target`` under a blocked-move policy.

    Args:
        start: ``(3,)`` current pose; must be free.
        target: ``(3,)`` the metric's target pose (may be occupied or off the table).
        size: ``(2,)`` the block's footprint.
        obstacles: the other blocks and the table.
        policy: ``"stop"``, ``"clamp"`` or ``"plan"`` (module docstring).

    Returns:
        A :class:`Move` whose way-points are all free.
    """
    if not isinstance(policy, str) or policy not in BLOCKED_POLICIES:
        raise ConfigurationError(
            f"unknown policy {policy!r:.40}; valid: {choices_text(BLOCKED_POLICIES)}",
            argument="on_blocked",
        )
    if not isinstance(obstacles, Obstacles):
        raise ConfigurationError(f"must be an Obstacles, got {type(obstacles).__name__}",
                                 argument="obstacles")
    a = _vector(start, 3, "start")
    b = _vector(target, 3, "target")
    sz = _vector(size, 2, "size")
    if np.any(sz <= 0):
        raise ConfigurationError(f"must be a positive (length, width), got {sz.tolist()}",
                                 argument="size")
    a[2] = float(wrap_angle(a[2]))
    b[2] = float(wrap_angle(b[2]))
    if np.allclose(a, b, atol=1e-12):
        return Move(b, np.stack([a, b]), False)
    if policy == "plan":
        return _plan(a, b, sz, obstacles)
    return _straight(a, b, sz, obstacles, policy)


def _vector(value: ArrayLike, n: int, argument: str) -> NDArray[np.float64]:
    """A finite float64 copy of shape ``(n,)``, or a ConfigurationError naming ``argument``."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"must be {n} finite numbers, got {value!r:.40}",
                                 argument=argument)
    return arr
