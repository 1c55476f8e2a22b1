"""Polhemus LIBERTY ASCII capture files (report 7.2.1, 9.1).

The LIBERTY 240/8 samples up to eight sensors ("stations") simultaneously at
240 Hz and, in ASCII output mode with the default output list (position and
Euler angles), prints one line per station sample.  We read that stream in the
following plain form (our definition; the tracker's own header bytes are
reduced to the station number):

    # polhemus-liberty: length_unit=cm rate_hz=240.0      (optional; written by us)
      1   12.3456  38.0000   1.2000   15.0000   0.1000  -0.2000
      2   12.0000  10.0000   1.2000    0.0000   0.0000   0.0000
      3   ...

* fields are whitespace separated: ``station x y z azimuth elevation roll``;
  the station is a positive integer (``01`` is accepted), positions are in
  centimetres (or inches: ``length_unit="in"``), angles in degrees;
* the samples of all stations of one frame are consecutive and in the same
  station order in every frame; frames follow at a fixed rate (``rate_hz``,
  default 240 Hz), so frame ``k`` is at ``k / rate_hz`` seconds;
* optionally every line carries a frame counter after the station number
  (``station frame x y z azimuth elevation roll``); then the lines of one frame
  share the counter, counters increase, and frame times are
  ``(counter - first counter) / rate_hz`` (dropped frames leave gaps);
* lines starting with ``#`` and blank lines are ignored;
* numbers are plain ASCII decimals and the station and counter plain ASCII
  digits (:mod:`alice_gym.core.numeric`); ``rate_hz`` lies in ``[MIN_RATE_HZ,
  MAX_RATE_HZ]`` (0.001 Hz to 1 MHz), and positions and angles in the ranges of
  :mod:`alice_gym.core.numeric`.

Table-plane projection: ``(x, y)`` become the object's table position (the
source must sit at the table's lower-left corner with its x and y axes along
the table's edges) and the azimuth, the rotation about the vertical, becomes
``theta`` (counter-clockwise from +x seen from above); ``z``, elevation and
roll are dropped.  Stations map to object names through ``station_map``
(default ``1 -> red, 2 -> green, 3 -> blue``, restricted to the stations
present in the file).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from os import PathLike
from pathlib import Path

import numpy as np

from alice_gym.core.demonstration import (
    Demonstration,
    _num,
    _ranged,
    _read_lines,
    _text_lines,
    check_decimals,
    check_demonstration_arg,
    check_footprints_arg,
    check_names_known,
    check_workspace_arg,
)
from alice_gym.core.errors import DemonstrationError, InputError, choices_text
from alice_gym.core.io import atomic_write_text
from alice_gym.core.numeric import MAX_ANGLE, MAX_COORDINATE, fmt, parse_count, parse_number, quote
from alice_gym.core.workspace import Workspace, default_footprint

__all__ = [
    "read_liberty",
    "write_liberty",
    "parse_liberty_text",
    "DEFAULT_STATION_MAP",
    "LIBERTY_LENGTH_UNITS",
    "DEFAULT_RATE_HZ",
    "MIN_RATE_HZ",
    "MAX_RATE_HZ",
]

#: Station number -> object name when none is given.
DEFAULT_STATION_MAP: dict[int, str] = {1: "red", 2: "green", 3: "blue"}
#: Position units of the LIBERTY's ASCII output (metres per unit).
LIBERTY_LENGTH_UNITS: dict[str, float] = {"cm": 0.01, "in": 0.0254}
#: The LIBERTY 240/8's update rate per sensor.
DEFAULT_RATE_HZ = 240.0
#: The slowest and fastest sample rates accepted (Hz): frames at least 1 microsecond apart.
MIN_RATE_HZ = 1e-3
MAX_RATE_HZ = 1e6
_MAGIC = "polhemus-liberty:"

PathArg = str | PathLike[str]


def _length_scale(unit: str, *, path: PathArg | None = None, line: int | None = None,
                  argument: str | None = None) -> float:
    if not isinstance(unit, str):
        raise DemonstrationError(f"length unit must be a string, one of "
                                 f"{choices_text(LIBERTY_LENGTH_UNITS)}, got {unit!r:.40}",
                                 path=path, line=line, argument=argument)
    try:
        return LIBERTY_LENGTH_UNITS[unit.strip().lower()]
    except KeyError:
        raise DemonstrationError(
            f"unknown length unit {quote(unit)}; valid units are "
            f"{choices_text(LIBERTY_LENGTH_UNITS)}",
            path=path, line=line, argument=argument) from None


def _check_rate(rate: float, **where: object) -> float:
    """``rate`` as a float in ``[MIN_RATE_HZ, MAX_RATE_HZ]``, or a DemonstrationError."""
    if isinstance(rate, bool) or not isinstance(rate, (int, float, np.integer, np.floating)):
        raise DemonstrationError(f"rate_hz must be a number of Hz, got {rate!r:.40}",
                                 **where)  # type: ignore[arg-type]
    if not (math.isfinite(rate) and MIN_RATE_HZ <= rate <= MAX_RATE_HZ):
        raise DemonstrationError(f"rate_hz must be a positive number of Hz in "
                                 f"[{fmt(MIN_RATE_HZ)}, {fmt(MAX_RATE_HZ)}], got {fmt(rate)}",
                                 **where)  # type: ignore[arg-type]
    return float(rate)


def _station(text: str, path: PathArg | None, line: int) -> int:
    n = parse_count(text, "a positive integer station number", path=path, line=line,
                    error=DemonstrationError)
    if n <= 0:
        raise DemonstrationError(f"expected a positive integer station number, got "
                                 f"{quote(text)}", path=path, line=line)
    return n


def _check_station_map(station_map: object) -> dict[int, str] | None:
    """Validate a ``{station: object name}`` argument; returns a plain dict (or None)."""
    if station_map is None:
        return None
    if not isinstance(station_map, Mapping) or not station_map:
        raise DemonstrationError(f"must be a non-empty mapping {{station number: object name}}, "
                                 f"got {station_map!r:.40}", argument="station_map")
    out: dict[int, str] = {}
    for key, name in station_map.items():
        if isinstance(key, bool) or not isinstance(key, (int, np.integer)) or key <= 0:
            raise DemonstrationError(f"station numbers must be positive integers, got "
                                     f"{key!r:.40}", argument="station_map")
        if not isinstance(name, str) or not name.strip() or name != name.strip():
            raise DemonstrationError(f"station {int(key)} must map to an object name (a "
                                     f"non-empty trimmed string), got {name!r:.40}",
                                     argument="station_map")
        out[int(key)] = name
    if len(set(out.values())) != len(out):
        raise DemonstrationError("station_map maps two stations to the same object",
                                 argument="station_map")
    return out


_Record = tuple[int, int | None, float, float, float, int]


def _liberty_records(
    lines: list[str], path: PathArg | None
) -> tuple[list[_Record], tuple[str, int] | None, tuple[str, int] | None]:
    """The samples ``(station, counter, x, y, azimuth, line)`` (file units, degrees) and the
    ``# polhemus-liberty:`` settings ``(text, line)`` of length unit and rate."""
    file_unit: tuple[str, int] | None = None
    file_rate: tuple[str, int] | None = None
    records: list[_Record] = []
    n_fields: int | None = None
    for idx, raw in enumerate(lines):
        s = raw.strip()
        lineno = idx + 1
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            if body.lower().startswith(_MAGIC):
                for item in body[len(_MAGIC):].split():
                    if "=" not in item:
                        raise DemonstrationError(f"malformed setting {quote(item)}: expected "
                                                 "KEY=VALUE", path=path, line=lineno)
                    key, value = item.split("=", 1)
                    if key == "length_unit":
                        file_unit = (value, lineno)
                    elif key == "rate_hz":
                        file_rate = (value, lineno)
                    else:
                        raise DemonstrationError(
                            f"unknown setting {quote(key)}; valid settings are "
                            f"{choices_text(['length_unit', 'rate_hz'])}", path=path, line=lineno)
            continue
        fields = s.split()
        if n_fields is None:
            if len(fields) not in (7, 8):
                raise DemonstrationError(
                    f"expected 7 fields (station x y z azimuth elevation roll) or 8 (with a "
                    f"frame counter after the station), got {len(fields)}", path=path, line=lineno)
            n_fields = len(fields)
        elif len(fields) != n_fields:
            raise DemonstrationError(
                f"expected {n_fields} fields like the first data line, got {len(fields)}",
                path=path, line=lineno)
        station = _station(fields[0], path, lineno)
        counter: int | None = None
        if n_fields == 8:
            counter = parse_count(fields[1], "an integer frame counter", path=path,
                                  line=lineno, error=DemonstrationError)
        vals = fields[-6:]
        x = _num(vals[0], "x", path, lineno)
        y = _num(vals[1], "y", path, lineno)
        for name, v in zip(("z", "elevation", "roll"), (vals[2], vals[4], vals[5])):
            _num(v, name, path, lineno)
        az = _ranged(vals[3], "azimuth", 1.0, math.degrees(MAX_ANGLE), "deg", path, lineno)
        records.append((station, counter, x, y, az, lineno))
    if not records:
        raise DemonstrationError("no samples (only comments or blank lines)", path=path)
    return records, file_unit, file_rate


