"""The Polhemus LIBERTY ASCII reader.

The format is described in :mod:`alice_gym.core.polhemus`.  The reader returns the parsed
fields (:class:`~alice_gym.core.readers.text.ParsedDemonstration`);
:mod:`alice_gym.core.demonstration` validates them as a demonstration.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from alice_gym.core.errors import DemonstrationError, choices_text
from alice_gym.core.numeric import MAX_ANGLE, MAX_COORDINATE, fmt, parse_count, parse_number, quote
from alice_gym.core.readers.text import (
    ParsedDemonstration,
    PathArg,
    ReaderOptions,
    check_footprints_arg,
    check_names_known,
    check_workspace_arg,
    num,
    ranged,
    text_lines,
)
from alice_gym.core.workspace import Workspace, default_footprint

__all__ = [
    "parse_liberty_fields",
    "DEFAULT_STATION_MAP",
    "LIBERTY_LENGTH_UNITS",
    "DEFAULT_RATE_HZ",
    "MIN_RATE_HZ",
    "MAX_RATE_HZ",
    "MAGIC",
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
#: The comment that carries a file's settings.
MAGIC = "polhemus-liberty:"


def length_scale(unit: str, *, path: PathArg | None = None, line: int | None = None,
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


def check_rate(rate: float, **where: object) -> float:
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


def check_station_map(station_map: object) -> dict[int, str] | None:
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
    settings: dict[str, tuple[str, int]] = {}
    header: int | None = None
    records: list[_Record] = []
    n_fields: int | None = None
    for idx, raw in enumerate(lines):
        s = raw.strip()
        lineno = idx + 1
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            if body.lower().startswith(MAGIC):
                if header is not None:
                    raise DemonstrationError(
                        f"a second '# {MAGIC}' settings line (the first is line {header}); give "
                        "the settings once", path=path, line=lineno)
                header = lineno
                settings = _settings(body[len(MAGIC):], path, lineno)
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
        x = num(vals[0], "x", path, lineno)
        y = num(vals[1], "y", path, lineno)
        for name, v in zip(("z", "elevation", "roll"), (vals[2], vals[4], vals[5])):
            num(v, name, path, lineno)
        az = ranged(vals[3], "azimuth", 1.0, math.degrees(MAX_ANGLE), "deg", path, lineno)
        records.append((station, counter, x, y, az, lineno))
    if not records:
        raise DemonstrationError("no samples (only comments or blank lines)", path=path)
    return records, settings.get("length_unit"), settings.get("rate_hz")


def _settings(text: str, path: PathArg | None, line: int) -> dict[str, tuple[str, int]]:
    """The ``KEY=VALUE`` items of the settings line ``line``: key -> ``(value, line)``; an
    unknown, malformed or repeated key is an error naming the file and line."""
    valid = ("length_unit", "rate_hz")
    settings: dict[str, tuple[str, int]] = {}
    for item in text.split():
        if "=" not in item:
            raise DemonstrationError(f"malformed setting {quote(item)}: expected KEY=VALUE",
                                     path=path, line=line)
        key, value = item.split("=", 1)
        if key not in valid:
            raise DemonstrationError(f"unknown setting {quote(key)}; valid settings are "
                                     f"{choices_text(valid)}", path=path, line=line)
        if key in settings:
            raise DemonstrationError(f"setting {quote(key)} is given twice; give it once",
                                     path=path, line=line)
        settings[key] = (value, line)
    return settings


def _coordinate(value: float, what: str, path: PathArg | None, line: int) -> float:
    """``value`` (metres), checked to lie within +-MAX_COORDINATE."""
    if not abs(value) <= MAX_COORDINATE:
        raise DemonstrationError(f"{what} = {fmt(value)} m is out of range: must lie within "
                                 f"+-{fmt(MAX_COORDINATE)} m", path=path, line=line)
    return value


def _scale_and_rate(options: ReaderOptions, file_unit: tuple[str, int] | None,
                    file_rate: tuple[str, int] | None, path: PathArg | None
                    ) -> tuple[float, float]:
    """Metres per file length unit and the sample rate: the arguments, else the file's
    ``# polhemus-liberty:`` settings, else centimetres and 240 Hz."""
    if options.length_unit is not None:
        lscale = length_scale(options.length_unit, argument="length_unit")
    elif file_unit is not None:
        lscale = length_scale(file_unit[0], path=path, line=file_unit[1])
    else:
        lscale = LIBERTY_LENGTH_UNITS["cm"]
    if options.rate_hz is not None:
        rate = check_rate(options.rate_hz, argument="rate_hz")
    elif file_rate is not None:
        file_hz = parse_number(file_rate[0], "rate_hz", path=path, line=file_rate[1],
                               error=DemonstrationError)
        rate = check_rate(file_hz, path=path, line=file_rate[1])
    else:
        rate = DEFAULT_RATE_HZ
    return lscale, rate


