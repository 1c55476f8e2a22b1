"""The robots' top-down image, drawn with numpy (see :mod:`alice_gym.bodies.render`).

A cached background (grey surround, table, dark edge), and each robot a
filled square of its colour with a white stripe from its centre to its front
edge.  Only the current poses are drawn (no trails), so the image is a
function of the state.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.bodies.render import _EDGE, _STRIPE, _SURROUND, _TABLE, TopDownRenderer
from alice_gym.bodies.robots.embodiment import _PALETTE, ROBOT_COLOURS

__all__ = ["RobotsTopDown"]


class RobotsTopDown(TopDownRenderer):
    """numpy drawing of the robots: a cached background, a square and a heading stripe each.

    Args:
        embodiment: a :class:`~alice_gym.bodies.robots.embodiment.RobotsEmbodiment`
            (its ``objects``, ``workspace`` and ``robot_size`` are read).
        pixel_size: ``(height, width)``.
    """

    def __init__(self, embodiment: Any, pixel_size: tuple[int, int]) -> None:
        super().__init__(embodiment.workspace, pixel_size)
        self.embodiment = embodiment
        self.colours = np.array(
            [ROBOT_COLOURS.get(o, _PALETTE[i % len(_PALETTE)])
             for i, o in enumerate(embodiment.objects)], dtype=np.uint8)
        h, w = self.height, self.width
        # world coordinates of every pixel centre
        self._xs = self.centre[0] + (np.arange(w) + 0.5 - 0.5 * w) * self.scale
        self._ys = self.centre[1] - (np.arange(h) + 0.5 - 0.5 * h) * self.scale
        bg = np.empty((h, w, 3), dtype=np.uint8)
        bg[:] = _SURROUND
        tw, th = float(self.workspace.width), float(self.workspace.height)
        edge = max(self.scale, 0.004)  # the table's dark edge: at least one pixel
        inx = (self._xs >= -edge) & (self._xs <= tw + edge)
        iny = (self._ys >= -edge) & (self._ys <= th + edge)
        bg[np.ix_(iny, inx)] = _EDGE
        inx = (self._xs >= 0) & (self._xs <= tw)
        iny = (self._ys >= 0) & (self._ys <= th)
        bg[np.ix_(iny, inx)] = _TABLE
        self._background = bg

    def render(self, poses: NDArray[np.float64]) -> NDArray[np.uint8]:
        """The background with every robot drawn at ``poses`` (non-finite poses are skipped)."""
        img = self._background.copy()
        half = 0.5 * float(self.embodiment.robot_size)
        reach = half * 1.4143  # the square's circumradius
        stripe = max(0.2 * half, 0.6 * self.scale)
        xs, ys, s = self._xs, self._ys, self.scale
        w, h = self.width, self.height
        x0, y_top = xs[0], ys[0]
        for i, (x, y, theta) in enumerate(np.asarray(poses, dtype=np.float64).tolist()):
            if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(theta)):
                continue
            c0 = max(0, int((x - reach - x0) / s))
            c1 = min(w, int((x + reach - x0) / s) + 2)
            r0 = max(0, int((y_top - (y + reach)) / s))
            r1 = min(h, int((y_top - (y - reach)) / s) + 2)
            if c0 >= c1 or r0 >= r1:
                continue
            dx = xs[c0:c1][None, :] - x
            dy = ys[r0:r1][:, None] - y
            cos, sin = np.cos(theta), np.sin(theta)
            u = dx * cos + dy * sin  # along the heading
            v = dy * cos - dx * sin  # to the left
            body = (np.abs(u) <= half) & (np.abs(v) <= half)
            patch = img[r0:r1, c0:c1]
            patch[body] = self.colours[i]
            patch[body & (u >= 0) & (np.abs(v) <= stripe)] = _STRIPE
        return img
