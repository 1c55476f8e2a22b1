"""Pixel observations: a top-down RGB image of the table, beside or instead of the state.

Both environments take ``obs_mode`` and ``pixel_size``:

=================  ==========================================================
``obs_mode``       observation Dict (``achieved_goal`` and ``desired_goal`` are
                   always the state goal vectors, so HER relabels them as before)
=================  ==========================================================
``"state"``        ``observation``: the state vector (the default; nothing is
                   rendered and no renderer is created)
``"pixels"``       ``observation``: ``(H, W, 3)`` uint8 image, ``Box(0, 255)``
``"state+pixels"`` ``observation``: the state vector; ``pixels``: the image
=================  ==========================================================

``pixel_size`` is ``(height, width)`` in pixels (or one integer for a square
image), each an integer in ``[MIN_PIXELS, MAX_PIXELS]`` = ``[16, 1024]``;
default ``(96, 96)``.  SB3's default ``CnnPolicy`` / ``MultiInputPolicy``
extractor (NatureCNN) needs at least 36 x 36.

The image is an orthographic top-down view of the table, ``x`` to the right
and ``y`` up, the table centred with the same metres per pixel in both
directions and a 2 cm margin, so that a pixel's position is a fixed linear
function of table coordinates (:meth:`TopDownRenderer.pixel_of`).  Each body's
renderer lives beside its embodiment and its environment class names it
(``renderer_class``): :class:`~alice_gym.bodies.robots.render.RobotsTopDown` draws
the robots with numpy, :class:`~alice_gym.bodies.manipulator.render.MujocoTopDown`
renders the arm and blocks with MuJoCo.

Renderers are created at the first pixel observation and freed by
``env.close()`` (a later observation creates a new one).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.validate import check_range
from alice_gym.core.workspace import Workspace

__all__ = [
    "OBS_MODES",
    "DEFAULT_PIXEL_SIZE",
    "MIN_PIXELS",
    "MAX_PIXELS",
    "check_obs_mode",
    "check_pixel_size",
    "image_space",
    "observation_space",
    "TopDownRenderer",
    "PixelObserver",
]

#: Valid ``obs_mode`` arguments.
OBS_MODES = ("state", "pixels", "state+pixels")
#: Default ``pixel_size`` (height, width).
DEFAULT_PIXEL_SIZE = (96, 96)
#: Valid range of each side of ``pixel_size``.
MIN_PIXELS, MAX_PIXELS = 16, 1024
#: Table margin around the workspace in the image (m).
MARGIN = 0.02
#: colours of the drawn scene (RGB): the surround, the table, its edge, a heading stripe
_SURROUND = (70, 70, 70)
_TABLE = (236, 236, 230)
_EDGE = (40, 40, 40)
_STRIPE = (255, 255, 255)


def check_obs_mode(obs_mode: Any) -> str:
    """``obs_mode`` checked against :data:`OBS_MODES` (a ConfigurationError names the choices)."""
    if not isinstance(obs_mode, str) or obs_mode not in OBS_MODES:
        raise ConfigurationError(
            f"unknown obs_mode {obs_mode!r:.60}; valid: {choices_text(OBS_MODES)}",
            argument="obs_mode",
        )
    return obs_mode


def check_pixel_size(pixel_size: Any) -> tuple[int, int]:
    """``pixel_size`` as ``(height, width)``: one integer (square) or two, each in
    ``[MIN_PIXELS, MAX_PIXELS]``; anything else is a ConfigurationError naming it."""
    if isinstance(pixel_size, (int, np.integer)) and not isinstance(pixel_size, (bool, np.bool_)):
        side = check_range(pixel_size, "pixel_size", MIN_PIXELS, MAX_PIXELS, integer=True,
                           unit="pixels")
        return int(side), int(side)
    if isinstance(pixel_size, (str, bytes)) or not isinstance(pixel_size, (tuple, list)) \
            or len(pixel_size) != 2:
        raise ConfigurationError(
            f"must be (height, width), two integers in [{MIN_PIXELS}, {MAX_PIXELS}] (or one "
            f"integer for a square image), got {pixel_size!r:.60}",
            argument="pixel_size",
        )
    h = check_range(pixel_size[0], "pixel_size", MIN_PIXELS, MAX_PIXELS, integer=True,
                    unit="pixels (height)")
    w = check_range(pixel_size[1], "pixel_size", MIN_PIXELS, MAX_PIXELS, integer=True,
                    unit="pixels (width)")
    return int(h), int(w)


def image_space(pixel_size: tuple[int, int]) -> spaces.Box:
    """``Box(0, 255, (H, W, 3), uint8)``: what SB3 recognises as a channel-last image."""
    h, w = pixel_size
    return spaces.Box(low=0, high=255, shape=(h, w, 3), dtype=np.uint8)


def observation_space(state_space: spaces.Dict, obs_mode: str,
                      pixel_size: tuple[int, int]) -> spaces.Dict:
    """The environment's observation Dict for ``obs_mode``, flat (no nested Dict, as SB3 needs).

    ``state_space`` is the state-mode Dict (``observation``, ``achieved_goal``,
    ``desired_goal``); the goals are kept in every mode.
    """
    check_obs_mode(obs_mode)
    if obs_mode == "state":
        return state_space
    parts = dict(state_space.spaces)
    if obs_mode == "pixels":
        parts["observation"] = image_space(pixel_size)
    else:
        parts["pixels"] = image_space(pixel_size)
    return spaces.Dict(parts)


class TopDownRenderer(ABC):
    """A top-down RGB view of one embodiment's table, ``(H, W, 3)`` uint8.

    Args:
        workspace: the table; the image shows it centred with a :data:`MARGIN`.
        pixel_size: ``(height, width)``.
    """

    def __init__(self, workspace: Workspace, pixel_size: tuple[int, int]) -> None:
        self.height, self.width = pixel_size
        tw, th = float(workspace.width), float(workspace.height)
        #: metres per pixel, the same in x and y
        self.scale = max((tw + 2 * MARGIN) / self.width, (th + 2 * MARGIN) / self.height)
        #: the table centre (m), which is the image centre
        self.centre = (0.5 * tw, 0.5 * th)
        self.workspace = workspace

    def pixel_of(self, x: float, y: float) -> tuple[float, float]:
        """``(row, column)`` (fractional, pixel centres at integers) of table point ``(x, y)``."""
        col = (x - self.centre[0]) / self.scale + 0.5 * self.width - 0.5
        row = 0.5 * self.height - 0.5 - (y - self.centre[1]) / self.scale
        return row, col

    @abstractmethod
    def render(self, poses: NDArray[np.float64]) -> NDArray[np.uint8]:
        """A new ``(H, W, 3)`` uint8 image of the current scene (``poses``: ``(N, 3)`` objects)."""

    def close(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Free the renderer's resources."""