def _station_order(records: list[_Record]) -> list[int]:
    """The station order: the first frame's (until a station repeats or the counter changes)."""
    order: list[int] = []
    for station, counter, *_rest in records:
        if station in order or (counter is not None and counter != records[0][1]):
            break
        order.append(station)
    return order


def _station_names(records: list[_Record], order: list[int],
                   checked_map: dict[int, str] | None, path: PathArg | None) -> dict[int, str]:
    """Station number -> object name: the given map (covering every station), else the default."""
    if checked_map is None:
        smap = {s: DEFAULT_STATION_MAP[s] for s in order if s in DEFAULT_STATION_MAP}
        unknown = [s for s in order if s not in DEFAULT_STATION_MAP]
        if unknown:
            line = next(r[5] for r in records if r[0] == unknown[0])
            raise DemonstrationError(
                f"unknown station {unknown[0]} (the default station map knows "
                f"{choices_text(str(k) for k in DEFAULT_STATION_MAP)}); pass station_map",
                path=path, line=line)
        return smap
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
    return smap


def _frame(records: list[_Record], pos: int, k: int, order: list[int], smap: dict[int, str],
           lscale: float, path: PathArg | None
           ) -> tuple[list[tuple[float, float, float]], list[int]]:
    """Frame ``k`` (its poses in metres and radians, and its lines) from ``records[pos:]``."""
    first_line = records[pos][5]
    counter0 = records[pos][1]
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
    return row, lns


def _frames(records: list[_Record], order: list[int], smap: dict[int, str], lscale: float,
            path: PathArg | None
            ) -> tuple[list[list[tuple[float, float, float]]], list[int], list[list[int]]]:
    """Every frame's poses, the frame counters (empty without them) and the frames' lines."""
    frames: list[list[tuple[float, float, float]]] = []
    counters: list[int] = []
    frame_lines: list[list[int]] = []
    pos = 0
    while pos < len(records):
        counter0 = records[pos][1]
        if counter0 is not None and counters and counter0 <= counters[-1]:
            raise DemonstrationError(
                f"frame counter {counter0} does not increase (previous frame {counters[-1]})",
                path=path, line=records[pos][5])
        row, lns = _frame(records, pos, len(frames), order, smap, lscale, path)
        pos += len(order)
        frames.append(row)
        frame_lines.append(lns)
        if counter0 is not None:
            counters.append(counter0)
    return frames, counters, frame_lines


def parse_liberty_fields(lines: list[str], source: str | None,
                         options: ReaderOptions) -> ParsedDemonstration:
    """Parse LIBERTY ASCII lines into their fields; ``source`` names them in errors.

    ``options.station_map``, ``options.length_unit``, ``options.rate_hz``,
    ``options.footprints`` and ``options.workspace`` are the keywords of
    :func:`alice_gym.core.polhemus.read_liberty`.
    """
    path = source
    lines = text_lines(lines)
    checked_map = check_station_map(options.station_map)
    fp_arg = check_footprints_arg(options.footprints)
    check_workspace_arg(options.workspace)
    records, file_unit, file_rate = _liberty_records(lines, path)
    lscale, rate = _scale_and_rate(options, file_unit, file_rate, path)
    order = _station_order(records)
    smap = _station_names(records, order, checked_map, path)
    frames, counters, frame_lines = _frames(records, order, smap, lscale, path)
    if len(frames) < 2:
        raise DemonstrationError(f"needs at least 2 frames, got {len(frames)}", path=path)
    if counters:
        times = (np.array(counters, dtype=np.float64) - counters[0]) / rate
    else:
        times = np.arange(len(frames), dtype=np.float64) / rate
    objects = tuple(smap[s] for s in order)
    fp_map = dict(check_names_known(fp_arg, objects, "footprints"))
    fps = np.array([fp_map.get(o, default_footprint(o)) for o in objects], dtype=np.float64)
    return ParsedDemonstration(objects, times, np.array(frames, dtype=np.float64), fps,
                               options.workspace or Workspace(),
                               None if path is None else str(path),
                               np.array(frame_lines, dtype=np.int64))
