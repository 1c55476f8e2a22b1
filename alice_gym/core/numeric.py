"""Numbers in and out: one strict parser for every text field, valid ranges, compact messages.

Every number alice-gym reads from text (demonstration and start CSVs, Polhemus
LIBERTY captures, ``# workspace:`` / ``# footprints:`` comments and settings,
metric-spec weights and feature angles) goes through :func:`parse_number` or
:func:`parse_count`, so that a field means the same everywhere:

* a number is ASCII only: an optional sign, digits with an optional decimal
  point (``12``, ``1.5``, ``.5``, ``5.``), an optional exponent (``e-3``,
  ``E+07``).  No underscores (``1_0``), no non-ASCII digits (``٣``, ``²``),
  no spaces inside, no hexadecimal, and no ``inf`` / ``nan`` (no field of
  ours documents them);
* a count (a LIBERTY station or frame counter) is ASCII digits only, at most
  :data:`MAX_COUNT_DIGITS` of them.

Valid ranges (SI units), checked at every entry point (readers, start files,
:func:`alice_gym.core.types.check_poses_array`, :class:`~alice_gym.core.workspace.Workspace`):

* coordinates ``|x|, |y| <= MAX_COORDINATE`` (1 km, far beyond the largest table);
* angles ``|theta| <= MAX_ANGLE`` (10^4 rad, about 1,600 turns), so that wrapping
  to (-pi, pi] is exact to better than 10^-11 rad;
* times ``|t| <= MAX_TIME`` (10^9 s) with frame steps of at least
  ``MIN_TIME_STEP`` (1 microsecond, less 1 % for rounding), so that a time step is resolved to better
  than 1 part in 8 and sample rates up to 1 MHz are accepted.

Numbers in messages are printed with :func:`fmt`: integers exactly
(``4294967296``), other numbers by ``:.6g``, never with a fixed number of
decimals, so that ``1e308`` prints as ``1e+308``.
"""

from __future__ import annotations

import argparse
import math
import re
from os import PathLike
from typing import Any

import numpy as np

from alice_gym.core.errors import InputError

__all__ = [
    "parse_number",
    "parse_count",
    "parse_integer",
    "float_option",
    "int_option",
    "fmt",
    "quote",
    "pose_range_problem",
    "check_type",
    "MAX_COORDINATE",
    "MAX_ANGLE",
    "MAX_TIME",
    "MIN_TIME_STEP",
    "TIME_STEP_SLACK",
    "MAX_COUNT_DIGITS",
    "MAX_EXPOSURES",
    "MAX_SEQUENCE_LENGTH",
    "COUNT_LIMITS",
    "count_option",
]

#: Largest coordinate magnitude (m) accepted anywhere.
MAX_COORDINATE = 1e3
#: Largest angle magnitude (rad) accepted anywhere (wrapping stays exact to 1e-11 rad).
MAX_ANGLE = 1e4
#: Largest time stamp magnitude (s) of a demonstration.
MAX_TIME = 1e9
#: Smallest step (s) between consecutive frames of a demonstration (a 1 MHz rate).
MIN_TIME_STEP = 1e-6
#: Relative slack on MIN_TIME_STEP for rounding (``k * 1e-6`` steps are not all exactly 1e-6).
TIME_STEP_SLACK = 0.01
#: Most digits in a count field (a LIBERTY station number or frame counter).
MAX_COUNT_DIGITS = 15
#: Most exposures of an ALICE run (``--exposures``, ``LoopConfig.exposures``).
MAX_EXPOSURES = 100_000
#: Longest action sequence per sub-goal (``--max-steps``, ``max_steps_per_subgoal``,
#: a mechanism's ``max_steps``): far above every body's default, small enough that one
#: proposal stays a bounded piece of work.
MAX_SEQUENCE_LENGTH = 100_000
#: The documented upper bound of each count that :func:`alice_gym.core.validate.positive_int`
#: checks by name (its ``maximum`` when none is given).
COUNT_LIMITS: dict[str, int] = {
    "exposures": MAX_EXPOSURES,
    "max_steps_per_subgoal": MAX_SEQUENCE_LENGTH,
    "max_steps": MAX_SEQUENCE_LENGTH,
}

