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
import difflib
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alice_gym.core.errors import DemonstrationError, InputError, WorkspaceError, choices_text
from alice_gym.core.io import atomic_write_text
from alice_gym.core.numeric import (
    MAX_ANGLE,
    MAX_COORDINATE,
    MAX_TIME,
    MIN_TIME_STEP,
    TIME_STEP_SLACK,
    fmt,
    parse_number,
    quote,
)
from alice_gym.core.types import check_poses_array
from alice_gym.core.workspace import (
    EDGE_TOLERANCE,
    MAX_TABLE_SIZE,
    Workspace,
    check_table_size,
    configuration_problems,
    default_footprint,
)

__all__ = [
    "Demonstration",
    "read_csv",
    "write_csv",
    "parse_csv_text",
    "format_csv",
    "read_start_csv",
    "write_start_csv",
    "parse_units",
    "LENGTH_UNITS",
    "ANGLE_UNITS",
    "CSV_HEADER",
    "START_HEADER",
    "MAX_FILE_BYTES",
]

#: Length units accepted in ``# units:`` comments and ``units=`` arguments (metres per unit).
LENGTH_UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: Angle units accepted in ``# units:`` comments and ``units=`` arguments (radians per unit).
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": math.pi / 180.0}
CSV_HEADER = ("time", "object", "x", "y", "theta")
START_HEADER = ("object", "x", "y", "theta")
_COMMENT_KEYS = ("units", "footprints", "workspace")
#: The longest object name.
MAX_NAME_LENGTH = 100
#: The most bytes read from one demonstration or start file (or stream).
MAX_FILE_BYTES = 256 * 1024 * 1024

PathArg = str | PathLike[str]


# --------------------------------------------------------------------------- units


def parse_units(
    text: str,
    *,
    path: PathArg | None = None,
    line: int | None = None,
    argument: str | None = None,
) -> tuple[float, float, str]:
    """Parse a units string such as ``"cm deg"`` (either order; one of them may be omitted).

    Returns:
        ``(metres per length unit, radians per angle unit, canonical "L A" text)``;
        an omitted part defaults to ``m`` or ``rad``.

    Raises:
        DemonstrationError: an unknown or repeated unit, naming the valid ones.
    """
    if not isinstance(text, str):
        raise DemonstrationError(f"units must be a string such as 'cm deg', got {text!r:.40}",
                                 path=path, line=line, argument=argument)
    length: str | None = None
    angle: str | None = None
    tokens = text.replace(",", " ").split()
    if not tokens:
        raise DemonstrationError(
            f"empty units; expected a length unit ({choices_text(LENGTH_UNITS)}) and an "
            f"angle unit ({choices_text(ANGLE_UNITS)}), e.g. 'cm deg'",
            path=path, line=line, argument=argument,
        )
    for token in tokens:
        t = token.strip().lower()
        if t in LENGTH_UNITS and length is None:
            length = t
        elif t in ANGLE_UNITS and angle is None:
            angle = t
        else:
            raise DemonstrationError(
                f"unknown or repeated unit {quote(token)} in {quote(text)}; valid length units are "
                f"{choices_text(LENGTH_UNITS)}, valid angle units {choices_text(ANGLE_UNITS)}",
                path=path, line=line, argument=argument,
            )
    length = length or "m"
    angle = angle or "rad"
    return LENGTH_UNITS[length], ANGLE_UNITS[angle], f"{length} {angle}"


def _num(text: str, what: str, path: PathArg | None, line: int | None) -> float:
    """A finite float from a text field (:func:`~alice_gym.core.numeric.parse_number`), or a
    DemonstrationError naming file and line."""
    return parse_number(text, what, path=path, line=line, error=DemonstrationError)


