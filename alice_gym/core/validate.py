"""The argument validators shared by every layer: choices, ranges, flags and option groups.

Each check returns the value (converted where said) or raises the error class it is
given (:class:`~alice_gym.core.errors.ConfigurationError` by default) naming the argument.
:func:`resolve_options` turns the keywords of a public function into its options object.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

import numpy as np

from alice_gym.core.errors import ConfigurationError, InputError, choices_text
from alice_gym.core.numeric import COUNT_LIMITS, fmt

__all__ = [
    "resolve_options",
    "check_range",
    "check_flag",
    "check_choice",
    "check_number",
    "positive_int",
    "check_int",
    "check_int_bounds",
    "check_finite",
    "check_positive",
    "check_fraction",
    "check_true_false",
    "check_in_range",
    "check_one_of",
    "options_from_mapping",
]

_Options = TypeVar("_Options")


def _shown(value: Any) -> str:
    """``value`` for a message: an integer exactly (:func:`~alice_gym.core.numeric.fmt`, even
    one too long for ``repr``), a float by its shortest exact ``repr``, anything else by a
    cut ``repr``."""
    if isinstance(value, (bool, np.bool_)):
        return repr(bool(value))
    if isinstance(value, (int, np.integer)):
        return fmt(value)
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return f"{value!r:.60}"


def resolve_options(function: str, cls: type[_Options], options: _Options | None,
                    overrides: Mapping[str, Any]) -> _Options:
    """The options of ``function``: ``options`` (default ``cls()``) with ``overrides`` applied.

    ``cls`` is a dataclass; a keyword that is not one of its fields raises the
    :class:`TypeError` Python raises for an unexpected keyword argument.
    """
    fields = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for name in overrides:
        if name not in fields:
            raise TypeError(f"{function}() got an unexpected keyword argument {name!r}")
    if options is None:
        return cls(**overrides)
    if not isinstance(options, cls):
        raise TypeError(f"{function}() options must be a {cls.__name__} or None, got "
                        f"{type(options).__name__}")
    return dataclasses.replace(options, **overrides) if overrides else options  # type: ignore[type-var]


# --------------------------------------------------------------------------- numbers


def check_range(value: Any, argument: str, low: float, high: float, *, integer: bool = False,
                unit: str = "", low_open: bool = False) -> Any:
    """A constructor number checked against its documented range ``[low, high]``.

    Args:
        value: the argument's value; ``bool`` is never a number here.
        argument: its name, for the message.
        low, high: the valid range (``(low, high]`` with ``low_open``).
        integer: require an ``int`` (or numpy integer) instead of a real number.
        unit: the unit, for the message (``"m"``, ``"s"``).

    Returns:
        ``int(value)`` or ``float(value)``.

    Raises:
        ConfigurationError: wrong type, not finite or out of range; the message
            names the argument, the expected type and the range.
    """
    kind = "an integer" if integer else "a number"
    types: tuple[type, ...] = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    opening = "(" if low_open else "["
    where = (f"{kind} in {opening}{fmt(low, integer=True)}, {fmt(high, integer=True)}]"
             + (f" {unit}" if unit else ""))
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, types):
        raise ConfigurationError(f"must be {where}, got {type(value).__name__} {value!r:.40}",
                                 argument=argument)
    raw: Any = value  # a real number now (isinstance narrowed it to object)
    try:
        number = int(raw) if integer else float(raw)
    except OverflowError:  # an int beyond any float
        number = math.inf if raw > 0 else -math.inf
    if integer or math.isfinite(number):
        inside = (low < number if low_open else low <= number) and number <= high
    else:
        inside = False
    if not inside:
        raise ConfigurationError(f"must be {where}, got {_shown(value)}", argument=argument)
    return number


def check_number(value: object, argument: str, low: float, high: float,
                 open_low: bool = True) -> float:
    """``value`` as a float in ``(low, high)`` (``[low, high)`` without ``open_low``).

    Raises:
        InputError: naming ``argument``: not a number (a bool is not one) or out of range.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"must be a number, got {value!r:.40}", argument=argument)
    v = float(value)
    ok = math.isfinite(v) and (v > low if open_low else v >= low) and v < high
    if not ok:
        raise InputError(f"must be in ({fmt(low)}, {fmt(high)}), got {_shown(value)}",
                         argument=argument)
    return v


def positive_int(value: Any, name: str, minimum: int = 1, maximum: int | None = None) -> int:
    """``value`` as an ``int`` if it is an integer (not a bool) in ``[minimum, maximum]``.

    ``maximum`` defaults to the documented bound of the count ``name``
    (:data:`alice_gym.core.numeric.COUNT_LIMITS`: ``exposures``,
    ``max_steps_per_subgoal``, ``max_steps``), else none.

    Raises:
        ConfigurationError: naming ``name``, otherwise.
    """
    high = COUNT_LIMITS.get(name) if maximum is None else maximum
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        bound = f">= {minimum}" if high is None else f"in [{minimum}, {high}]"
        raise ConfigurationError(f"must be an integer {bound}, got {_shown(value)}",
                                 argument=name)
    if high is not None and value > high:
        raise ConfigurationError(f"must be an integer in [{minimum}, {high}], got "
                                 f"{_shown(value)}", argument=name)
    return int(value)


