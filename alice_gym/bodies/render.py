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
function of table coordinates (:meth:`TopDownRenderer.pixel_of`):

- robots (:class:`RobotsTopDown`): drawn with numpy into a cached background
  (grey surround, table, dark edge): each robot a filled square of its colour
  with a white stripe from its centre to its front edge.  Only the current
  poses are drawn (no trails), so the image is a function of the state.
- manipulator (:class:`MujocoTopDown`): one ``mujoco.Renderer`` per
  environment, a free orthographic camera looking straight down at the table
  centre; shadows, reflections, the skybox and multisampling are off (they
  cost most of the frame on a CPU renderer).  The arm's two links are drawn
  translucent (:data:`ARM_ALPHA`) so that they do not hide a block beneath
  them; the tool (yellow cylinder, suction cup) and the blocks are opaque.

Renderers are created at the first pixel observation and freed by
``env.close()`` (a later observation creates a new one).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from alice_gym.bodies.embodiment import check_range
from alice_gym.core.errors import ConfigurationError, choices_text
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
    "RobotsTopDown",
    "MujocoTopDown",
    "make_renderer",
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
#: The manipulator's arm links (bodies) are drawn with this opacity, so that
#: a block beneath them stays visible; the tool and the blocks are opaque.
ARM_ALPHA = 0.35
ARM_LINK_BODIES = ("link1", "link2")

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


class RobotsTopDown(TopDownRenderer):
    """numpy drawing of the robots: a cached background, a square and a heading stripe each.

    Args:
        embodiment: a :class:`~alice_gym.bodies.robots.embodiment.RobotsEmbodiment`
            (its ``objects``, ``workspace`` and ``robot_size`` are read).
        pixel_size: ``(height, width)``.
    """

    def __init__(self, embodiment: Any, pixel_size: tuple[int, int]) -> None:
        from alice_gym.bodies.robots.embodiment import _PALETTE, ROBOT_COLOURS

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


