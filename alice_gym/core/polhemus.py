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
* lines starting with ``#`` and blank lines are ignored, but for the one
  optional ``# polhemus-liberty:`` settings line (a second one, or a setting
  given twice, is an error naming the file and line);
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

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from alice_gym.core.demonstration import (
    Demonstration,
    build_demonstration,
    check_decimals,
    check_demonstration_arg,
)
from alice_gym.core.errors import DemonstrationError, choices_text
from alice_gym.core.io import atomic_write_text
from alice_gym.core.numeric import MAX_COORDINATE, fmt
from alice_gym.core.readers.liberty import (
    DEFAULT_RATE_HZ,
    DEFAULT_STATION_MAP,
    LIBERTY_LENGTH_UNITS,
    MAGIC,
    MAX_RATE_HZ,
    MIN_RATE_HZ,
    check_rate,
    check_station_map,
    length_scale,
    parse_liberty_fields,
)
from alice_gym.core.readers.text import PathArg, ReaderOptions, read_lines
from alice_gym.core.workspace import Workspace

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
    options = ReaderOptions(station_map=station_map, length_unit=length_unit, rate_hz=rate_hz,
                            footprints=footprints, workspace=workspace)
    return build_demonstration(parse_liberty_fields(lines, source, options))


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
    options = ReaderOptions(station_map=station_map, length_unit=length_unit, rate_hz=rate_hz,
                            footprints=footprints, workspace=workspace)
    return build_demonstration(parse_liberty_fields(read_lines(path), str(path), options))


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
    scale = length_scale(length_unit, argument="length_unit")
    rate = check_rate(rate_hz, argument="rate_hz")
    if isinstance(z, bool) or not isinstance(z, (int, float)) or not abs(z) <= MAX_COORDINATE:
        raise DemonstrationError(f"must be a height in metres within +-{fmt(MAX_COORDINATE)} m, "
                                 f"got {z!r:.40}", argument="z")
    smap = dict(DEFAULT_STATION_MAP) if station_map is None else check_station_map(station_map)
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
    out = [f"# {MAGIC} length_unit={length_unit} rate_hz={rate!r}"]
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
