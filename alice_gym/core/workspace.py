"""The 2D workspace: a rectangular table and oriented rectangular block footprints.

Coordinates are metres in the table plane, with the table's lower-left corner
at the origin: ``x`` in ``[0, width]`` to the right, ``y`` in ``[0, height]``
upwards (report 9.1: a 50 cm x 50 cm grid).  A pose is ``(x, y, theta)`` with
``theta`` in radians, counter-clockwise from the +x axis, and a footprint is
``(length, width)``: ``length`` along the block's own x axis.

Valid sizes: a table's width and height lie in ``[MIN_TABLE_SIZE,
MAX_TABLE_SIZE]`` (1 cm to 2 m, four times the report's 0.5 m table: the
simulated tables are 0.5 m, and plots, sweeps and planning grids scale with the
table, so a 100 m table would make them crawl); a footprint's length and width
lie in ``(0, MAX_TABLE_SIZE]``.

Footprint geometry uses shapely (a maintained GEOS binding) rather than
hand-written polygon code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon, box

from alice_gym.core.errors import WorkspaceError
from alice_gym.core.numeric import fmt

__all__ = [
    "Workspace",
    "DEFAULT_FOOTPRINTS",
    "default_footprint",
    "footprint_corners",
    "footprint_polygon",
    "overlap_area",
    "configuration_problems",
    "configuration_ok",
    "configuration_screen",
    "SCREEN_INVALID",
    "SCREEN_VALID",
    "SCREEN_AMBIGUOUS",
    "validate_configuration",
    "OVERLAP_AREA_TOLERANCE",
    "MIN_TABLE_SIZE",
    "MAX_TABLE_SIZE",
    "check_table_size",
]

#: The report's block sizes (9.1), length x width in metres.
DEFAULT_FOOTPRINTS: dict[str, tuple[float, float]] = {
    "red": (0.10, 0.08),
    "green": (0.08, 0.05),
    "blue": (0.08, 0.05),
}
#: Footprint of any object not named in :data:`DEFAULT_FOOTPRINTS`.
OTHER_FOOTPRINT: tuple[float, float] = (0.08, 0.05)

#: Two footprints overlap when their intersection exceeds this area (m^2,
#: i.e. 0.0001 cm^2, under a micrometre of penetration); touching edges do not count.
OVERLAP_AREA_TOLERANCE = 1e-8
#: A footprint may stick out of the table by at most this much (m) before it
#: counts as outside (absorbs floating-point error at the edges).
EDGE_TOLERANCE = 1e-6
#: Smallest table width or height (m).
MIN_TABLE_SIZE = 0.01
#: Largest table width or height (m), and largest footprint length or width.
MAX_TABLE_SIZE = 2.0


def check_table_size(value: object, name: str) -> str | None:
    """Why ``value`` is not a valid table width or height in metres, or None if it is."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return f"must be a number of metres, got {type(value).__name__} {value!r:.40}"
    v = float(value)
    if not (math.isfinite(v) and MIN_TABLE_SIZE <= v <= MAX_TABLE_SIZE):
        return (f"table {name} {fmt(v)} m is out of range: must lie in "
                f"[{fmt(MIN_TABLE_SIZE)}, {fmt(MAX_TABLE_SIZE)}] m")
    return None


def default_footprint(name: str) -> tuple[float, float]:
    """The report's footprint (length, width) in metres for an object name."""
    return DEFAULT_FOOTPRINTS.get(name, OTHER_FOOTPRINT)


