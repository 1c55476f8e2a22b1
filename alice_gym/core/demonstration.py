"""Captured demonstrations: object poses over time, and their CSV files.

A :class:`Demonstration` holds the model's object trajectories in SI units:
``times`` ``(T,)`` seconds (strictly increasing) and ``poses`` ``(T, N, 3)``
``(x, y, theta)`` in metres and radians (theta wrapped to (-pi, pi]), plus the
objects' names and footprints and the table they lie on (report 9.1).

Demonstration CSV (long format)::

    # units: cm deg                              (optional; m|cm|mm and rad|deg; default m rad)
    # footprints: red=0.10x0.08,green=0.08x0.05  (optional; metres, length x width)
    # workspace: 0.5x0.5                         (optional; metres, width x height)
    time,object,x,y,theta
    0.0,red,0.12,0.38,0.0
    0.0,green,0.12,0.10,0.0
    0.004166,red,...

One row per (frame, object); the rows of one frame share a time and are
consecutive, frames in increasing time order, every object in every frame.
Other comment lines (``# free text``) are allowed before the header and ignored;
a comment key that looks like a misspelt known key is an error.  Values are
converted to metres and radians when read, and written with ``repr`` precision
in metres and radians by default, so that :meth:`Demonstration.save` followed by
:meth:`Demonstration.load` reproduces the demonstration exactly.

Start-configuration CSV: header ``object,x,y,theta``, one row per object, the
same optional ``# units:`` comment.

Numbers are plain ASCII decimals (:func:`alice_gym.core.numeric.parse_number`: sign,
digits, point, exponent; no ``1_0``, no non-ASCII digits, no ``inf``/``nan``).
Valid ranges (:mod:`alice_gym.core.numeric`, :mod:`alice_gym.core.workspace`): coordinates
within +-1000 m, angles within +-10^4 rad, times within +-10^9 s with frames at
least 1 microsecond apart, tables and footprints up to 2 m.  A file is read once
(so a pipe such as ``/dev/stdin`` works) and at most :data:`MAX_FILE_BYTES`
(256 MB) of it; a longer file or stream is an error naming it.

Every malformed input raises :class:`~alice_gym.core.errors.DemonstrationError` (or
:class:`~alice_gym.core.errors.WorkspaceError` for poses off the table or overlapping
footprints) naming the file, the 1-based line and what was expected.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alice_gym.core.errors import DemonstrationError, InputError, WorkspaceError, choices_text
from alice_gym.core.io import atomic_write_text
from alice_gym.core.numeric import MAX_TIME, MIN_TIME_STEP, TIME_STEP_SLACK, fmt
from alice_gym.core.readers.csv import names_arg, parse_csv_fields, read_start_csv
from alice_gym.core.readers.liberty import parse_liberty_fields
from alice_gym.core.readers.text import (
    ANGLE_UNITS,
    CSV_HEADER,
    LENGTH_UNITS,
    MAX_FILE_BYTES,
    START_HEADER,
    ParsedDemonstration,
    PathArg,
    ReaderOptions,
    check_footprints_arg,
    check_names_known,
    check_path,
    check_workspace_arg,
    parse_units,
    read_lines,
    sniff,
)
from alice_gym.core.types import check_poses_array
from alice_gym.core.workspace import (
    EDGE_TOLERANCE,
    MAX_TABLE_SIZE,
    Workspace,
    configuration_problems,
)

__all__ = [
    "Demonstration",
    "build_demonstration",
    "read_csv",
    "write_csv",
    "parse_csv_text",
    "format_csv",
    "read_start_csv",
    "write_start_csv",
    "parse_units",
    "check_footprints_arg",
    "check_names_known",
    "check_workspace_arg",
    "LENGTH_UNITS",
    "ANGLE_UNITS",
    "CSV_HEADER",
    "START_HEADER",
    "MAX_FILE_BYTES",
]

#: The longest object name.
MAX_NAME_LENGTH = 100


def _float_text(value: float, decimals: int | None) -> str:
    """``repr`` (round-trip exact) or fixed-point text of a float."""
    v = float(value)
    if decimals is None:
        return repr(v)
    text = f"{v:.{decimals}f}"
    if text.startswith("-") and float(text) == 0.0:
        text = text[1:]
    return text


# --------------------------------------------------------------------------- the data type


@dataclass(frozen=True, eq=False)
class Demonstration:
    """Object trajectories captured from a demonstrator (SI units).

    Attributes:
        objects: object names ``(N,)``, unique.
        times: ``(T,)`` seconds, finite and strictly increasing, ``T >= 2``.
        poses: ``(T, N, 3)`` ``(x, y, theta)`` metres and radians, theta wrapped to (-pi, pi].
        footprints: ``(N, 2)`` ``(length, width)`` in metres, positive.
        workspace: the demonstrator's table (every footprint must lie on it).
        source: the file the demonstration came from, used in error messages.

    Validation (in ``__post_init__``) rejects anything else with a
    :class:`DemonstrationError`, or a :class:`WorkspaceError` for a footprint
    outside the table in any frame or overlapping footprints in the first frame.
    The arrays are stored read-only; use :meth:`with_poses` or :meth:`replace`.
    """

    objects: tuple[str, ...]
    times: NDArray[np.float64]
    poses: NDArray[np.float64]
    footprints: NDArray[np.float64]
    workspace: Workspace = field(default_factory=Workspace)
    source: str | None = None

    def __post_init__(self) -> None:
        src = self.source
        if isinstance(self.objects, str):
            raise DemonstrationError("must be a sequence of names, not one string",
                                     path=src, argument=None if src else "objects")
        objects = tuple(self.objects)
        where: dict[str, Any] = {"path": src} if src else {}
        if not objects:
            raise DemonstrationError("needs at least one object", **(where or
                                     {"argument": "objects"}))
        for name in objects:
            if not isinstance(name, str) or not name.strip() or name != name.strip() \
                    or "," in name or not name.isprintable() or len(name) > MAX_NAME_LENGTH:
                raise DemonstrationError(
                    f"object names must be non-empty printable strings of at most "
                    f"{MAX_NAME_LENGTH} characters, without commas or surrounding spaces, got "
                    f"{name!r:.60}", **(where or {"argument": "objects"}))
        if len(set(objects)) != len(objects):
            dupes = sorted({n for n in objects if objects.count(n) > 1})
            raise DemonstrationError(f"duplicate object names {dupes}",
                                     **(where or {"argument": "objects"}))
        times = _check_times(self.times, where)
        poses = check_poses_array(self.poses, len(objects), argument=src or "poses")
        if poses.shape[0] != times.shape[0]:
            raise DemonstrationError(
                f"poses have {poses.shape[0]} frames but times {times.shape[0]}",
                **(where or {"argument": "poses"}))
        try:
            fp = np.array(self.footprints, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise DemonstrationError(f"footprints must be numeric, got {self.footprints!r:.60}",
                                     **(where or {"argument": "footprints"})) from exc
        if fp.shape != (len(objects), 2):
            raise DemonstrationError(
                f"footprints must have shape ({len(objects)}, 2), got {fp.shape}",
                **(where or {"argument": "footprints"}))
        if not np.all(np.isfinite(fp)) or np.any(fp <= 0) or np.any(fp > MAX_TABLE_SIZE):
            raise DemonstrationError(
                f"footprints must be positive finite (length, width) of at most "
                f"{fmt(MAX_TABLE_SIZE)} m", **(where or {"argument": "footprints"}))
        if not isinstance(self.workspace, Workspace):
            raise DemonstrationError(f"workspace must be a Workspace, got {self.workspace!r:.60}",
                                     **(where or {"argument": "workspace"}))
        _check_on_table(objects, times, poses, fp, self.workspace, src)
        problems = configuration_problems(poses[0], fp, objects, self.workspace)
        if problems:
            err2 = WorkspaceError("first frame: " + "; ".join(problems),
                                  **(where or {"argument": "poses"}))
            err2.frame = 0  # type: ignore[attr-defined]
            raise err2
        for arr in (times, poses, fp):
            arr.setflags(write=False)
        object.__setattr__(self, "objects", objects)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "footprints", fp)

    # ---------------------------------------------------------------- accessors

    @property
    def n_frames(self) -> int:
        """Number of frames ``T``."""
        return int(self.times.shape[0])

    @property
    def n_objects(self) -> int:
        """Number of objects ``N``."""
        return len(self.objects)

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return float(self.times[-1] - self.times[0])

    def frame(self, k: int) -> NDArray[np.float64]:
        """The ``(N, 3)`` configuration at frame ``k`` (negative indices count from the end)."""
        if not -self.n_frames <= int(k) < self.n_frames:
            raise DemonstrationError(f"frame {k} out of range 0..{self.n_frames - 1}",
                                     argument="k")
        return np.array(self.poses[int(k)])

    def index(self, name: str) -> int:
        """Position of object ``name`` in :attr:`objects`."""
        try:
            return self.objects.index(name)
        except ValueError:
            raise DemonstrationError(
                f"unknown object {name!r}; objects are {choices_text(self.objects)}",
                argument="name") from None

    def footprint(self, name: str) -> tuple[float, float]:
        """``(length, width)`` of object ``name`` in metres."""
        length, width = self.footprints[self.index(name)]
        return float(length), float(width)

    def trajectory(self, name: str) -> NDArray[np.float64]:
        """The ``(T, 3)`` trajectory of one object."""
        return np.array(self.poses[:, self.index(name)])

    # ---------------------------------------------------------------- copies

    def replace(self, **changes: Any) -> Demonstration:
        """A validated copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def with_poses(self, poses: ArrayLike, times: ArrayLike | None = None) -> Demonstration:
        """A validated copy with new poses (and optionally new times)."""
        return self.replace(poses=poses, times=self.times if times is None else times)

    def __eq__(self, other: object) -> bool:
        """Equal when objects, times, poses, footprints and workspace are identical."""
        if not isinstance(other, Demonstration):
            return NotImplemented
        return (
            self.objects == other.objects
            and self.workspace == other.workspace
            and np.array_equal(self.times, other.times)
            and np.array_equal(self.poses, other.poses)
            and np.array_equal(self.footprints, other.footprints)
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        """A short summary (the arrays can be large)."""
        src = f", source={self.source!r}" if self.source else ""
        return (f"Demonstration(objects={self.objects}, n_frames={self.n_frames}, "
                f"duration={fmt(self.duration)} s{src})")

    # ---------------------------------------------------------------- files

    @classmethod
    def load(
        cls,
        path: PathArg,
        *,
        units: str | None = None,
        station_map: Mapping[int, str] | None = None,
        length_unit: str | None = None,
        rate_hz: float | None = None,
        footprints: Mapping[str, tuple[float, float]] | None = None,
        workspace: Workspace | None = None,
    ) -> Demonstration:
        """Read a demonstration file, choosing the reader from its content (or suffix).

        A file whose first data line contains a comma, or whose suffix is ``.csv``,
        is read as a demonstration CSV (:func:`read_csv`); one whose first data
        line starts with an integer station number (or whose suffix is ``.txt``,
        ``.liberty`` or ``.dat``) as Polhemus LIBERTY ASCII
        (:func:`alice_gym.core.polhemus.read_liberty`).  ``units`` applies to CSV
        files only; ``station_map``, ``length_unit`` and ``rate_hz`` to LIBERTY
        files only: giving one for the other kind of file is an error.
        """
        options = ReaderOptions(units=units, station_map=station_map, length_unit=length_unit,
                                rate_hz=rate_hz, footprints=footprints, workspace=workspace)
        check_path(path)
        lines = read_lines(path)  # once: a pipe cannot be read twice
        if sniff(lines, path) == "csv":
            extra = {"station_map": station_map, "length_unit": length_unit, "rate_hz": rate_hz}
            for name, value in extra.items():
                if value is not None:
                    raise DemonstrationError(
                        f"{name} applies to Polhemus LIBERTY files, but this is a "
                        "demonstration CSV", path=path)
            return build_demonstration(parse_csv_fields(lines, str(path), options))
        if units is not None:
            raise DemonstrationError(
                "units applies to demonstration CSV files; for Polhemus LIBERTY files "
                "give length_unit", path=path)
        return build_demonstration(parse_liberty_fields(lines, str(path), options))

    def save(self, path: PathArg, *, units: str = "m rad") -> None:
        """Write the demonstration CSV atomically (exact round trip in ``m rad``)."""
        write_csv(self, path, units=units)


def _check_times(value: object, where: dict[str, Any]) -> NDArray[np.float64]:
    """Validated ``(T,)`` frame times: finite, within +-MAX_TIME, strictly increasing by at
    least MIN_TIME_STEP.  Errors carry ``frame`` (the 0-based index at fault) when known."""
    try:
        times = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DemonstrationError(f"times must be numeric, got {value!r:.60}",
                                 **(where or {"argument": "times"})) from exc
    if times.ndim != 1:
        raise DemonstrationError(f"must have shape (T,), got {times.shape}",
                                 **(where or {"argument": "times"}))
    if times.shape[0] < 2:
        raise DemonstrationError(f"needs at least 2 frames, got {times.shape[0]}",
                                 **(where or {"argument": "times"}))
    if not np.all(np.isfinite(times)):
        raise DemonstrationError("times contain NaN or infinity",
                                 **(where or {"argument": "times"}))
    if np.any(np.abs(times) > MAX_TIME):
        k = int(np.argmax(np.abs(times) > MAX_TIME))
        err0 = DemonstrationError(
            f"time {fmt(times[k])} s (frame {k + 1}) is out of range: times must lie "
            f"within +-{fmt(MAX_TIME)} s", **(where or {"argument": "times"}))
        err0.frame = k  # type: ignore[attr-defined]
        raise err0
    steps = np.diff(times)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        err = DemonstrationError(
            f"times must be strictly increasing: frame {k + 1} at {float(times[k])!r} s "
            f"follows {float(times[k - 1])!r} s", **(where or {"argument": "times"}))
        err.frame = k  # type: ignore[attr-defined]
        raise err
    too_short = steps < MIN_TIME_STEP * (1.0 - TIME_STEP_SLACK)
    if np.any(too_short):
        k = int(np.argmax(too_short)) + 1
        err = DemonstrationError(
            f"frame {k + 1} at {float(times[k])!r} s follows {float(times[k - 1])!r} s by "
            f"{fmt(steps[k - 1])} s: frames must be at least {fmt(MIN_TIME_STEP)} s apart "
            f"(rates up to {fmt(1 / MIN_TIME_STEP)} Hz)", **(where or {"argument": "times"}))
        err.frame = k  # type: ignore[attr-defined]
        raise err
    return times


def _check_on_table(
    objects: Sequence[str],
    times: NDArray[np.float64],
    poses: NDArray[np.float64],
    footprints: NDArray[np.float64],
    workspace: Workspace,
    source: str | None,
) -> None:
    """Raise WorkspaceError for the first footprint that sticks out of the table."""
    c = np.abs(np.cos(poses[..., 2]))
    s = np.abs(np.sin(poses[..., 2]))
    half_l = footprints[:, 0] / 2.0
    half_w = footprints[:, 1] / 2.0
    ex = half_l * c + half_w * s
    ey = half_l * s + half_w * c
    t = EDGE_TOLERANCE
    bad = (
        (poses[..., 0] - ex < -t)
        | (poses[..., 0] + ex > workspace.width + t)
        | (poses[..., 1] - ey < -t)
        | (poses[..., 1] + ey > workspace.height + t)
    )
    if np.any(bad):
        k, i = (int(v) for v in np.argwhere(bad)[0])
        n_bad = int(np.count_nonzero(bad))
        x, y = poses[k, i, :2]
        msg = (
            f"{objects[i]!r} at frame {k + 1} (time {float(times[k])!r} s) at ({fmt(x)}, {fmt(y)}) "
            f"m lies (partly) outside the {fmt(workspace.width)} m x {fmt(workspace.height)} m "
            f"table (footprint {fmt(footprints[i, 0])} x {fmt(footprints[i, 1])} m; {n_bad} "
            "such pose(s))"
        )
        err = (WorkspaceError(msg, path=source) if source
               else WorkspaceError(msg, argument="poses"))
        err.frame = k  # type: ignore[attr-defined]
        err.object_index = i  # type: ignore[attr-defined]
        raise err


# --------------------------------------------------------------------------- reading


def build_demonstration(parsed: ParsedDemonstration) -> Demonstration:
    """The :class:`Demonstration` of a reader's parsed fields.

    Raises:
        DemonstrationError, WorkspaceError: the fields are not a valid demonstration; an
            error about one frame names the file line of that frame (and object).
    """
    path = parsed.source
    try:
        return Demonstration(parsed.objects, parsed.times, parsed.poses, parsed.footprints,
                             parsed.workspace, source=path)
    except InputError as exc:
        frame = getattr(exc, "frame", None)
        if frame is None:
            raise
        obj = getattr(exc, "object_index", 0)
        raise type(exc)(exc.reason, path=path, line=int(parsed.lines[frame, obj])) from None


def parse_csv_text(
    text: str | list[str],
    source: str | None = None,
    *,
    units: str | None = None,
    workspace: Workspace | None = None,
    footprints: Mapping[str, tuple[float, float]] | None = None,
) -> Demonstration:
    """Parse demonstration-CSV text (see the module docstring); ``source`` names it in errors.

    Args:
        text: the file's text, or its lines.
        source: file name for messages (and :attr:`Demonstration.source`).
        units: overrides the file's ``# units:`` comment.
        workspace: overrides the file's ``# workspace:`` comment.
        footprints: overrides (per object) the file's ``# footprints:`` comment.
    """
    options = ReaderOptions(units=units, footprints=footprints, workspace=workspace)
    return build_demonstration(parse_csv_fields(text, source, options))



def read_csv(
    path: PathArg,
    *,
    units: str | None = None,
    workspace: Workspace | None = None,
    footprints: Mapping[str, tuple[float, float]] | None = None,
) -> Demonstration:
    """Read a demonstration CSV file (see the module docstring for the format).

    Args:
        path: the file.
        units: e.g. ``"cm deg"``; overrides the file's ``# units:`` comment.
        workspace: overrides the file's ``# workspace:`` comment (default 0.5 m x 0.5 m).
        footprints: ``{name: (length, width)}`` metres, overriding the file's comment.
    """
    options = ReaderOptions(units=units, footprints=footprints, workspace=workspace)
    return build_demonstration(parse_csv_fields(read_lines(path), str(path), options))


# --------------------------------------------------------------------------- writing


def format_csv(demo: Demonstration, *, units: str = "m rad", decimals: int | None = None) -> str:
    """The demonstration-CSV text of ``demo``.

    Args:
        units: output units, e.g. ``"cm deg"``; ``"m rad"`` (the default) with
            ``decimals=None`` round-trips exactly.
        decimals: fixed number of decimals for x, y, theta, 0 to 17 (``None``: ``repr``).
    """
    check_demonstration_arg(demo, "demo")
    check_decimals(decimals)
    lscale, ascale, canonical = parse_units(units, argument="units")
    out = [f"# units: {canonical}"]
    out.append("# footprints: " + ",".join(
        f"{o}={float(f[0])!r}x{float(f[1])!r}" for o, f in zip(demo.objects, demo.footprints)))
    out.append(f"# workspace: {demo.workspace.width!r}x{demo.workspace.height!r}")
    out.append(",".join(CSV_HEADER))
    xy = demo.poses[..., :2] if lscale == 1.0 else demo.poses[..., :2] / lscale
    th = demo.poses[..., 2] if ascale == 1.0 else demo.poses[..., 2] / ascale
    for k in range(demo.n_frames):
        t = repr(float(demo.times[k]))
        for i, name in enumerate(demo.objects):
            out.append(f"{t},{name},{_float_text(xy[k, i, 0], decimals)},"
                       f"{_float_text(xy[k, i, 1], decimals)},{_float_text(th[k, i], decimals)}")
    return "\n".join(out) + "\n"


def check_demonstration_arg(demo: object, argument: str) -> None:
    """Raise :class:`DemonstrationError` naming ``argument`` unless ``demo`` is a Demonstration."""
    if not isinstance(demo, Demonstration):
        raise DemonstrationError(f"must be an alice_gym.Demonstration, got "
                                 f"{type(demo).__name__} {demo!r:.40}", argument=argument)


def check_decimals(decimals: object, argument: str = "decimals", allow_none: bool = True) -> None:
    """Raise :class:`DemonstrationError` unless ``decimals`` is an int in 0..17 (or None)."""
    if decimals is None and allow_none:
        return
    if isinstance(decimals, bool) or not isinstance(decimals, int) or not 0 <= decimals <= 17:
        raise DemonstrationError(f"must be an integer number of decimals in 0..17, got "
                                 f"{decimals!r:.40}", argument=argument)


def write_csv(demo: Demonstration, path: PathArg, *, units: str = "m rad",
              decimals: int | None = None) -> None:
    """Write ``demo`` as a demonstration CSV, atomically (see :func:`format_csv`)."""
    atomic_write_text(path, format_csv(demo, units=units, decimals=decimals))


# --------------------------------------------------------------------------- start files


def write_start_csv(path: PathArg, objects: Sequence[str], poses: ArrayLike, *,
                    units: str = "m rad") -> None:
    """Write a start-configuration CSV atomically (``repr`` floats: exact in ``m rad``)."""
    names = names_arg(objects, "objects") or ()
    arr = check_poses_array(poses, len(names), ndim=2, argument="poses")
    lscale, ascale, canonical = parse_units(units, argument="units")
    out = [f"# units: {canonical}", ",".join(START_HEADER)]
    for name, (x, y, th) in zip(names, arr):
        xs = x if lscale == 1.0 else x / lscale
        ys = y if lscale == 1.0 else y / lscale
        ts = th if ascale == 1.0 else th / ascale
        out.append(f"{name},{float(xs)!r},{float(ys)!r},{float(ts)!r}")
    atomic_write_text(path, "\n".join(out) + "\n")
