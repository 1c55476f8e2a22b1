"""Argument checks shared by the ALICE layer's modules."""

from __future__ import annotations

from typing import Any

import numpy as np

from alice_gym.core.errors import ConfigurationError


def positive_int(value: Any, name: str, minimum: int = 1) -> int:
    """``value`` as an ``int`` if it is an integer (not a bool) ``>= minimum``.

    Raises:
        ConfigurationError: naming ``name``, otherwise.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigurationError(f"must be an integer >= {minimum}, got {value!r}", argument=name)
    return int(value)
