"""Angle helpers: every angle inside alice-gym is in radians, wrapped to (-pi, pi]."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["wrap_angle", "angle_diff", "circular_mean"]


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles (radians) to the half-open interval (-pi, pi].

    ``-pi`` maps to ``+pi`` so that the representation is unique; values
    already inside the interval are returned unchanged, bit for bit.  Wrapping
    is exact to about ``|angle| * 2e-16`` rad, so the entry points (readers,
    :func:`alice_gym.core.types.check_poses_array`) accept only
    ``|angle| <= alice_gym.core.numeric.MAX_ANGLE`` (10^4 rad): 10^300 rad has no
    meaningful wrapped value.
    Works element-wise on arrays; returns a float64 array (0-d for scalars).
    """
    a = np.asarray(angle, dtype=np.float64)
    wrapped = np.mod(a + np.pi, 2.0 * np.pi) - np.pi  # in [-pi, pi)
    wrapped = np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)
    # angles already in range are returned bit-for-bit (the shift above can move
    # them by an ulp), so that wrapping is idempotent on stored data
    inside = (a > -np.pi) & (a <= np.pi)
    return np.asarray(np.where(inside, a, wrapped), dtype=np.float64)


def angle_diff(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Signed smallest difference ``a - b`` wrapped to (-pi, pi]."""
    return wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def circular_mean(angles: ArrayLike, weights: ArrayLike | None = None) -> float | None:
    """Weighted circular mean of angles, via ``atan2`` of the mean unit vector.

    Returns ``None`` when the weighted resultant vanishes (e.g. two opposite
    angles of equal weight), where no mean direction exists; callers decide
    the documented fallback.
    """
    a = np.asarray(angles, dtype=np.float64).ravel()
    w = np.ones_like(a) if weights is None else np.asarray(weights, dtype=np.float64).ravel()
    s = float(np.sum(w * np.sin(a)))
    c = float(np.sum(w * np.cos(a)))
    if np.hypot(s, c) <= 1e-12 * max(1.0, float(np.sum(np.abs(w)))):
        return None
    return float(wrap_angle(np.arctan2(s, c)))