class MujocoTopDown(TopDownRenderer):
    """One ``mujoco.Renderer`` with an orthographic camera straight down at the table centre.

    Shadows, reflections, the skybox and multisampling are off: on a CPU
    (Mesa) renderer they cost most of a small frame.

    Args:
        embodiment: a :class:`~alice_gym.bodies.manipulator.embodiment.ManipulatorEmbodiment`
            (its ``model``, ``data`` and ``workspace`` are used).
        pixel_size: ``(height, width)``; at most the model's offscreen buffer.
    """

    def __init__(self, embodiment: Any, pixel_size: tuple[int, int]) -> None:
        super().__init__(embodiment.workspace, pixel_size)
        self.embodiment = embodiment
        self._renderer: Any = None
        self._half_height = 0.5 * self.height * self.scale
        self._half_width = 0.5 * self.width * self.scale
        self._out = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._open()

    def _open(self) -> None:
        """Make the renderer, camera and drawing data for the embodiment's current model."""
        import mujoco

        model = self.embodiment.model
        quality = model.vis.quality
        saved = int(quality.offsamples)
        quality.offsamples = 0  # no multisampling, in this renderer's GL context only
        try:
            self._renderer = mujoco.Renderer(model, height=self.height, width=self.width)
        except Exception as exc:
            raise ConfigurationError(
                f"cannot create a {self.height} x {self.width} MuJoCo renderer ({exc}); "
                "set MUJOCO_GL=egl (or osmesa) for headless rendering", argument="obs_mode",
            ) from exc
        finally:
            quality.offsamples = saved
        flags = self._renderer.scene.flags
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX):
            flags[flag] = 0
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = (self.centre[0], self.centre[1], 0.0)
        cam.azimuth, cam.elevation = 90.0, -90.0  # image right = +x, image up = +y
        cam.distance = 2.0  # above everything on the table (the arm is below 0.5 m)
        cam.orthographic = 1
        self._camera = cam
        links = [int(model.body(b).id) for b in ARM_LINK_BODIES]
        #: geoms of the arm's links, drawn translucent (ARM_ALPHA)
        self._link_geoms = frozenset(
            int(g) for g in np.flatnonzero(np.isin(model.geom_bodyid, links)))
        self._geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)
        # A private MjData for drawing: after mj_step the simulation's own
        # positions lag its qpos by one physics step, so the frame is drawn from
        # qpos through mj_kinematics here, never touching the simulation's data.
        self._mujoco = mujoco
        self._model = model
        self._draw = mujoco.MjData(model)

    def render(self, poses: NDArray[np.float64]) -> NDArray[np.uint8]:
        """Render the arm and blocks from above at the simulation's current ``qpos``
        (``poses`` unused); the simulation's ``data`` is only read."""
        if self._renderer is None or self.embodiment.model is not self._model:
            self.close()  # closed, or the simulation was rebuilt: a renderer for its model
            self._open()
        r, m, d, live = self._renderer, self._model, self._draw, self.embodiment.data
        d.qpos[:] = live.qpos
        if m.nmocap:
            d.mocap_pos[:] = live.mocap_pos
            d.mocap_quat[:] = live.mocap_quat
        self._mujoco.mj_kinematics(m, d)
        self._mujoco.mj_camlight(m, d)
        r.update_scene(d, camera=self._camera)
        for gl_cam in r.scene.camera:  # exact orthographic extents: table plus margin
            gl_cam.orthographic = 1
            gl_cam.frustum_center = 0.0
            gl_cam.frustum_width = self._half_width
            gl_cam.frustum_bottom = -self._half_height
            gl_cam.frustum_top = self._half_height
            gl_cam.frustum_near = 0.5
            gl_cam.frustum_far = 4.0
        scene, links, kind = r.scene, self._link_geoms, self._geom_type
        for g in scene.geoms[: scene.ngeom]:
            if g.objtype == kind and g.objid in links:
                g.rgba[3] = ARM_ALPHA
        r.render(out=self._out)
        return self._out.copy()

    def close(self) -> None:
        """Free the MuJoCo renderer (its GL context)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def make_renderer(embodiment: Any, pixel_size: tuple[int, int]) -> TopDownRenderer:
    """The top-down renderer for ``embodiment`` (by its ``name``: robots or manipulator)."""
    kinds: dict[str, type[TopDownRenderer]] = {"robots": RobotsTopDown,
                                               "manipulator": MujocoTopDown}
    name = getattr(embodiment, "name", None)
    if name not in kinds:
        raise ConfigurationError(
            f"no pixel renderer for the {name!r} platform; valid: {choices_text(tuple(kinds))}",
            argument="obs_mode",
        )
    return kinds[name](embodiment, pixel_size)  # type: ignore[call-arg]


class PixelObserver:
    """Adds the image to a state observation for ``obs_mode`` ``"pixels"`` or ``"state+pixels"``.

    The renderer is made at the first :meth:`assemble` and freed by :meth:`close`.

    Args:
        embodiment: the environment's embodiment.
        obs_mode: ``"pixels"`` or ``"state+pixels"``.
        pixel_size: ``(height, width)``.
    """

    def __init__(self, embodiment: Any, obs_mode: str, pixel_size: tuple[int, int]) -> None:
        if check_obs_mode(obs_mode) == "state":
            raise ConfigurationError("state mode renders nothing: use no PixelObserver",
                                     argument="obs_mode")
        self.embodiment = embodiment
        self.key = "observation" if obs_mode == "pixels" else "pixels"
        self.pixel_size = pixel_size
        self.renderer: TopDownRenderer | None = None

    def frame(self, poses: NDArray[np.float64]) -> NDArray[np.uint8]:
        """The current top-down image (``poses``: the objects' ``(N, 3)`` poses)."""
        if self.renderer is None:
            self.renderer = make_renderer(self.embodiment, self.pixel_size)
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