_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)
_COUNT = re.compile(r"[0-9]+", re.ASCII)
_INTEGER = re.compile(r"[+-]?[0-9]+", re.ASCII)
#: the whitespace ignored around a field: ASCII only (no-break and other Unicode spaces are not)
_SPACE = " \t\r\n\f\v"
#: Longest number text shown in a message.
_SHOW = 40

PathArg = str | PathLike[str]


def fmt(value: object, *, integer: bool = False) -> str:
    """Compact text of a number for messages: an integer exactly (``4294967296``), a float
    by ``:.6g`` (``1e+308``, ``0.123457``, ``nan``).

    ``integer`` prints an integral float below 10^15 exactly too (a bound such as
    ``1e9`` is ``1000000000``).  An integer of more than :data:`_SHOW`
    digits is ``an integer of N digits`` (Python refuses to print beyond 4300).
    """
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        return _int_text(int(value))
    if integer and isinstance(value, (float, np.floating)):
        number = float(value)
        if abs(number) < 1e15 and number.is_integer():
            return _int_text(int(number))
    try:
        return f"{float(value):.6g}"  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return f"{value!r:.{_SHOW}}"


def _int_text(value: int) -> str:
    """``value`` exactly, or ``an integer of N digits`` beyond :data:`_SHOW` digits."""
    if abs(value) < 10**_SHOW:
        return str(value)
    digits = int(abs(value).bit_length() * math.log10(2)) + 1  # within one of the true count
    return f"{'-' if value < 0 else ''}an integer of about {digits} digits"


def quote(text: str) -> str:
    """``text`` quoted for a message (``repr``), cut to a readable length."""
    s = text.strip()
    return repr(s) if len(s) <= _SHOW else repr(s[:_SHOW]) + "..."


def parse_number(
    text: str,
    what: str,
    *,
    path: PathArg | None = None,
    line: int | None = None,
    argument: str | None = None,
    error: type[InputError] = InputError,
) -> float:
    """A finite float from a text field, by the module's one grammar.

    Args:
        text: the field (surrounding whitespace is ignored).
        what: the field's name, for the message (e.g. ``"x"``, ``"weight"``).
        path, line, argument: where the field is, for the message.
        error: the :class:`~alice_gym.core.errors.InputError` subclass to raise.

    Raises:
        error: the text is not a plain ASCII decimal number, or its value
            overflows a float (e.g. ``1e999``).
    """
    s = text.strip(_SPACE) if isinstance(text, str) else None
    if s is not None and s.lower().lstrip("+-") in ("nan", "inf", "infinity"):
        raise error(f"{what}: expected a finite number, got {quote(s)}", path=path, line=line,
                    argument=argument)
    if s is None or _NUMBER.fullmatch(s) is None:
        shown = quote(text) if isinstance(text, str) else f"{text!r:.40}"
        raise error(f"{what}: expected a number, got {shown} (a plain ASCII decimal: "
                    "sign, digits, point, exponent)", path=path, line=line, argument=argument)
    value = float(s)
    if not math.isfinite(value):
        raise error(f"{what}: expected a finite number, got {quote(s)} (too large for a "
                    "float)", path=path, line=line, argument=argument)
    return value


def parse_count(
    text: str,
    what: str,
    *,
    path: PathArg | None = None,
    line: int | None = None,
    argument: str | None = None,
    error: type[InputError] = InputError,
) -> int:
    """A non-negative integer from a text field: ASCII digits only (``01`` is 1).

    Raises:
        error: anything but 1 to :data:`MAX_COUNT_DIGITS` ASCII digits.
    """
    s = text.strip(_SPACE)
    if _COUNT.fullmatch(s) is None or len(s) > MAX_COUNT_DIGITS:
        raise error(f"expected {what} (at most {MAX_COUNT_DIGITS} ASCII digits 0-9), got "
                    f"{quote(s)}", path=path, line=line, argument=argument)
    return int(s)


