"""Shared helpers of the environment tests."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import pytest


@pytest.fixture
def sb3_check() -> Callable[[Any], None]:
    """SB3's ``check_env(env, warn=True)``, failing on any warning SB3 itself raises.

    Gymnasium's own warnings (raised from gymnasium's files) are not SB3's and
    do not count. The project accepts no SB3 warning: the actions are symmetric
    ``[-1, 1]`` boxes, the state observations float32, the images 8-bit in
    ``[0, 255]`` and every Dict flat.
    """
    checker = pytest.importorskip("stable_baselines3.common.env_checker")

    def check(env: Any) -> None:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            checker.check_env(env, warn=True)
        unexpected = [str(w.message) for w in caught if "stable_baselines3" in (w.filename or "")]
        assert not unexpected, unexpected

    return check
