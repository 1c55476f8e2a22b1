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