class PixelObserver:
    """Adds the image to a state observation for ``obs_mode`` ``"pixels"`` or ``"state+pixels"``.

    The renderer is made at the first :meth:`assemble` and freed by :meth:`close`.

    Args:
        embodiment: the environment's embodiment.
        obs_mode: ``"pixels"`` or ``"state+pixels"``.
        pixel_size: ``(height, width)``.
        renderer_class: the body's renderer, made as ``renderer_class(embodiment, pixel_size)``.
    """

    def __init__(self, embodiment: Any, obs_mode: str, pixel_size: tuple[int, int],
                 renderer_class: Callable[[Any, tuple[int, int]], TopDownRenderer]) -> None:
        if check_obs_mode(obs_mode) == "state":
            raise ConfigurationError("state mode renders nothing: use no PixelObserver",
                                     argument="obs_mode")
        self.embodiment = embodiment
        self.key = "observation" if obs_mode == "pixels" else "pixels"
        self.pixel_size = pixel_size
        self.renderer_class = renderer_class
        self.renderer: TopDownRenderer | None = None

    def frame(self, poses: NDArray[np.float64]) -> NDArray[np.uint8]:
        """The current top-down image (``poses``: the objects' ``(N, 3)`` poses)."""
        if self.renderer is None:
            self.renderer = self.renderer_class(self.embodiment, self.pixel_size)
        return self.renderer.render(poses)

    def assemble(self, obs: dict[str, NDArray[Any]], poses: NDArray[np.float64]
                 ) -> dict[str, NDArray[Any]]:
        """``obs`` with the image under ``observation`` (pixels) or ``pixels`` (state+pixels)."""
        obs[self.key] = self.frame(poses)
        return obs

    def close(self) -> None:
        """Free the renderer, if one was made."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
