"""The manipulator's top-down image, from a MuJoCo renderer (see :mod:`alice_gym.bodies.render`).

One ``mujoco.Renderer`` per environment, a free orthographic camera looking
straight down at the table centre; shadows, reflections, the skybox and
multisampling are off (they cost most of the frame on a CPU renderer).  The
arm's two links are drawn translucent (:data:`ARM_ALPHA`) so that they do not
hide a block beneath them; the tool (yellow cylinder, suction cup) and the
blocks are opaque.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.bodies.render import TopDownRenderer
from alice_gym.core.errors import ConfigurationError

__all__ = ["MujocoTopDown", "ARM_ALPHA", "ARM_LINK_BODIES"]

#: The manipulator's arm links (bodies) are drawn with this opacity, so that
#: a block beneath them stays visible; the tool and the blocks are opaque.
ARM_ALPHA = 0.35
ARM_LINK_BODIES = ("link1", "link2")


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
        import mujoco  # after the embodiment's module chose the GL backend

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