def _ranged(text: str, what: str, scale: float, limit: float, unit: str,
            path: PathArg | None, line: int | None) -> float:
    """``_num(text) * scale``, checked to lie within ``+-limit`` (SI ``unit``)."""
    value = _num(text, what, path, line) * scale
    if not abs(value) <= limit:
        raise DemonstrationError(
            f"{what} = {fmt(value)} {unit} is out of range: must lie within "
            f"+-{fmt(limit)} {unit}", path=path, line=line)
    return value


def _pose_fields(fields: Sequence[str], lscale: float, ascale: float, path: PathArg | None,
                 line: int) -> tuple[float, float, float]:
    """``(x, y, theta)`` in metres and radians from three text fields, range-checked."""
    return (_ranged(fields[0], "x", lscale, MAX_COORDINATE, "m", path, line),
            _ranged(fields[1], "y", lscale, MAX_COORDINATE, "m", path, line),
            _ranged(fields[2], "theta", ascale, MAX_ANGLE, "rad", path, line))


def _parse_size(
    text: str, what: str, path: PathArg | None, line: int | None
) -> tuple[float, float]:
    """Parse ``"0.10x0.08"`` into two positive floats (metres)."""
    parts = text.strip().lower().split("x")
    shown = quote(text)
    if len(parts) != 2:
        raise DemonstrationError(
            f"malformed {what} {shown}: expected LENGTHxWIDTH in metres, e.g. 0.10x0.08",
            path=path, line=line,
        )
    a = _num(parts[0], f"malformed {what} {shown}", path, line)
    b = _num(parts[1], f"malformed {what} {shown}", path, line)
    if a <= 0 or b <= 0:
        raise DemonstrationError(f"{what} {shown} must be positive", path=path, line=line)
    if a > MAX_TABLE_SIZE or b > MAX_TABLE_SIZE:
        raise DemonstrationError(f"{what} {shown} is out of range: each size must be at most "
                                 f"{fmt(MAX_TABLE_SIZE)} m", path=path, line=line)
    return a, b


def _parse_footprints(
    text: str, path: PathArg | None, line: int | None
) -> dict[str, tuple[float, float]]:
    """Parse ``red=0.10x0.08,green=0.08x0.05``."""
    out: dict[str, tuple[float, float]] = {}
    items = [item for item in text.split(",") if item.strip()]
    if not items:
        raise DemonstrationError(
            "malformed footprints comment: expected NAME=LENGTHxWIDTH[,NAME=LENGTHxWIDTH...]",
            path=path, line=line,
        )
    for item in items:
        if "=" not in item:
            raise DemonstrationError(
                f"malformed footprint {quote(item)}: expected NAME=LENGTHxWIDTH (metres)",
                path=path, line=line,
            )
        name, size = item.split("=", 1)
        name = name.strip()
        if not name:
            raise DemonstrationError(f"malformed footprint {quote(item)}: empty object name",
                                     path=path, line=line)
        if name in out:
            raise DemonstrationError(f"footprint of {quote(name)} given twice", path=path,
                                     line=line)
        out[name] = _parse_size(size, f"footprint of {quote(name)}", path, line)
    return out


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
        _check_path(path)
        lines = _read_lines(path)  # once: a pipe cannot be read twice
        kind = _sniff(lines, path)
        if kind == "csv":
            extra = {"station_map": station_map, "length_unit": length_unit, "rate_hz": rate_hz}
            for name, value in extra.items():
                if value is not None:
                    raise DemonstrationError(
                        f"{name} applies to Polhemus LIBERTY files, but this is a "
                        "demonstration CSV", path=path)
            return parse_csv_text(lines, str(path), units=units, workspace=workspace,
                                  footprints=footprints)
        if units is not None:
            raise DemonstrationError(
                "units applies to demonstration CSV files; for Polhemus LIBERTY files "
                "give length_unit", path=path)
        from alice_gym.core.polhemus import parse_liberty_text

        return parse_liberty_text(lines, str(path), station_map, length_unit=length_unit,
                                  rate_hz=rate_hz, footprints=footprints, workspace=workspace)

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