def parse_liberty_text(
    lines: list[str],
    source: str | None = None,
    station_map: Mapping[int, str] | None = None,
    *,
    length_unit: str | None = None,
    rate_hz: float | None = None,
    footprints: Mapping[str, tuple[float, float]] | None = None,
    workspace: Workspace | None = None,
) -> Demonstration:
    """Parse LIBERTY ASCII lines (see the module docstring); ``source`` names them in errors."""
    path = source
    lines = _text_lines(lines)
    checked_map = _check_station_map(station_map)
    fp_arg = check_footprints_arg(footprints)
    check_workspace_arg(workspace)
    records, file_unit, file_rate = _liberty_records(lines, path)

    if length_unit is not None:
        lscale = _length_scale(length_unit, argument="length_unit")
    elif file_unit is not None:
        lscale = _length_scale(file_unit[0], path=path, line=file_unit[1])
    else:
        lscale = LIBERTY_LENGTH_UNITS["cm"]
    if rate_hz is not None:
        rate = _check_rate(rate_hz, argument="rate_hz")
    elif file_rate is not None:
        file_hz = parse_number(file_rate[0], "rate_hz", path=path, line=file_rate[1],
                               error=DemonstrationError)
        rate = _check_rate(file_hz, path=path, line=file_rate[1])
    else:
        rate = DEFAULT_RATE_HZ

    # Station order: the first frame (until a station repeats or the counter changes).
    order: list[int] = []
    for station, counter, *_rest in records:
        if station in order or (counter is not None and counter != records[0][1]):
            break
        order.append(station)
    if checked_map is None:
        smap = {s: DEFAULT_STATION_MAP[s] for s in order if s in DEFAULT_STATION_MAP}
        unknown = [s for s in order if s not in DEFAULT_STATION_MAP]
        if unknown:
            line = next(r[5] for r in records if r[0] == unknown[0])
            raise DemonstrationError(
                f"unknown station {unknown[0]} (the default station map knows "
                f"{choices_text(str(k) for k in DEFAULT_STATION_MAP)}); pass station_map",
                path=path, line=line)
    else:
        smap = checked_map
        for record in records:
            station, lineno = record[0], record[5]
            if station not in smap:
                raise DemonstrationError(
                    f"unknown station {station}; station_map has "
                    f"{choices_text(str(k) for k in sorted(smap))}", path=path, line=lineno)
        absent = [s for s in smap if s not in order]
        if absent:
            raise DemonstrationError(
                f"station {absent[0]} ({smap[absent[0]]!r}) has no sample in the first frame "
                f"(lines {records[0][5]}-{records[len(order) - 1][5]})",
                path=path, line=records[0][5])
    n = len(order)
    frames: list[list[tuple[float, float, float]]] = []
    counters: list[int] = []
    frame_lines: list[list[int]] = []
    pos = 0
    while pos < len(records):
        k = len(frames)
        first_line = records[pos][5]
        counter0 = records[pos][1]
        if counter0 is not None and counters and counter0 <= counters[-1]:
            raise DemonstrationError(
                f"frame counter {counter0} does not increase (previous frame {counters[-1]})",
                path=path, line=first_line)
        row: list[tuple[float, float, float]] = []
        lns: list[int] = []
        for j, expected in enumerate(order):
            if pos + j >= len(records):
                raise DemonstrationError(
                    f"frame {k + 1} (from line {first_line}) ends early: no sample for station "
                    f"{expected} ({smap[expected]!r})", path=path, line=records[-1][5])
            station, counter, x, y, az, lineno = records[pos + j]
            if counter0 is not None and counter != counter0:
                raise DemonstrationError(
                    f"frame {counter0} (from line {first_line}) has no sample for station "
                    f"{expected} ({smap[expected]!r}); got frame counter {counter}",
                    path=path, line=lineno)
            if station != expected:
                raise DemonstrationError(
                    f"expected station {expected} ({smap[expected]!r}) in frame {k + 1} (from "
                    f"line {first_line}), got station {station}: a sample is missing or out "
                    f"of order (station order {' '.join(str(s) for s in order)})",
                    path=path, line=lineno)
            row.append((_coordinate(x * lscale, "x", path, lineno),
                        _coordinate(y * lscale, "y", path, lineno), math.radians(az)))
            lns.append(lineno)
        pos += n
        frames.append(row)
        frame_lines.append(lns)
        if counter0 is not None:
            counters.append(counter0)
    if len(frames) < 2:
        raise DemonstrationError(f"needs at least 2 frames, got {len(frames)}", path=path)
    if counters:
        times = (np.array(counters, dtype=np.float64) - counters[0]) / rate
    else:
        times = np.arange(len(frames), dtype=np.float64) / rate
    objects = tuple(smap[s] for s in order)
    fp_map = dict(check_names_known(fp_arg, objects, "footprints"))
    fps = np.array([fp_map.get(o, default_footprint(o)) for o in objects], dtype=np.float64)
    poses = np.array(frames, dtype=np.float64)
    lines_arr = np.array(frame_lines, dtype=np.int64)
    try:
        return Demonstration(objects, times, poses, fps, workspace or Workspace(),
                             source=None if path is None else str(path))
    except InputError as exc:
        frame = getattr(exc, "frame", None)
        if frame is None:
            raise
        raise type(exc)(exc.reason, path=path,
                        line=int(lines_arr[frame, getattr(exc, "object_index", 0)])) from None