def check_int(value: Any, flag: str, low: int, high: int | None = None) -> int:
    """``value`` as an integer in ``[low, high]``, else a ConfigurationError naming ``flag``."""
    ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok or value < low or (high is not None and value > high):
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ConfigurationError(f"must be an integer {bound}, got {_shown(value)}",
                                 argument=flag)
    return int(value)


def check_int_bounds(value: Any, name: str, *, minimum: int | None = None,
                     maximum: int | None = None) -> int:
    """``value`` as an ``int`` within the bounds given, else a ConfigurationError naming it
    (one message for the type, one for each bound)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigurationError(f"must be an integer, got {_shown(value)}", argument=name)
    if minimum is not None and value < minimum:
        raise ConfigurationError(f"must be >= {minimum}, got {_shown(value)}", argument=name)
    if maximum is not None and value > maximum:
        raise ConfigurationError(f"must be <= {maximum}, got {_shown(value)}", argument=name)
    return int(value)


def check_finite(value: Any, name: str) -> float:
    """``float(value)`` if it is a finite number, else a ConfigurationError naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigurationError(f"must be a number, got {_shown(value)}", argument=name) from exc
    if not math.isfinite(v):
        raise ConfigurationError(f"must be finite, got {v}", argument=name)
    return v


def check_positive(value: Any, name: str) -> float:
    """``float(value)`` if it is a finite number ``> 0`` (not a bool), else a
    ConfigurationError naming ``name``."""
    if isinstance(value, bool):
        raise ConfigurationError(f"must be a number, got {value!r}", argument=name)
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigurationError(f"must be a number, got {_shown(value)}", argument=name) from exc
    if not math.isfinite(v) or v <= 0:
        raise ConfigurationError(f"must be finite and > 0, got {_shown(value)}", argument=name)
    return v


def check_fraction(value: Any, argument: str, hi: float = math.inf) -> None:
    """Raise a ConfigurationError naming ``argument`` unless ``value`` is a number
    (not a bool) in ``[0, hi]``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            0.0 <= float(value) <= hi):
        raise ConfigurationError(f"must be a number in [0, {fmt(hi)}], got {_shown(value)}",
                                 argument=argument)


# --------------------------------------------------------------------------- flags and choices


def check_flag(value: Any, argument: str, *, error: type[InputError] = ConfigurationError,
               show_type: bool = True) -> bool:
    """``value`` as a bool; anything but ``True``/``False`` (or numpy bools) raises ``error``
    naming ``argument`` (the message shows the value's type unless ``show_type`` is False)."""
    if not isinstance(value, (bool, np.bool_)):
        shown = f"{type(value).__name__} {value!r:.40}" if show_type else f"{value!r:.40}"
        raise error(f"must be True or False, got {shown}", argument=argument)
    return bool(value)


def check_choice(value: object, choices: Iterable[str], argument: str, what: str) -> str:
    """``value`` if it is one of ``choices``, else a ConfigurationError naming ``argument``:
    ``unknown WHAT 'value'; valid: ...``."""
    valid = tuple(choices)
    if not isinstance(value, str) or value not in valid:
        raise ConfigurationError(f"unknown {what} {value!r:.40}; valid: {choices_text(valid)}",
                                 argument=argument)
    return value


# --------------------------------------------------------------------------- plain ValueErrors
# (the checks of option tables whose messages name the option in the text)


def check_true_false(name: str, value: Any) -> bool:
    """``value`` as a bool, else ``ValueError("NAME must be true or false, ...")``."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return bool(value)


def check_in_range(name: str, value: Any, low: float, high: float | None = None,
                   what: str | None = None) -> float:
    """``value`` as a float ``>= low`` (and ``<= high``), else a ValueError naming ``name``
    (``what`` replaces the range in the message)."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    ok = ok and math.isfinite(float(value)) and float(value) >= low
    ok = ok and (high is None or float(value) <= high)
    if not ok:
        rng = f"in [{fmt(low)}, {fmt(high)}]" if high is not None else f">= {fmt(low)}"
        raise ValueError(f"{name} must be {what or rng}, got {_shown(value)}")
    return float(value)


def check_one_of(name: str, value: Any, valid: tuple[str, ...]) -> str:
    """``value`` if it is in ``valid``, else a ValueError naming ``name`` and the choices."""
    if value not in valid:
        raise ValueError(f"{name} must be one of {', '.join(valid)}, got {value!r}")
    return str(value)


def options_from_mapping(cls: type[_Options], kwargs: Mapping[str, Any] | None, what: str) -> _Options:
    """The dataclass ``cls`` built from ``kwargs``; a key that is not one of its fields is
    ``ValueError("unknown WHAT option(s) 'key'; valid: ...")``."""
    valid = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(str(k) for k in set(kwargs or {}) - set(valid))
    if unknown:
        raise ValueError(f"unknown {what} option(s) {', '.join(map(repr, unknown))}; "
                         f"valid: {', '.join(valid)}")
    return cls(**dict(kwargs or {}))