def _check_path(path: object) -> None:
    """Reject a path that is not a non-empty string or path (an ``int`` would open a file
    descriptor)."""
    if isinstance(path, bool) or not isinstance(path, (str, PathLike)):
        raise DemonstrationError(f"expected a file path, got {type(path).__name__} "
                                 f"{path!r:.40}", argument="path")
    if not str(path):
        raise DemonstrationError("empty path: expected a file name", argument="path")


def _read_capped(handle: Any, limit: int) -> bytearray:
    """Up to ``limit + 1`` bytes of ``handle``, read in chunks (memory stays bounded)."""
    data = bytearray()
    while len(data) <= limit:
        chunk = handle.read(min(1 << 20, limit + 1 - len(data)))
        if not chunk:
            break
        data += chunk
    return data


def _read_lines(path: PathArg) -> list[str]:
    """The file's lines, read once (pipes work) and at most :data:`MAX_FILE_BYTES` of it.

    Raises:
        DemonstrationError: a missing, unreadable, over-long, binary (NUL bytes),
            non-UTF-8 or empty file, naming it.
    """
    _check_path(path)
    limit = MAX_FILE_BYTES
    try:
        with open(path, "rb") as handle:
            data = _read_capped(handle, limit)
    except FileNotFoundError:
        raise DemonstrationError("no such file", path=path) from None
    except IsADirectoryError:
        raise DemonstrationError("is a directory, expected a file", path=path) from None
    except OSError as exc:
        raise DemonstrationError(f"cannot read: {exc.strerror or exc}", path=path) from None
    if len(data) > limit:
        raise DemonstrationError(
            f"longer than {limit} bytes ({limit // (1024 * 1024)} MB), the most a "
            "demonstration or start file may hold", path=path)
    nul = data.find(b"\0")
    if nul >= 0:
        raise DemonstrationError(f"binary data, not text (NUL byte at offset {nul})", path=path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DemonstrationError(f"not UTF-8 text (byte {exc.start})", path=path) from None
    lines = text.splitlines()
    if not any(line.strip() for line in lines):
        raise DemonstrationError("empty file", path=path)
    return lines


def _sniff(lines: Sequence[str], path: PathArg) -> str:
    """``"csv"`` or ``"liberty"`` from the first data line of ``lines`` (or the suffix)."""
    suffix = Path(path).suffix.lower()
    for line in lines:
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if "," in s:
            return "csv"
        first = s.split()[0]
        if first.isascii() and first.isdigit():
            return "liberty"
        break
    if suffix == ".csv":
        return "csv"
    if suffix in (".txt", ".liberty", ".dat"):
        return "liberty"
    raise DemonstrationError(
        "cannot tell the format: expected a demonstration CSV (header "
        f"{','.join(CSV_HEADER)!r}) or Polhemus LIBERTY ASCII (lines 'station x y z azimuth "
        "elevation roll')", path=path)


class _Comments:
    """The ``# key: value`` comments before a CSV header."""

    def __init__(self) -> None:
        self.values: dict[str, tuple[str, int]] = {}


def _comment(line: str, lineno: int, comments: _Comments, path: PathArg | None,
             allowed: Sequence[str]) -> None:
    """Record one leading comment line; misspelt known keys are errors."""
    body = line.strip()[1:].strip()
    if ":" not in body:
        return
    key, value = body.split(":", 1)
    key_norm = key.strip().lower()
    if key_norm in allowed:
        if key_norm in comments.values:
            raise DemonstrationError(f"'# {key_norm}:' given twice (first at line "
                                     f"{comments.values[key_norm][1]})", path=path, line=lineno)
        comments.values[key_norm] = (value.strip(), lineno)
        return
    if key_norm in _COMMENT_KEYS:
        raise DemonstrationError(f"'# {key_norm}:' is not allowed in this file; allowed keys "
                                 f"are {choices_text(allowed)}", path=path, line=lineno)
    close = difflib.get_close_matches(key_norm, _COMMENT_KEYS, n=1, cutoff=0.75)
    if close and " " not in key_norm.strip():
        raise DemonstrationError(f"unknown comment key {quote(key)}; did you mean "
                                 f"'# {close[0]}:'?", path=path, line=lineno)


def _split_header(lines: list[str], path: PathArg | None, expected: tuple[str, ...],
                  allowed: Sequence[str]) -> tuple[_Comments, int]:
    """Parse leading comments and the header; returns the comments and the header's index."""
    comments = _Comments()
    for idx, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            _comment(s, idx + 1, comments, path, allowed)
            continue
        fields = tuple(f.strip() for f in s.split(","))
        if fields != expected:
            raise DemonstrationError(
                f"wrong header {quote(s)}: expected exactly {','.join(expected)!r}",
                path=path, line=idx + 1)
        return comments, idx
    raise DemonstrationError(f"no header line: expected {','.join(expected)!r}", path=path)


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
    path = source
    lines = _text_lines(text)
    fp_arg = check_footprints_arg(footprints)
    check_workspace_arg(workspace)
    if not any(line.strip() for line in lines):
        raise DemonstrationError("empty file", path=path)
    comments, header_idx = _split_header(lines, path, CSV_HEADER, _COMMENT_KEYS)
    lscale, ascale = _unit_scales(units, comments, path)
    fp_map: dict[str, tuple[float, float]] = {}
    fp_line: int | None = None
    if "footprints" in comments.values:
        value, fp_line = comments.values["footprints"]
        fp_map = _parse_footprints(value, path, fp_line)
    ws = workspace
    if ws is None and "workspace" in comments.values:
        value, ln = comments.values["workspace"]
        ws = _parse_workspace(value, path, ln)
    ws = ws or Workspace()

    objects: list[str] = []
    frame_times: list[float] = []
    frame_lines: list[int] = []  # first line of each frame
    rows: list[list[float]] = []  # per frame: N*3 values in object order
    line_of: list[list[int]] = []
    cur_time: float | None = None
    cur: dict[str, tuple[float, float, float, int]] = {}
    cur_first_line = 0

    def close_frame() -> None:
        if cur_time is None:
            return
        if not frame_times:
            objects.extend(cur.keys())
        else:
            missing = [o for o in objects if o not in cur]
            if missing:
                last = max(v[3] for v in cur.values())
                raise DemonstrationError(
                    f"frame {len(frame_times) + 1} (time {cur_time!r} s, lines "
                    f"{cur_first_line}-{last}) has no row for object(s) "
                    f"{choices_text(missing)}; every frame needs every object",
                    path=path, line=cur_first_line)
        frame_times.append(cur_time)
        frame_lines.append(cur_first_line)
        rows.append([v for o in objects for v in cur[o][:3]])
        line_of.append([cur[o][3] for o in objects])

    for lineno, fields in _data_rows(lines, header_idx, CSV_HEADER, path):
        t = _ranged(fields[0], "time", 1.0, MAX_TIME, "s", path, lineno)
        name = fields[1].strip()
        if not name:
            raise DemonstrationError("empty object name", path=path, line=lineno)
        x, y, th = _pose_fields(fields[2:5], lscale, ascale, path, lineno)
        if cur_time is None or t != cur_time:
            if cur_time is not None and t < cur_time:
                raise DemonstrationError(
                    f"time {fields[0].strip()} goes backwards (the previous frame is at "
                    f"{cur_time!r} s, line {cur_first_line}); rows must be grouped by frame in "
                    "increasing time order", path=path, line=lineno)
            close_frame()
            cur_time, cur, cur_first_line = t, {}, lineno
        if name in cur:
            raise DemonstrationError(
                f"object {name!r} appears twice at time {t!r} s (lines {cur[name][3]} and "
                f"{lineno})", path=path, line=lineno)
        if frame_times and name not in objects:
            raise DemonstrationError(
                f"object {name!r} is not in the first frame (objects: {choices_text(objects)})",
                path=path, line=lineno)
        cur[name] = (x, y, th, lineno)
    if cur_time is None:
        raise DemonstrationError("no data rows after the header", path=path,
                                 line=header_idx + 1)
    close_frame()
    if len(frame_times) < 2:
        raise DemonstrationError(f"needs at least 2 frames (distinct times), got "
                                 f"{len(frame_times)}", path=path)
    unknown = sorted(set(fp_map) - set(objects)) if fp_line is not None else []
    if unknown:
        raise DemonstrationError(f"footprints given for unknown object(s) {unknown}; objects "
                                 f"are {choices_text(objects)}", path=path, line=fp_line)
    fp_map.update(check_names_known(fp_arg, objects, "footprints"))
    fps = np.array([fp_map.get(o, default_footprint(o)) for o in objects], dtype=np.float64)
    poses = np.array(rows, dtype=np.float64).reshape(len(frame_times), len(objects), 3)
    lines_arr = np.array(line_of, dtype=np.int64)
    try:
        return Demonstration(tuple(objects), np.array(frame_times), poses, fps, ws,
                             source=None if path is None else str(path))
    except InputError as exc:
        frame = getattr(exc, "frame", None)
        if frame is None:
            raise
        obj = getattr(exc, "object_index", 0)
        raise type(exc)(exc.reason, path=path, line=int(lines_arr[frame, obj])) from None


def _text_lines(text: object) -> list[str]:
    """The lines of ``text`` (a string or a sequence of strings)."""
    if isinstance(text, str):
        return text.splitlines()
    if isinstance(text, Sequence) and all(isinstance(line, str) for line in text):
        return list(text)
    raise DemonstrationError(f"expected the file's text or a list of its lines, got "
                             f"{type(text).__name__}", argument="text")


def _parse_workspace(value: str, path: PathArg | None, line: int) -> Workspace:
    """The ``# workspace: WIDTHxHEIGHT`` comment as a :class:`Workspace`, range-checked."""
    parts = value.strip().lower().split("x")
    if len(parts) != 2:
        raise DemonstrationError(
            f"malformed workspace {quote(value)}: expected WIDTHxHEIGHT in metres, e.g. 0.5x0.5",
            path=path, line=line)
    sizes = [_num(part, f"malformed workspace {quote(value)}", path, line) for part in parts]
    for name, size in zip(("width", "height"), sizes):
        problem = check_table_size(size, name)
        if problem is not None:
            raise WorkspaceError(problem, path=path, line=line)
    return Workspace(sizes[0], sizes[1])


def check_workspace_arg(workspace: object, argument: str = "workspace") -> None:
    """Raise :class:`DemonstrationError` unless ``workspace`` is ``None`` or a Workspace."""
    if workspace is not None and not isinstance(workspace, Workspace):
        raise DemonstrationError(f"must be an alice_gym.core.workspace.Workspace or None, got "
                                 f"{type(workspace).__name__} {workspace!r:.40}",
                                 argument=argument)


def check_footprints_arg(footprints: object, argument: str = "footprints"
                         ) -> dict[str, tuple[float, float]]:
    """Validate a ``{name: (length, width)}`` footprints argument (metres).

    Returns:
        A plain dict of float pairs (empty for ``None``).

    Raises:
        DemonstrationError: not a mapping, a key that is not a string, or a value
            that is not two positive finite numbers of at most 2 m, naming the entry.
    """
    if footprints is None:
        return {}
    if not isinstance(footprints, Mapping):
        raise DemonstrationError(f"must be a mapping {{name: (length, width)}} in metres, got "
                                 f"{type(footprints).__name__} {footprints!r:.40}",
                                 argument=argument)
    out: dict[str, tuple[float, float]] = {}
    for name, size in footprints.items():
        if not isinstance(name, str):
            raise DemonstrationError(f"keys must be object names, got {name!r:.40}",
                                     argument=argument)
        try:
            arr = np.asarray(size, dtype=np.float64)
        except (TypeError, ValueError):
            arr = np.zeros(0)
        if isinstance(size, (str, bytes)) or arr.shape != (2,) or \
                not np.all(np.isfinite(arr)) or np.any(arr <= 0) or np.any(arr > MAX_TABLE_SIZE):
            raise DemonstrationError(
                f"footprint of {quote(name)} must be (length, width): two positive numbers of "
                f"metres, at most {fmt(MAX_TABLE_SIZE)} m, got {size!r:.40}", argument=argument)
        out[name] = (float(arr[0]), float(arr[1]))
    return out


def check_names_known(mapping: Mapping[str, Any], objects: Sequence[str],
                      argument: str) -> Mapping[str, Any]:
    """Raise :class:`DemonstrationError` naming the first key of ``mapping`` that is not an
    object (with a close match, if any); returns ``mapping``."""
    for name in mapping:
        if name not in objects:
            close = difflib.get_close_matches(name, list(objects), n=1, cutoff=0.6)
            if not close:
                close = [o for o in objects if o.lower() == str(name).lower()]
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise DemonstrationError(f"unknown object {quote(name)}{hint}; objects are "
                                     f"{choices_text(objects)}", argument=argument)
    return mapping


def _unit_scales(units: str | None, comments: Any, path: PathArg | None) -> tuple[float, float]:
    """Length and angle scales to SI: the ``units=`` argument, else the ``# units:`` line."""
    if units is not None:
        lscale, ascale, _ = parse_units(units, argument="units")
    elif "units" in comments.values:
        value, ln = comments.values["units"]
        lscale, ascale, _ = parse_units(value, path=path, line=ln)
    else:
        lscale, ascale = 1.0, 1.0
    return lscale, ascale


def _data_rows(
    lines: list[str], header_idx: int, header: Sequence[str], path: PathArg | None
) -> Iterator[tuple[int, list[str]]]:
    """``(line number, fields)`` of the data rows after the header; blank lines skipped.

    Raises :class:`DemonstrationError` for a comment after the header or a row
    with the wrong number of comma-separated fields.
    """
    for idx in range(header_idx + 1, len(lines)):
        s = lines[idx].strip()
        lineno = idx + 1
        if not s:
            continue
        if s.startswith("#"):
            raise DemonstrationError("comment lines must come before the header", path=path,
                                     line=lineno)
        fields = s.split(",")
        if len(fields) != len(header):
            raise DemonstrationError(
                f"expected {len(header)} comma-separated fields ({','.join(header)}), got "
                f"{len(fields)}", path=path, line=lineno)
        yield lineno, fields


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
    return parse_csv_text(_read_lines(path), str(path), units=units, workspace=workspace,
                          footprints=footprints)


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


def read_start_csv(
    path: PathArg,
    objects: Sequence[str] | None = None,
    *,
    units: str | None = None,
    workspace: Workspace | None = None,
    footprints: ArrayLike | Mapping[str, tuple[float, float]] | None = None,
) -> tuple[tuple[str, ...], NDArray[np.float64]]:
    """Read a start-configuration CSV (header ``object,x,y,theta``).

    Args:
        path: the file.
        objects: if given, the result follows this order and the file must name
            exactly these objects.
        units: overrides the file's ``# units:`` comment.
        workspace: if given, the configuration is validated against it (footprints
            on the table, no overlap) with ``footprints`` (``(N, 2)`` in the
            result's order, or a mapping by name; default by name).

    Returns:
        ``(objects, poses)`` with poses ``(N, 3)`` in metres and radians.
    """
    order_arg = _names_arg(objects, "objects")
    check_workspace_arg(workspace)
    lines = _read_lines(path)
    comments, header_idx = _split_header(lines, path, START_HEADER, ("units",))
    lscale, ascale = _unit_scales(units, comments, path)
    found: dict[str, tuple[list[float], int]] = {}
    for lineno, fields in _data_rows(lines, header_idx, START_HEADER, path):
        name = fields[0].strip()
        if not name:
            raise DemonstrationError("empty object name", path=path, line=lineno)
        if name in found:
            raise DemonstrationError(f"object {quote(name)} given twice (lines "
                                     f"{found[name][1]} and {lineno})", path=path, line=lineno)
        found[name] = (list(_pose_fields(fields[1:4], lscale, ascale, path, lineno)), lineno)
    if not found:
        raise DemonstrationError("no rows after the header", path=path, line=header_idx + 1)
    if order_arg is not None:
        order = order_arg
        missing = [o for o in order if o not in found]
        extra = [o for o in found if o not in order]
        if missing:
            raise DemonstrationError(f"no row for object(s) {choices_text(missing)}", path=path)
        if extra:
            raise DemonstrationError(
                f"unknown object {quote(extra[0])}; expected {choices_text(order)}", path=path,
                line=found[extra[0]][1])
    else:
        order = tuple(found)
    poses = check_poses_array([found[o][0] for o in order], len(order), ndim=2,
                              argument=str(path))
    if workspace is not None:
        fps = _start_footprints(footprints, order)
        problems = configuration_problems(poses, fps, order, workspace)
        if problems:
            raise WorkspaceError("start configuration: " + "; ".join(problems), path=path)
    return order, poses


def _names_arg(objects: object, argument: str) -> tuple[str, ...] | None:
    """``objects`` as a tuple of names (or None), or a DemonstrationError naming ``argument``."""
    if objects is None:
        return None
    if isinstance(objects, str) or not isinstance(objects, Sequence) or \
            not all(isinstance(o, str) for o in objects):
        raise DemonstrationError(f"must be a sequence of object names, got {objects!r:.60}",
                                 argument=argument)
    return tuple(objects)


def _start_footprints(footprints: object, order: tuple[str, ...]) -> NDArray[np.float64]:
    """The ``(N, 2)`` footprints of a start file's objects from the ``footprints`` argument."""
    if footprints is None or isinstance(footprints, Mapping):
        fp_map = check_names_known(check_footprints_arg(footprints), order, "footprints")
        return np.array([fp_map.get(o, default_footprint(o)) for o in order], dtype=np.float64)
    try:
        fps = np.asarray(footprints, dtype=np.float64)
    except (TypeError, ValueError):
        fps = np.zeros(0)
    if fps.shape != (len(order), 2) or not np.all(np.isfinite(fps)) or np.any(fps <= 0) \
            or np.any(fps > MAX_TABLE_SIZE):
        raise DemonstrationError(
            f"must be a mapping by name or ({len(order)}, 2) positive lengths of at most "
            f"{fmt(MAX_TABLE_SIZE)} m, got {footprints!r:.40}", argument="footprints")
    return fps


def write_start_csv(path: PathArg, objects: Sequence[str], poses: ArrayLike, *,
                    units: str = "m rad") -> None:
    """Write a start-configuration CSV atomically (``repr`` floats: exact in ``m rad``)."""
    names = _names_arg(objects, "objects") or ()
    arr = check_poses_array(poses, len(names), ndim=2, argument="poses")
    lscale, ascale, canonical = parse_units(units, argument="units")
    out = [f"# units: {canonical}", ",".join(START_HEADER)]
    for name, (x, y, th) in zip(names, arr):
        xs = x if lscale == 1.0 else x / lscale
        ys = y if lscale == 1.0 else y / lscale
        ts = th if ascale == 1.0 else th / ascale
        out.append(f"{name},{float(xs)!r},{float(ys)!r},{float(ts)!r}")
    atomic_write_text(path, "\n".join(out) + "\n")