def _coordinate(value: float, what: str, path: PathArg | None, line: int) -> float:
    """``value`` (metres), checked to lie within +-MAX_COORDINATE."""
    if not abs(value) <= MAX_COORDINATE:
        raise DemonstrationError(f"{what} = {fmt(value)} m is out of range: must lie within "
                                 f"+-{fmt(MAX_COORDINATE)} m", path=path, line=line)
    return value


def read_liberty(
    path: PathArg,
    station_map: Mapping[int, str] | None = None,
    *,
    length_unit: str | None = None,
    rate_hz: float | None = None,
    footprints: Mapping[str, tuple[float, float]] | None = None,
    workspace: Workspace | None = None,
) -> Demonstration:
    """Read a Polhemus LIBERTY ASCII capture as a :class:`Demonstration`.

    Args:
        path: the capture file.
        station_map: station number -> object name (default 1 red, 2 green, 3 blue,
            restricted to the stations present); every station in the file must be mapped.
        length_unit: ``"cm"`` or ``"in"``; default: the file's ``# polhemus-liberty:``
            setting, else ``"cm"``.
        rate_hz: sample rate; default: the file's setting, else 240 Hz.
        footprints: ``{name: (length, width)}`` metres (default by name).
        workspace: the demonstrator's table (default 0.5 m x 0.5 m).
    """
    return parse_liberty_text(_read_lines(path), str(path), station_map,
                              length_unit=length_unit, rate_hz=rate_hz, footprints=footprints,
                              workspace=workspace)


