"""The shared pieces of the demonstration readers: files, lines, numbers, units and comments.

Nothing here builds a :class:`~alice_gym.core.demonstration.Demonstration`: the readers
(:mod:`alice_gym.core.readers.csv`, :mod:`alice_gym.core.readers.liberty`) return the parsed
fields as a :class:`ParsedDemonstration`, and :mod:`alice_gym.core.demonstration` builds the
demonstration from them.  Every malformed input raises
:class:`~alice_gym.core.errors.DemonstrationError` naming the file and the 1-based line.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.core.errors import DemonstrationError, WorkspaceError, choices_text
from alice_gym.core.numeric import MAX_ANGLE, MAX_COORDINATE, fmt, parse_number, quote
from alice_gym.core.workspace import MAX_TABLE_SIZE, Workspace, check_table_size

#: Length units accepted in ``# units:`` comments and ``units=`` arguments (metres per unit).
LENGTH_UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: Angle units accepted in ``# units:`` comments and ``units=`` arguments (radians per unit).
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": math.pi / 180.0}
CSV_HEADER = ("time", "object", "x", "y", "theta")
START_HEADER = ("object", "x", "y", "theta")
COMMENT_KEYS = ("units", "footprints", "workspace")
#: The most bytes read from one demonstration or start file (or stream).
MAX_FILE_BYTES = 256 * 1024 * 1024

PathArg = str | PathLike[str]


@dataclass(frozen=True)
class ReaderOptions:
    """The keywords of the readers, given once (``None``: the file's setting or the default).

    ``units`` applies to demonstration CSV files; ``station_map``, ``length_unit`` and
    ``rate_hz`` to Polhemus LIBERTY files; ``footprints`` and ``workspace`` to both.
    """

    units: str | None = None
    station_map: Mapping[int, str] | None = None
    length_unit: str | None = None
    rate_hz: float | None = None
    footprints: Mapping[str, tuple[float, float]] | None = None
    workspace: Workspace | None = None


@dataclass(frozen=True)
class ParsedDemonstration:
    """The fields a reader parsed, before they are validated as a demonstration.

    ``lines[k, i]`` is the 1-based file line of object ``i`` in frame ``k``, so that a
    validation error about one frame can name its line.
    """

    objects: tuple[str, ...]
    times: NDArray[np.float64]
    poses: NDArray[np.float64]
    footprints: NDArray[np.float64]
    workspace: Workspace
    source: str | None
    lines: NDArray[np.int64]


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


def num(text: str, what: str, path: PathArg | None, line: int | None) -> float:
    """A finite float from a text field (:func:`~alice_gym.core.numeric.parse_number`), or a
    DemonstrationError naming file and line."""
    return parse_number(text, what, path=path, line=line, error=DemonstrationError)


def ranged(text: str, what: str, scale: float, limit: float, unit: str,
            path: PathArg | None, line: int | None) -> float:
    """``num(text) * scale``, checked to lie within ``+-limit`` (SI ``unit``)."""
    value = num(text, what, path, line) * scale
    if not abs(value) <= limit:
        raise DemonstrationError(
            f"{what} = {fmt(value)} {unit} is out of range: must lie within "
            f"+-{fmt(limit)} {unit}", path=path, line=line)
    return value


def pose_fields(fields: Sequence[str], lscale: float, ascale: float, path: PathArg | None,
                 line: int) -> tuple[float, float, float]:
    """``(x, y, theta)`` in metres and radians from three text fields, range-checked."""
    return (ranged(fields[0], "x", lscale, MAX_COORDINATE, "m", path, line),
            ranged(fields[1], "y", lscale, MAX_COORDINATE, "m", path, line),
            ranged(fields[2], "theta", ascale, MAX_ANGLE, "rad", path, line))


def parse_size(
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
    a = num(parts[0], f"malformed {what} {shown}", path, line)
    b = num(parts[1], f"malformed {what} {shown}", path, line)
    if a <= 0 or b <= 0:
        raise DemonstrationError(f"{what} {shown} must be positive", path=path, line=line)
    if a > MAX_TABLE_SIZE or b > MAX_TABLE_SIZE:
        raise DemonstrationError(f"{what} {shown} is out of range: each size must be at most "
                                 f"{fmt(MAX_TABLE_SIZE)} m", path=path, line=line)
    return a, b


def parse_footprints(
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
        out[name] = parse_size(size, f"footprint of {quote(name)}", path, line)
    return out


def check_path(path: object) -> None:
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


def read_lines(path: PathArg) -> list[str]:
    """The file's lines, read once (pipes work) and at most :data:`MAX_FILE_BYTES` of it.

    Raises:
        DemonstrationError: a missing, unreadable, over-long, binary (NUL bytes),
            non-UTF-8 or empty file, naming it.
    """
    check_path(path)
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


def sniff(lines: Sequence[str], path: PathArg) -> str:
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


class Comments:
    """The ``# key: value`` comments before a CSV header."""

    def __init__(self) -> None:
        self.values: dict[str, tuple[str, int]] = {}


def comment_line(line: str, lineno: int, comments: Comments, path: PathArg | None,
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
    if key_norm in COMMENT_KEYS:
        raise DemonstrationError(f"'# {key_norm}:' is not allowed in this file; allowed keys "
                                 f"are {choices_text(allowed)}", path=path, line=lineno)
    close = difflib.get_close_matches(key_norm, COMMENT_KEYS, n=1, cutoff=0.75)
    if close and " " not in key_norm.strip():
        raise DemonstrationError(f"unknown comment key {quote(key)}; did you mean "
                                 f"'# {close[0]}:'?", path=path, line=lineno)


def split_header(lines: list[str], path: PathArg | None, expected: tuple[str, ...],
                  allowed: Sequence[str]) -> tuple[Comments, int]:
    """Parse leading comments and the header; returns the comments and the header's index."""
    comments = Comments()
    for idx, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            comment_line(s, idx + 1, comments, path, allowed)
            continue
        fields = tuple(f.strip() for f in s.split(","))
        if fields != expected:
            raise DemonstrationError(
                f"wrong header {quote(s)}: expected exactly {','.join(expected)!r}",
                path=path, line=idx + 1)
        return comments, idx
    raise DemonstrationError(f"no header line: expected {','.join(expected)!r}", path=path)


def text_lines(text: object) -> list[str]:
    """The lines of ``text`` (a string or a sequence of strings)."""
    if isinstance(text, str):
        return text.splitlines()
    if isinstance(text, Sequence) and all(isinstance(line, str) for line in text):
        return list(text)
    raise DemonstrationError(f"expected the file's text or a list of its lines, got "
                             f"{type(text).__name__}", argument="text")


def parse_workspace(value: str, path: PathArg | None, line: int) -> Workspace:
    """The ``# workspace: WIDTHxHEIGHT`` comment as a :class:`Workspace`, range-checked."""
    parts = value.strip().lower().split("x")
    if len(parts) != 2:
        raise DemonstrationError(
            f"malformed workspace {quote(value)}: expected WIDTHxHEIGHT in metres, e.g. 0.5x0.5",
            path=path, line=line)
    sizes = [num(part, f"malformed workspace {quote(value)}", path, line) for part in parts]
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


def unit_scales(units: str | None, comments: Any, path: PathArg | None) -> tuple[float, float]:
    """Length and angle scales to SI: the ``units=`` argument, else the ``# units:`` line."""
    if units is not None:
        lscale, ascale, _ = parse_units(units, argument="units")
    elif "units" in comments.values:
        value, ln = comments.values["units"]
        lscale, ascale, _ = parse_units(value, path=path, line=ln)
    else:
        lscale, ascale = 1.0, 1.0
    return lscale, ascale


def data_rows(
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
