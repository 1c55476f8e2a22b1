"""The argument validators shared by every layer: choices, ranges, flags and option groups.

Each check returns the value (converted where said) or raises the error class it is
given (:class:`~alice_gym.core.errors.ConfigurationError` by default) naming the argument.
:func:`resolve_options` turns the keywords of a public function into its options object.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

__all__ = ["resolve_options"]

_Options = TypeVar("_Options")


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