def write_liberty(
    demo: Demonstration,
    path: PathArg,
    station_map: Mapping[int, str] | None = None,
    *,
    length_unit: str = "cm",
    rate_hz: float = DEFAULT_RATE_HZ,
    frame_counter: bool = False,
    z: float = 0.0,
    decimals: int = 4,
) -> None:
    """Write ``demo`` as LIBERTY ASCII (elevation and roll 0, height ``z`` in metres).

    The demonstration's frames must lie on the ``rate_hz`` grid: consecutive
    (``times[k] = times[0] + k / rate_hz``) without a frame counter, or any
    subset of the grid with one.  Values are rounded to ``decimals`` (0 to 17).
    """
    check_demonstration_arg(demo, "demo")
    check_decimals(decimals, allow_none=False)
    scale = _length_scale(length_unit, argument="length_unit")
    rate = _check_rate(rate_hz, argument="rate_hz")
    if isinstance(z, bool) or not isinstance(z, (int, float)) or not abs(z) <= MAX_COORDINATE:
        raise DemonstrationError(f"must be a height in metres within +-{fmt(MAX_COORDINATE)} m, "
                                 f"got {z!r:.40}", argument="z")
    smap = dict(DEFAULT_STATION_MAP) if station_map is None else _check_station_map(station_map)
    assert smap is not None
    by_name = {name: int(st) for st, name in smap.items()}
    missing = [o for o in demo.objects if o not in by_name]
    if missing:
        raise DemonstrationError(f"no station for object(s) {choices_text(missing)} in "
                                 "station_map", argument="station_map")
    ticks = (demo.times - demo.times[0]) * rate
    counts = np.rint(ticks)
    if np.any(np.abs(ticks - counts) > 1e-6):
        raise DemonstrationError(f"frame times are not on a {rate:g} Hz grid",
                                 argument="demo")
    if not frame_counter and np.any(np.diff(counts) != 1):
        raise DemonstrationError(f"frames are not consecutive at {rate:g} Hz; use "
                                 "frame_counter=True", argument="demo")
    stations = sorted((by_name[o], i) for i, o in enumerate(demo.objects))
    out = [f"# {_MAGIC} length_unit={length_unit} rate_hz={rate!r}"]
    zt = f"{z / scale:.{decimals}f}"
    xy = demo.poses[..., :2] / scale
    az = np.degrees(demo.poses[..., 2])
    for k in range(demo.n_frames):
        for st, i in stations:
            cols = [f"{st:2d}"]
            if frame_counter:
                cols.append(f"{int(counts[k])}")
            cols += [f"{xy[k, i, 0]:.{decimals}f}", f"{xy[k, i, 1]:.{decimals}f}", zt,
                     f"{az[k, i]:.{decimals}f}", f"{0.0:.{decimals}f}", f"{0.0:.{decimals}f}"]
            out.append(" ".join(cols))
    atomic_write_text(Path(path), "\n".join(out) + "\n")