@dataclass(frozen=True)
class Workspace:
    """A rectangular table ``[0, width] x [0, height]`` in metres.

    Args:
        width: extent along x in metres, in ``[MIN_TABLE_SIZE, MAX_TABLE_SIZE]``.
        height: extent along y in metres, likewise.

    Raises:
        WorkspaceError: a size that is not a number or is out of range.
    """

    width: float = 0.5
    height: float = 0.5

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            problem = check_table_size(getattr(self, name), name)
            if problem is not None:
                raise WorkspaceError(problem, argument=name)
        object.__setattr__(self, "width", float(self.width))
        object.__setattr__(self, "height", float(self.height))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` in metres."""
        return (0.0, 0.0, self.width, self.height)

    @property
    def upper_left(self) -> tuple[float, float]:
        """The table's upper-left corner (report 9.4.2: the manipulator's home)."""
        return (0.0, self.height)

    @property
    def polygon(self) -> Polygon:
        """The table as a shapely polygon."""
        return box(0.0, 0.0, self.width, self.height)

    def contains_footprint(self, pose: ArrayLike, size: ArrayLike) -> bool:
        """True when the footprint at ``pose`` lies entirely on the table."""
        corners = footprint_corners(pose, size)
        t = EDGE_TOLERANCE
        return bool(
            np.all(corners[:, 0] >= -t)
            and np.all(corners[:, 0] <= self.width + t)
            and np.all(corners[:, 1] >= -t)
            and np.all(corners[:, 1] <= self.height + t)
        )

    def contains_point(self, xy: ArrayLike) -> bool:
        """True when the point ``(x, y)`` lies on the table."""
        x, y = np.asarray(xy, dtype=float)[:2]
        return bool(0.0 <= x <= self.width and 0.0 <= y <= self.height)

    def to_dict(self) -> dict[str, float]:
        """JSON-friendly form."""
        return {"width": self.width, "height": self.height}

    @classmethod
    def from_dict(cls, data: dict[str, float]) -> Workspace:
        """Inverse of :meth:`to_dict`.

        Raises:
            WorkspaceError: not a mapping with exactly ``width`` and ``height`` numbers.
        """
        if not isinstance(data, dict) or set(data) != {"width", "height"}:
            raise WorkspaceError(f"expected {{'width': W, 'height': H}} in metres, got "
                                 f"{data!r:.60}", argument="workspace")
        return cls(width=data["width"], height=data["height"])


def footprint_corners(pose: ArrayLike, size: ArrayLike) -> NDArray[np.float64]:
    """The four corners ``(4, 2)`` of an oriented rectangle, counter-clockwise.

    Args:
        pose: ``(x, y, theta)`` of the rectangle's centre, metres and radians.
        size: ``(length, width)`` in metres; length lies along the block's x axis.
    """
    x, y, theta = np.asarray(pose, dtype=np.float64)[:3]
    length, width = np.asarray(size, dtype=np.float64)[:2]
    half = np.array(
        [[length, width], [-length, width], [-length, -width], [length, -width]]
    ) * 0.5
    half = half[[2, 3, 0, 1]]  # start at (-l, -w), counter-clockwise
    c, s = np.cos(theta), np.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    return np.asarray(half @ rot.T + np.array([x, y]), dtype=np.float64)


def footprint_polygon(pose: ArrayLike, size: ArrayLike) -> Polygon:
    """The footprint at ``pose`` as a shapely polygon."""
    return Polygon(footprint_corners(pose, size))


def overlap_area(pose_a: ArrayLike, size_a: ArrayLike, pose_b: ArrayLike, size_b: ArrayLike) -> float:
    """Intersection area (m^2) of two footprints."""
    return float(
        shapely.area(
            shapely.intersection(footprint_polygon(pose_a, size_a), footprint_polygon(pose_b, size_b))
        )
    )


def configuration_problems(
    poses: ArrayLike,
    footprints: ArrayLike,
    objects: Sequence[str],
    workspace: Workspace,
) -> list[str]:
    """Describe every violation of a configuration: off-table or overlapping footprints.

    Returns an empty list for a valid configuration.
    """
    p = np.asarray(poses, dtype=np.float64)
    f = np.asarray(footprints, dtype=np.float64)
    problems: list[str] = []
    polys = [footprint_polygon(p[i], f[i]) for i in range(len(objects))]
    for i, name in enumerate(objects):
        if not workspace.contains_footprint(p[i], f[i]):
            problems.append(
                f"{name!r} at ({fmt(p[i, 0])}, {fmt(p[i, 1])}) m lies (partly) outside the "
                f"{fmt(workspace.width)} m x {fmt(workspace.height)} m table"
            )
    for i in range(len(objects)):
        for j in range(i + 1, len(objects)):
            area = float(shapely.area(shapely.intersection(polys[i], polys[j])))
            if area > OVERLAP_AREA_TOLERANCE:
                problems.append(
                    f"{objects[i]!r} and {objects[j]!r} overlap ({fmt(area * 1e4)} cm^2)"
                )
    return problems


#: Clear-case margin (m) of :func:`configuration_screen`, plus ``_RELATIVE_MARGIN`` times the
#: coordinates' scale: far above the few-ulp differences between its vectorised corner
#: arithmetic and :func:`footprint_corners`', so that a clear decision is always the exact one.
_ABSOLUTE_MARGIN = 1e-9
_RELATIVE_MARGIN = 1e-12
#: A pair is certainly overlapping when a disc of this area is certified inside both
#: footprints (twice the tolerance: shapely's area of it cannot fall to the tolerance).
_CERTAIN_AREA = 2.0 * OVERLAP_AREA_TOLERANCE
#: Screen codes of :func:`configuration_screen`.
SCREEN_INVALID, SCREEN_VALID, SCREEN_AMBIGUOUS = 0, 1, 2


def _frames(p: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(cos, sin)`` of the poses' angles, shape ``(..., N)``."""
    return np.cos(p[..., 2]), np.sin(p[..., 2])


def _containment(p: NDArray[np.float64], half: NDArray[np.float64], workspace: Workspace,
                 margin: NDArray[np.float64]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """``(certainly off the table, certainly on it)`` per footprint, shape ``(..., N)``."""
    c, s = _frames(p)
    ext_x = half[:, 0] * np.abs(c) + half[:, 1] * np.abs(s)  # half extents of the corners
    ext_y = half[:, 0] * np.abs(s) + half[:, 1] * np.abs(c)
    lo_x, hi_x = p[..., 0] - ext_x, p[..., 0] + ext_x
    lo_y, hi_y = p[..., 1] - ext_y, p[..., 1] + ext_y
    t = EDGE_TOLERANCE
    m = margin[..., None]
    off = ((lo_x < -t - m) | (hi_x > workspace.width + t + m)
           | (lo_y < -t - m) | (hi_y > workspace.height + t + m))
    on = ((lo_x >= -t + m) & (hi_x <= workspace.width + t - m)
          & (lo_y >= -t + m) & (hi_y <= workspace.height + t - m))
    return off, on


def _pairs(p: NDArray[np.float64], half: NDArray[np.float64], margin: NDArray[np.float64]
           ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """``(certainly overlapping, certainly apart)`` per pair ``i < j``, shape ``(..., P)``.

    Apart: a separating axis among the four edge normals (exact for rectangles) clears
    the margin, so the intersection is empty.  Overlapping: a disc of area at least
    :data:`_CERTAIN_AREA` lies in both footprints (centred on either centre, whose
    depth in its own footprint is its inscribed radius), or the inscribed discs'
    lens is that large.
    """
    i, j = np.triu_indices(p.shape[-2], k=1)
    c, s = _frames(p)
    d = p[..., j, :2] - p[..., i, :2]
    apart = np.zeros(d.shape[:-1], dtype=bool)
    for a, b in ((i, j), (j, i)):
        for ax, ay, e in ((c[..., a], s[..., a], 0), (-s[..., a], c[..., a], 1)):
            dist = np.abs(d[..., 0] * ax + d[..., 1] * ay)
            rad_b = (half[b, 0] * np.abs(c[..., b] * ax + s[..., b] * ay)
                     + half[b, 1] * np.abs(-s[..., b] * ax + c[..., b] * ay))
            apart |= dist > half[a, e] + rad_b + margin[..., None]
    inscribed = half.min(axis=1)
    depth = np.zeros(d.shape[:-1])
    for a, b, sign in ((i, j, 1.0), (j, i, -1.0)):  # b's centre inside a
        du = sign * (d[..., 0] * c[..., a] + d[..., 1] * s[..., a])
        dv = sign * (-d[..., 0] * s[..., a] + d[..., 1] * c[..., a])
        inside = np.minimum(half[a, 0] - np.abs(du), half[a, 1] - np.abs(dv))
        depth = np.maximum(depth, np.minimum(inside, inscribed[b]))
    certified = math.pi * np.maximum(depth - margin[..., None], 0.0) ** 2
    r1, r2 = inscribed[i], inscribed[j]
    dist = np.hypot(d[..., 0], d[..., 1]) + margin[..., None]
    lens = np.where(dist < r1 + r2, _lens_area(r1, r2, dist), 0.0)
    overlapping = (np.maximum(certified, lens) >= _CERTAIN_AREA) & ~apart
    return overlapping, apart


def _lens_area(r1: NDArray[np.float64], r2: NDArray[np.float64], d: NDArray[np.float64]
               ) -> NDArray[np.float64]:
    """Area of the intersection of two discs of radii ``r1``, ``r2`` at distance ``d``
    (meaningful where ``d < r1 + r2``), shrunk by a relative 1e-6 for rounding."""
    with np.errstate(invalid="ignore", divide="ignore"):
        small = np.minimum(r1, r2)
        nested = d <= np.abs(r1 - r2)
        dd = np.maximum(d, 1e-300)
        a1 = np.clip((dd**2 + r1**2 - r2**2) / (2 * dd * r1), -1.0, 1.0)
        a2 = np.clip((dd**2 + r2**2 - r1**2) / (2 * dd * r2), -1.0, 1.0)
        k = (-dd + r1 + r2) * (dd + r1 - r2) * (dd - r1 + r2) * (dd + r1 + r2)
        area = (r1**2 * np.arccos(a1) + r2**2 * np.arccos(a2)
                - 0.5 * np.sqrt(np.maximum(k, 0.0)))
        area = np.where(nested, math.pi * small**2, area)
    return np.nan_to_num(area * (1.0 - 1e-6), nan=0.0)


def configuration_screen(poses: ArrayLike, footprints: ArrayLike, workspace: Workspace
                         ) -> tuple[NDArray[np.int8], NDArray[np.bool_], NDArray[np.bool_]]:
    """Vectorised first pass of :func:`configuration_ok` over a batch of configurations.

    Args:
        poses: ``(..., N, 3)`` configurations, metres and radians.
        footprints: ``(N, 2)`` lengths and widths in metres.
        workspace: the table.

    Returns:
        ``(code, unsure_on_table, unsure_pair)``: ``code`` ``(...)`` is
        :data:`SCREEN_INVALID` when some footprint is certainly off the table or some
        pair certainly overlaps (by more than :data:`OVERLAP_AREA_TOLERANCE`),
        :data:`SCREEN_VALID` when every test is certainly passed, else
        :data:`SCREEN_AMBIGUOUS`; ``unsure_on_table`` ``(..., N)`` and
        ``unsure_pair`` ``(..., P)`` (pairs ``i < j`` in ``numpy.triu_indices``
        order) mark the tests that were not decided.  Non-finite poses are never
        decided.  The decisions are those of :func:`configuration_problems`: a
        case is decided only when it clears a margin far above rounding error.
    """
    p = np.asarray(poses, dtype=np.float64)
    half = np.asarray(footprints, dtype=np.float64)[:, :2] * 0.5
    scale = np.max(np.abs(p[..., :2]), axis=(-1, -2), initial=0.0) + 2.0 * half.max(initial=0.0)
    margin = np.asarray(_ABSOLUTE_MARGIN + _RELATIVE_MARGIN * scale, dtype=np.float64)
    off, on = _containment(p, half, workspace, margin)
    overlapping, apart = _pairs(p, half, margin)
    invalid = off.any(axis=-1) | overlapping.any(axis=-1)
    unsure_on = ~(off | on)
    unsure_pair = ~(overlapping | apart)
    code = np.where(invalid, SCREEN_INVALID,
                    np.where(unsure_on.any(axis=-1) | unsure_pair.any(axis=-1),
                             SCREEN_AMBIGUOUS, SCREEN_VALID)).astype(np.int8)
    return code, unsure_on, unsure_pair


def _pair_decision(pa: Sequence[float], ha: tuple[float, float], pb: Sequence[float],
                   hb: tuple[float, float], margin: float) -> int:
    """:func:`_pairs` for one pair in plain Python (fast for one configuration):
    -1 certainly overlapping, 1 certainly apart, 0 undecided."""
    ca, sa, cb, sb = math.cos(pa[2]), math.sin(pa[2]), math.cos(pb[2]), math.sin(pb[2])
    dx, dy = pb[0] - pa[0], pb[1] - pa[1]
    for (c1, s1, h1), (c2, s2, h2) in (((ca, sa, ha), (cb, sb, hb)), ((cb, sb, hb), (ca, sa, ha))):
        for ax, ay, e in ((c1, s1, h1[0]), (-s1, c1, h1[1])):
            rad = h2[0] * abs(c2 * ax + s2 * ay) + h2[1] * abs(-s2 * ax + c2 * ay)
            if abs(dx * ax + dy * ay) > e + rad + margin:
                return 1
    ra, rb = min(ha), min(hb)
    depth = 0.0
    for (c1, s1, h1), r2, sign in (((ca, sa, ha), rb, 1.0), ((cb, sb, hb), ra, -1.0)):
        du, dv = sign * (dx * c1 + dy * s1), sign * (-dx * s1 + dy * c1)
        depth = max(depth, min(h1[0] - abs(du), h1[1] - abs(dv), r2))
    certified = math.pi * max(depth - margin, 0.0) ** 2
    dist = math.hypot(dx, dy) + margin
    if dist < ra + rb:
        lens = _lens_area(np.array(ra), np.array(rb), np.array(dist))
        certified = max(certified, float(lens))
    return -1 if certified >= _CERTAIN_AREA else 0


def configuration_ok(poses: ArrayLike, footprints: ArrayLike, workspace: Workspace) -> bool:
    """Whether ``configuration_problems(poses, footprints, objects, workspace)`` is empty.

    The same decision for every configuration, made fast for sampling loops: the
    tests of :func:`configuration_screen` (each footprint's corner extents against
    the table, and per pair a separating axis, or a disc certified inside both
    footprints), here in plain Python, decide the clear cases, and shapely,
    exactly as :func:`configuration_problems` computes it, only the ambiguous
    ones (touching or nearly touching footprints, edges at the table's border,
    overlaps near :data:`OVERLAP_AREA_TOLERANCE`); no messages are built.  Non-finite
    poses or footprints are left to :func:`configuration_problems` itself.

    Args:
        poses: ``(N, 3)`` poses, metres and radians.
        footprints: ``(N, 2)`` lengths and widths in metres.
        workspace: the table.
    """
    p = np.asarray(poses, dtype=np.float64)
    f = np.asarray(footprints, dtype=np.float64)
    if not (np.isfinite(p).all() and np.isfinite(f).all()):  # as shapely takes them (it may raise)
        return not configuration_problems(p, f, [str(k) for k in range(len(p))], workspace)
    pl, half = p[:, :3].tolist(), (f[:, :2] * 0.5).tolist()
    scale = max([abs(v) for q in pl for v in q[:2]], default=0.0) + 2.0 * max(
        [v for h in half for v in h], default=0.0)
    margin = _ABSOLUTE_MARGIN + _RELATIVE_MARGIN * scale
    t, width, height = EDGE_TOLERANCE, workspace.width, workspace.height
    for k, ((x, y, theta), (hl, hw)) in enumerate(zip(pl, half)):
        c, s = abs(math.cos(theta)), abs(math.sin(theta))
        ex, ey = hl * c + hw * s, hl * s + hw * c
        if (x - ex < -t - margin or x + ex > width + t + margin
                or y - ey < -t - margin or y + ey > height + t + margin):
            return False
        if not (x - ex >= -t + margin and x + ex <= width + t - margin
                and y - ey >= -t + margin and y + ey <= height + t - margin) \
                and not workspace.contains_footprint(p[k], f[k]):
            return False
    unsure = []
    for a in range(len(pl)):
        for b in range(a + 1, len(pl)):
            decision = _pair_decision(pl[a], tuple(half[a]), pl[b], tuple(half[b]), margin)
            if decision < 0:
                return False
            if decision == 0:
                unsure.append((a, b))
    for a, b in unsure:
        area = float(shapely.area(shapely.intersection(footprint_polygon(p[a], f[a]),
                                                       footprint_polygon(p[b], f[b]))))
        if area > OVERLAP_AREA_TOLERANCE:
            return False
    return True


def validate_configuration(
    poses: ArrayLike,
    footprints: ArrayLike,
    objects: Sequence[str],
    workspace: Workspace,
    *,
    what: str = "configuration",
    path: str | None = None,
    argument: str | None = None,
) -> None:
    """Raise :class:`WorkspaceError` if any footprint is off the table or overlaps another."""
    problems = configuration_problems(poses, footprints, objects, workspace)
    if problems:
        raise WorkspaceError(f"{what}: " + "; ".join(problems), path=path, argument=argument)