def parse_integer(
    text: str,
    what: str,
    *,
    path: PathArg | None = None,
    line: int | None = None,
    argument: str | None = None,
    error: type[InputError] = InputError,
    max_digits: int = MAX_COUNT_DIGITS,
) -> int:
    """An integer from a text field: an optional ASCII sign and 1 to ``max_digits``
    ASCII digits (no ``1_0``, no non-ASCII digits such as ``٣``, no ``1e3``).

    Raises:
        error: anything else.
    """
    s = text.strip(_SPACE) if isinstance(text, str) else ""
    if _INTEGER.fullmatch(s) is None or len(s.lstrip("+-")) > max_digits:
        shown = quote(text) if isinstance(text, str) else f"{text!r:.40}"
        raise error(f"{what}: expected an integer (an optional sign and at most "
                    f"{max_digits} ASCII digits 0-9), got {shown}", path=path, line=line,
                    argument=argument)
    return int(s)


def float_option(*, allow_inf: bool = False) -> Any:
    """An ``argparse`` ``type=`` for a number option, by :func:`parse_number`'s grammar.

    ``allow_inf`` also accepts ``inf`` (for an option that documents it, such as
    a threshold where ``inf`` means never).  A bad value is a usage error naming
    the option (``argparse.ArgumentTypeError``).
    """
    def convert(text: str) -> float:
        if allow_inf and text.strip(_SPACE).lower() in ("inf", "+inf", "infinity", "+infinity"):
            return math.inf
        try:
            return parse_number(text, "value")
        except InputError as exc:
            raise argparse.ArgumentTypeError(exc.reason.removeprefix("value: ")) from None

    convert.__name__ = "number"
    return convert


def int_option(text: str) -> int:
    """An ``argparse`` ``type=`` for an integer option, by :func:`parse_integer`'s grammar
    (up to 100 digits: the option's range check reports a large value)."""
    try:  # the option's own range check names it (and the range) for a long number
        return parse_integer(text, "value", max_digits=100)
    except InputError as exc:
        raise argparse.ArgumentTypeError(exc.reason.removeprefix("value: ")) from None


def count_option(maximum: int, minimum: int = 1) -> Any:
    """An ``argparse`` ``type=`` for a count option with documented bounds: an integer (by
    :func:`int_option`) in ``[minimum, maximum]``, else a usage error naming the option
    and the range (``--max-steps: must be an integer in [1, 100000], got 100000000``)."""
    def convert(text: str) -> int:
        value = int_option(text)
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(f"must be an integer in [{minimum}, {maximum}], "
                                             f"got {fmt(value)}")
        return value

    convert.__name__ = "integer"
    return convert


def check_type(value: Any, types: type | tuple[type, ...], argument: str, expected: str,
               error: type[InputError] = InputError) -> None:
    """Raise ``error`` naming ``argument`` unless ``value`` is an instance of ``types``.

    ``bool`` never passes for a numeric type (``True`` is not a number of metres).
    """
    wanted = types if isinstance(types, tuple) else (types,)
    numeric = int in wanted or float in wanted
    if not isinstance(value, types) or (numeric and isinstance(value, bool)):
        raise error(f"expected {expected}, got {type(value).__name__} {value!r:.60}",
                    argument=argument)


def pose_range_problem(poses: Any) -> str | None:
    """Describe the first out-of-range value of a finite ``(..., 3)`` pose array, or None.

    Coordinates must satisfy ``|x|, |y| <= MAX_COORDINATE`` metres and angles
    ``|theta| <= MAX_ANGLE`` radians (module docstring).
    """
    arr = np.asarray(poses, dtype=np.float64)
    if arr.size == 0:
        return None
    xy = np.abs(arr[..., :2])
    th = np.abs(arr[..., 2])
    if np.any(xy > MAX_COORDINATE):
        idx = np.unravel_index(int(np.argmax(xy > MAX_COORDINATE)), xy.shape)
        axis = "xy"[idx[-1]]
        where = f" at index {tuple(int(i) for i in idx[:-1])}" if len(idx) > 1 else ""
        return (f"{axis} = {fmt(arr[idx])} m{where} is out of range: coordinates must lie "
                f"within +-{fmt(MAX_COORDINATE)} m")
    if np.any(th > MAX_ANGLE):
        idx = np.unravel_index(int(np.argmax(th > MAX_ANGLE)), th.shape)
        where = f" at index {tuple(int(i) for i in idx)}" if idx else ""
        return (f"theta = {fmt(arr[..., 2][idx])} rad{where} is out of range: angles must lie "
                f"within +-{fmt(MAX_ANGLE)} rad (so that wrapping them is exact)")
    return None
