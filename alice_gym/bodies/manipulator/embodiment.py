"""The *manipulator and objects* imitator platform (report 9.4.2) in MuJoCo.

A SCARA-style arm stands beside the 0.5 m x 0.5 m table and picks up, carries,
rotates and puts down the blocks with a suction cup at the end of the report's
vertical yellow cylinder.  The MJCF model (``assets/manipulator.xml``) holds the
table and the arm; one free block body and one (inactive) suction weld per
object are added programmatically with :class:`mujoco.MjSpec`, so any object
set works.

World frame: x, y equal the workspace x, y (table's lower-left corner at the
origin, y up); the table top is the plane z = 0.

Arm kinematics (all rotary axes vertical)::

    base (shoulder axis) at ARM_BASE = (0.25, -0.12), link lengths L1 = 0.40 m, L2 = 0.35 m
    x = bx + L1 cos q1 + L2 cos(q1 + q2)
    y = by + L1 sin q1 + L2 sin(q1 + q2)
    z = q_lift                      (height of the suction-cup face above the table top)
    yaw = q1 + q2 + q_wrist         (tool yaw in the world, continuous / unwrapped)

The elbow is always bent to the same side (``q2 > 0``), which makes the
closed-form inverse kinematics unique and continuous over the table.

Actions (``(5,)`` in ``[-1, 1]``):

=========  ===============================================  ===============================
 index      ``control="cartesian"`` (default)                 ``control="joint"``
=========  ===============================================  ===============================
 0          tool dx, x :data:`CARTESIAN_STEP` [0] (1 cm)      shoulder delta (0.05 rad)
 1          tool dy (1 cm)                                    elbow delta (0.05 rad)
 2          tool dz (1 cm)                                    lift delta (1 cm)
 3          tool dyaw (10 deg)                                wrist delta (10 deg)
 4          suction: on when > 0                              suction: on when > 0
=========  ===============================================  ===============================

In cartesian mode the tool target is integrated, clamped to the reachable set
and converted to joint position targets by the analytic inverse kinematics; in
joint mode the joint position targets are integrated and clamped to the joint
limits.  The targets drive position servos with force limits; nothing is
teleported.

Suction: while suction is on and no block is held, a block is attached (a
weld equality, ``data.eq_active``) as soon as the cup's centre lies over its
top face and the cup face is within :data:`SUCTION_REACH` of it (touching or up
to 3 mm above).  The weld's relative pose is the one at activation, so the
block does not jump.  Switching suction off deactivates the weld.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Any

# Headless by default: without a display, render through EGL (Mesa on the CPU).
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import mujoco  # noqa: E402
import numpy as np
from numpy.typing import ArrayLike, NDArray

from alice_gym.bodies.embodiment import (
    Embodiment,
    ScriptedController,
    check_masses_and_frictions,
    finite_array,
    snapshot_array,
    snapshot_int,
    snapshot_keys,
)
from alice_gym.core.angles import wrap_angle
from alice_gym.core.errors import ConfigurationError, InputError, choices_text
from alice_gym.core.numeric import fmt
from alice_gym.core.validate import check_range, resolve_options
from alice_gym.core.workspace import Workspace, default_footprint, footprint_corners

__all__ = [
    "ManipulatorEmbodiment",
    "ManipulatorController",
    "ControllerPace",
    "tool_path_xy",
    "CONTROL_MODES",
    "ARM_BASE",
    "LINK_LENGTHS",
    "COMMAND_KINDS",
]

#: Valid ``control`` arguments.
CONTROL_MODES = ("cartesian", "joint")
#: Shoulder axis position (x, y) in the world (metres).
ARM_BASE = (0.25, -0.12)
#: Link lengths (L1, L2) in metres.
LINK_LENGTHS = (0.40, 0.35)
#: Joint names in action / proprioception order.
JOINTS = ("shoulder", "elbow", "lift", "wrist")
#: Per-step maxima of a cartesian action (dx, dy, dz [m], dyaw [rad]).
CARTESIAN_STEP = (0.01, 0.01, 0.01, math.radians(10.0))
#: Per-step maxima of a joint action (shoulder, elbow [rad], lift [m], wrist [rad]).
JOINT_STEP = (0.05, 0.05, 0.01, math.radians(10.0))
#: The cup attaches when its face is at most this far above a block's top face (m).
SUCTION_REACH = 0.003
#: ... or pressed at most this far into it (soft-contact penetration, m).
SUCTION_PENETRATION = 0.003
#: Largest side of a block footprint (m).
MAX_BLOCK_SIZE = 0.3
#: Largest ``frame_skip`` (physics steps per environment step).
MAX_FRAME_SKIP = 100
#: Valid physics timesteps (s).
MIN_TIMESTEP, MAX_TIMESTEP = 1e-4, 0.01
#: Largest render width or height (the model's offscreen buffer, ``assets/manipulator.xml``).
MAX_RENDER_SIZE = 1280
#: Kinds of entries in a command path.
COMMAND_KINDS = (
    "approach", "descend", "suction_on", "lift", "carry", "rotate",
    "place", "suction_off", "retreat", "home",
)

_BLOCK_HEIGHT = 0.03
_WOOD_DENSITY = 700.0  # kg/m^3 (beech); red 0.168 kg, green/blue 0.084 kg
_BLOCK_FRICTION = (0.45, 0.005, 0.0001)
_COLOURS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.85, 0.12, 0.1, 1.0),
    "green": (0.1, 0.7, 0.2, 1.0),
    "blue": (0.12, 0.3, 0.9, 1.0),
    "yellow": (0.9, 0.78, 0.1, 1.0),
    "orange": (0.94, 0.5, 0.05, 1.0),
    "purple": (0.56, 0.31, 0.75, 1.0),
}
_PALETTE = (
    (0.9, 0.5, 0.1, 1.0), (0.6, 0.2, 0.8, 1.0), (0.1, 0.7, 0.7, 1.0),
    (0.9, 0.3, 0.6, 1.0), (0.5, 0.35, 0.2, 1.0), (0.3, 0.3, 0.3, 1.0),
)
# Elbow limits used by the IK (inside the joint range by a small margin).
_ELBOW_MIN = 0.06
_ELBOW_MAX = 2.89
_TRAVEL_Z = 0.09  # tool-face height while travelling / carrying (block clears other blocks)
_HOME_Z = 0.12
_GRASP_CLEARANCE = 0.001  # cup face this far above the top face when switching suction on
_PLACE_CLEARANCE = 0.001  # carried block's underside this far above the table at release
_VEL_BOUND = 20.0


def _check_blocks(objects: Any, footprints: Any) -> tuple[tuple[str, ...], NDArray[np.float64]]:
    """Block names and ``(N, 2)`` footprints (each side in ``(0, MAX_BLOCK_SIZE]`` m), checked."""
    if isinstance(objects, str) or not isinstance(objects, Sequence) or not all(
        isinstance(o, str) and o for o in objects
    ):
        raise ConfigurationError(
            f"must be a sequence of non-empty names, got {objects!r:.60}", argument="objects"
        )
    objs = tuple(objects)
    if not objs or len(set(objs)) != len(objs):
        raise ConfigurationError(
            f"need one or more distinct object names, got {objs!r}", argument="objects"
        )
    expected = (f"must be ({len(objs)}, 2) (length, width) in metres, each in "
                f"(0, {MAX_BLOCK_SIZE:g}]")
    try:
        fp = (np.array([default_footprint(o) for o in objs], dtype=np.float64)
              if footprints is None else np.array(footprints, dtype=np.float64))
    except (TypeError, ValueError):
        raise ConfigurationError(f"{expected}, got {type(footprints).__name__}",
                                 argument="footprints") from None
    if fp.shape != (len(objs), 2) or not np.all(np.isfinite(fp)) or np.any(fp <= 0) or np.any(
        fp > MAX_BLOCK_SIZE
    ):
        raise ConfigurationError(f"{expected}, got shape {fp.shape} with values in "
                                 f"[{fmt(fp.min()) if fp.size else '-'}, "
                                 f"{fmt(fp.max()) if fp.size else '-'}]", argument="footprints")
    return objs, fp


def _check_render_size(size: Any, argument: str) -> tuple[int, int]:
    """``(width, height)`` as two ints in ``[1, MAX_RENDER_SIZE]`` or a ConfigurationError."""
    if isinstance(size, (str, bytes)) or not isinstance(size, Sequence) or len(size) != 2:
        raise ConfigurationError(
            f"must be (width, height), two integers in [1, {MAX_RENDER_SIZE}], got {size!r:.60}",
            argument=argument,
        )
    w = check_range(size[0], argument, 1, MAX_RENDER_SIZE, integer=True, unit="pixels")
    h = check_range(size[1], argument, 1, MAX_RENDER_SIZE, integer=True, unit="pixels")
    return int(w), int(h)


def _asset_path() -> str:
    return str(resources.files("alice_gym.bodies.manipulator").joinpath("assets/manipulator.xml"))


def _fk(q: list[float]) -> list[float]:
    q1, q2, q3, q4 = q
    l1, l2 = LINK_LENGTHS
    return [
        ARM_BASE[0] + l1 * math.cos(q1) + l2 * math.cos(q1 + q2),
        ARM_BASE[1] + l1 * math.sin(q1) + l2 * math.sin(q1 + q2),
        q3,
        q1 + q2 + q4,
    ]


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


class ManipulatorEmbodiment(Embodiment):
    """A SCARA arm with a suction cup that moves blocks on the table (MuJoCo).

    Args:
        objects: block names, report order (red, green, blue).
        footprints: ``(N, 2)`` block (length, width) in metres, each in ``(0, 0.3]``;
            None = report sizes.
        workspace: the table (its size sets the table geom; the arm must reach it).
        control: ``"cartesian"`` (tool deltas through analytic IK) or ``"joint"``.
        frame_skip: physics steps per :meth:`step`, an integer in
            ``[1, MAX_FRAME_SKIP]`` (100: one step then costs 100 physics steps).
        timestep: physics timestep in seconds, in ``[1e-4, 0.01]``.
        render_size: default ``(width, height)`` of :meth:`render`, integers in
            ``[1, 1280]`` (MuJoCo's offscreen buffer).

    Raises:
        ConfigurationError: an argument of the wrong type or outside its range.

    Attributes:
        model: the compiled ``mujoco.MjModel``.
        data: its ``mujoco.MjData``.
        frame_skip: physics steps per :meth:`step`; ``control_dt = frame_skip * timestep``.
        footprints: ``(N, 2)`` block footprints; ``block_height`` their height (m).
        home: ``(x, y, z)`` of the tool at home, above the table's upper-left corner.
    """

    name = "manipulator"
    aspects = frozenset({"displacement", "orientation"})
    #: the arm lifts a block over the others (:attr:`Embodiment.blocked_move_policy`)
    blocked_move_policy = "clamp"

    def __init__(
        self,
        objects: Sequence[str] = ("red", "green", "blue"),
        footprints: ArrayLike | None = None,
        workspace: Workspace | None = None,
        control: str = "cartesian",
        frame_skip: int = 10,
        timestep: float = 0.002,
        render_size: tuple[int, int] = (480, 480),
    ) -> None:
        if control not in CONTROL_MODES:
            raise ConfigurationError(
                f"unknown control mode {control!r}; choose {choices_text(CONTROL_MODES)}",
                argument="control",
            )
        objs, fp = _check_blocks(objects, footprints)
        frame_skip = check_range(frame_skip, "frame_skip", 1, MAX_FRAME_SKIP, integer=True)
        timestep = check_range(timestep, "timestep", MIN_TIMESTEP, MAX_TIMESTEP, unit="s")
        render_size = _check_render_size(render_size, "render_size")
        self.workspace = workspace if workspace is not None else Workspace()
        self._check_reach(self.workspace)
        self.objects = objs
        self.footprints = fp
        self.block_height = _BLOCK_HEIGHT
        self.control = control
        self._cartesian = control == "cartesian"
        self.frame_skip = int(frame_skip)
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self.home = (self.workspace.upper_left[0], self.workspace.upper_left[1], _HOME_Z)

        self.model = self._build_model(float(timestep))
        self.data = mujoco.MjData(self.model)
        self.control_dt = self.frame_skip * float(self.model.opt.timestep)
        m = self.model
        self._jnt_qpos = [int(m.joint(j).qposadr[0]) for j in JOINTS]
        self._jnt_dof = [int(m.joint(j).dofadr[0]) for j in JOINTS]
        self._jnt_range = np.array([m.joint(j).range for j in JOINTS], dtype=np.float64)
        self._ctrl_range = np.array([m.actuator(j).ctrlrange for j in JOINTS], dtype=np.float64)
        self._qa = np.array(self._jnt_qpos)
        self._va = np.array(self._jnt_dof)
        self._blk_body = np.array([m.body(f"block_{o}").id for o in objs])
        self._blk_qpos = np.array([int(m.joint(f"block_{o}").qposadr[0]) for o in objs])
        self._blk_dof = np.array([int(m.joint(f"block_{o}").dofadr[0]) for o in objs])
        self._blk_xy_idx = (self._blk_qpos[:, None] + np.arange(2)).ravel()
        self._blk_qpos_list = [int(a) for a in self._blk_qpos]
        self._blk_quat_idx = self._blk_qpos[:, None] + np.arange(3, 7)
        self._eq = [int(m.equality(f"suction_{o}").id) for o in objs]
        self._blk_geom = [int(m.geom(f"block_{o}").id) for o in objs]
        # the visual arrow on each block's top face: the block body's second geom
        self._arrow_geom = [int(m.body_geomadr[b]) + 1 for b in self._blk_body]
        self._table_geom = int(m.geom("table").id)
        self._tool_body = int(m.body("tool").id)
        self._tip_site = int(m.site("tip").id)
        self._half = np.column_stack([fp * 0.5, np.full(len(objs), _BLOCK_HEIGHT * 0.5)])
        self._ee_step = CARTESIAN_STEP
        self._joint_step = JOINT_STEP
        lo, hi = self._ctrl_range[:, 0], self._ctrl_range[:, 1]
        self._clo = lo.tolist()
        self._chi = hi.tolist()
        self._state_sig = int(mujoco.mjtState.mjSTATE_INTEGRATION)
        self._state_size = int(mujoco.mj_stateSize(m, self._state_sig))
        self._renderer: Any = None
        self._renderer_size: tuple[int, int] | None = None
        # controller state (targets, suction)
        self._target = [0.0, 0.0, 0.0, 0.0]  # cartesian tool target (x, y, z, yaw unwrapped)
        self._q = [0.0, 0.0, 0.0, 0.0]  # joint position targets (= ctrl)
        self._suction = False
        self._gripped = -1
        self._warn0 = np.zeros(len(self.data.warning), dtype=np.int64)
        self._warn0_list = self._warn0.tolist()
        n = len(objs)
        self._prop_low = np.concatenate(
            [self._jnt_range[:, 0] - 0.05, np.full(4, -_VEL_BOUND), np.zeros(1 + n)]
        )
        self._prop_high = np.concatenate(
            [self._jnt_range[:, 1] + 0.05, np.full(4, _VEL_BOUND), np.ones(1 + n)]
        )
        default = np.array(
            [
                [self.workspace.width * (i + 1) / (n + 1), self.workspace.height * 0.5, 0.0]
                for i in range(n)
            ]
        )
        self.reset(default)

    # -- model -----------------------------------------------------------------
    @staticmethod
    def _check_reach(ws: Workspace) -> None:
        l1, l2 = LINK_LENGTHS
        rmax = math.sqrt(l1 * l1 + l2 * l2 + 2 * l1 * l2 * math.cos(_ELBOW_MIN))
        rmin = math.sqrt(l1 * l1 + l2 * l2 + 2 * l1 * l2 * math.cos(_ELBOW_MAX))
        far = max(math.hypot(cx - ARM_BASE[0], cy - ARM_BASE[1])
                  for cx in (0.0, ws.width) for cy in (0.0, ws.height))
        near = max(0.0, -ARM_BASE[1]) if 0.0 <= ARM_BASE[0] <= ws.width else far
        if far > rmax - 0.01 or near < rmin + 0.005:
            raise ConfigurationError(
                f"the arm (reach {rmin:.3f}..{rmax:.3f} m from {ARM_BASE}) cannot reach the "
                f"whole {ws.width:g} m x {ws.height:g} m table",
                argument="workspace",
            )

    def _build_model(self, timestep: float) -> mujoco.MjModel:
        spec = mujoco.MjSpec.from_file(_asset_path())
        spec.option.timestep = timestep
        ws = self.workspace
        table = spec.geom("table")
        table.size = [ws.width * 0.5, ws.height * 0.5, 0.02]
        table.pos = [ws.width * 0.5, ws.height * 0.5, -0.02]
        table.material = ""
        table.rgba = [0.9, 0.88, 0.84, 1.0]
        if (ws.width, ws.height) == (0.5, 0.5):
            table.material = "table_top"
        for k, leg in enumerate(("leg1", "leg2", "leg3", "leg4")):
            g = spec.geom(leg)
            g.pos = [0.02 if k % 2 == 0 else ws.width - 0.02,
                     0.02 if k < 2 else ws.height - 0.02, -0.39]
        h = _BLOCK_HEIGHT
        for i, (name, (length, width)) in enumerate(zip(self.objects, self.footprints)):
            rgba = _COLOURS.get(name, _PALETTE[i % len(_PALETTE)])
            body = spec.worldbody.add_body(name=f"block_{name}", pos=[0.1 * i, 0.2, h / 2])
            body.add_freejoint(name=f"block_{name}")
            body.add_geom(
                name=f"block_{name}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[length / 2, width / 2, h / 2],
                rgba=list(rgba),
                density=_WOOD_DENSITY,
                friction=list(_BLOCK_FRICTION),
            )
            # a thin arrow on the top face showing the block's +x axis (visual only)
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[length * 0.2, 0.002, 0.0005],
                pos=[length * 0.2, 0.0, h / 2],
                rgba=[1.0, 1.0, 1.0, 0.8],
                contype=0,
                conaffinity=0,
                density=0.0,
                group=1,
            )
            spec.add_equality(
                name=f"suction_{name}",
                type=mujoco.mjtEq.mjEQ_WELD,
                name1="tool",
                name2=f"block_{name}",
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                active=False,
                solref=[max(0.004, 2 * timestep), 1.0],
            )
        return spec.compile()

    # -- physical properties (the environments' TestFootprint and TestDynamics variants) --
    #: Keys of :meth:`physical_properties`.
    PROPERTY_KEYS = ("footprints", "masses", "block_friction", "table_friction")

    def physical_properties(self) -> dict[str, NDArray[np.float64]]:
        """The blocks' physical properties (new arrays).

        ``footprints`` ``(N, 2)``: (length, width) in metres (the height stays
        :attr:`block_height`); ``masses`` ``(N,)`` in kg (default: beech,
        700 kg/m^3); ``block_friction`` ``(N,)``: each block's MuJoCo sliding
        friction (default 0.45); ``table_friction`` (shape ``()``): the table's
        (default 0.5).  A contact uses the larger of its two geoms' frictions.
        """
        m = self.model
        return {"footprints": np.array(self.footprints, dtype=np.float64),
                "masses": np.array(m.body_mass[self._blk_body], dtype=np.float64),
                "block_friction": np.array(m.geom_friction[self._blk_geom, 0], dtype=np.float64),
                "table_friction": np.array(m.geom_friction[self._table_geom, 0],
                                           dtype=np.float64)}

    def check_physical_properties(self, properties: Any, argument: str = "properties"
                                  ) -> dict[str, NDArray[np.float64]]:
        """``properties`` (as :meth:`physical_properties` gives them) checked, as new arrays.

        Valid: footprint sides in ``(0, 0.3]`` m, masses in ``(0, 100]`` kg,
        frictions in ``[0, 10]``.

        Raises:
            InputError: naming ``argument``: a missing key, another shape, a
                non-finite value or one out of range.
        """
        what = "manipulator's physical properties"
        snapshot_keys(properties, self.PROPERTY_KEYS, what, argument)
        n = len(self.objects)
        shapes = {"footprints": (n, 2), "masses": (n,), "block_friction": (n,),
                  "table_friction": ()}
        out = {key: finite_array(properties[key], shapes[key], argument, prefix=f"{key!r} ")
               for key in self.PROPERTY_KEYS}
        fp = out["footprints"]
        if not np.all((fp > 0.0) & (fp <= MAX_BLOCK_SIZE)):
            raise InputError(f"'footprints' sides must be in (0, {fmt(MAX_BLOCK_SIZE)}] m, got "
                             f"{fp.tolist()}", argument=argument)
        check_masses_and_frictions(out, ("block_friction", "table_friction"), argument)
        return out

    def set_physical_properties(self, properties: Any) -> None:
        """Give the blocks ``properties`` (see :meth:`physical_properties`), keeping the state.

        Edits the compiled model in place: each block geom's size, bounding
        sphere and box, its visual arrow, the body's mass and (box) inertia, the
        sliding frictions; then ``mj_setConst`` recomputes the derived constants
        (subtree masses, inverse weights).  The simulation state (including the
        time, controls and warning counters) is kept; equal properties change
        nothing.

        Raises:
            InputError: see :meth:`check_physical_properties`; nothing changes then.
        """
        p = self.check_physical_properties(properties)
        current = self.physical_properties()
        if all(np.array_equal(p[k], current[k]) for k in self.PROPERTY_KEYS):
            return
        m, d = self.model, self.data
        buf = np.empty(self._state_size, dtype=np.float64)
        mujoco.mj_getState(m, d, buf, self._state_sig)
        warnings = np.asarray(d.warning.number).copy()
        fp = p["footprints"]
        hz = self.block_height * 0.5
        for i in range(len(self.objects)):
            g, a, b = self._blk_geom[i], self._arrow_geom[i], int(self._blk_body[i])
            hx, hy = 0.5 * float(fp[i, 0]), 0.5 * float(fp[i, 1])
            m.geom_size[g] = (hx, hy, hz)
            m.geom_rbound[g] = math.sqrt(hx * hx + hy * hy + hz * hz)
            m.geom_aabb[g] = (0.0, 0.0, 0.0, hx, hy, hz)
            m.geom_size[a, 0] = 0.4 * hx  # length * 0.2, as _build_model places it
            m.geom_pos[a, 0] = 0.4 * hx
            ax, ay, az = m.geom_size[a]
            m.geom_rbound[a] = math.sqrt(ax * ax + ay * ay + az * az)
            m.geom_aabb[a, 3:] = (ax, ay, az)
            mass = float(p["masses"][i])
            lx, ly, lz = 2.0 * hx, 2.0 * hy, 2.0 * hz
            m.body_mass[b] = mass
            m.body_inertia[b] = (mass / 12.0 * (ly * ly + lz * lz), mass / 12.0 * (lx * lx + lz * lz),
                                 mass / 12.0 * (lx * lx + ly * ly))
            m.geom_friction[g, 0] = float(p["block_friction"][i])
        m.geom_friction[self._table_geom, 0] = float(p["table_friction"])
        mujoco.mj_setConst(m, d)  # overwrites the state: restored next
        mujoco.mj_setState(m, d, buf, self._state_sig)
        d.warning.number[:] = warnings
        mujoco.mj_forward(m, d)
        self.footprints = fp.copy()
        self._half = np.column_stack([fp * 0.5, np.full(len(self.objects), hz)])

    # -- kinematics ------------------------------------------------------------
    @staticmethod
    def forward_kinematics(q: ArrayLike) -> NDArray[np.float64]:
        """Tool pose ``(x, y, z, yaw)`` for joint positions ``(shoulder, elbow, lift, wrist)``.

        ``yaw`` is not wrapped (it is ``q1 + q2 + q_wrist``).
        """
        return np.array(_fk([float(v) for v in np.asarray(q, dtype=np.float64)[:4]]))

    def inverse_kinematics(
        self, pose: ArrayLike, wrist_ref: float | None = 0.0
    ) -> NDArray[np.float64]:
        """Joint positions for a tool pose ``(x, y, z, yaw)`` (closed form, elbow ``q2 > 0``).

        The pose is first clamped to the reachable set (see :meth:`clamp_target`).
        With ``wrist_ref`` a number, ``yaw`` counts modulo a full turn and the wrist
        angle nearest ``wrist_ref`` is chosen; with ``wrist_ref=None`` the wrist is
        ``yaw - q1 - q2`` unwrapped (clipped to its limits), so that a continuous
        yaw gives a continuous wrist.
        """
        t = [float(v) for v in np.asarray(pose, dtype=np.float64)[:4]]
        if wrist_ref is not None:
            q = self._ik(list(t))
            arm = q[0] + q[1]
            t[3] = arm + float(wrist_ref) + math.remainder(t[3] - arm - float(wrist_ref), math.tau)
        return np.array(self._ik(t))

    def clamp_target(self, pose: ArrayLike) -> NDArray[np.float64]:
        """The nearest reachable tool pose: the table plus 3 cm, inside the arm's annulus,
        tool height within the lift range and the wrist within its limits."""
        t = [float(v) for v in np.asarray(pose, dtype=np.float64)[:4]]
        self._ik(t)
        return np.array(t)

    def _ik(self, t: list[float]) -> list[float]:
        """Clamp ``t`` (x, y, z, yaw) in place to the reachable set and return joint targets."""
        ws = self.workspace
        x = min(max(t[0], -0.03), ws.width + 0.03)
        y = min(max(t[1], -0.03), ws.height + 0.03)
        l1, l2 = LINK_LENGTHS
        dx, dy = x - ARM_BASE[0], y - ARM_BASE[1]
        r2 = dx * dx + dy * dy
        c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        c2max, c2min = math.cos(_ELBOW_MIN), math.cos(_ELBOW_MAX)
        if c2 > c2max or c2 < c2min:
            c2 = min(max(c2, c2min), c2max)
            r = math.sqrt(l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * c2)
            s = r / math.sqrt(r2) if r2 > 1e-12 else 1.0
            dx, dy = dx * s, dy * s
            x, y = ARM_BASE[0] + dx, ARM_BASE[1] + dy
        q2 = math.acos(c2)
        q1 = math.atan2(dy, dx) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
        lo, hi = self._clo, self._chi
        q1 = min(max(q1, lo[0]), hi[0])
        z = min(max(t[2], lo[2]), hi[2])
        q4 = min(max(t[3] - q1 - q2, lo[3]), hi[3])
        t[0], t[1], t[2], t[3] = x, y, z, q1 + q2 + q4
        return [q1, q2, z, q4]

    # -- Embodiment API ----------------------------------------------------------
    @property
    def action_low(self) -> NDArray[np.float32]:
        """``-1`` for every action component."""
        return np.full(5, -1.0, dtype=np.float32)

    @property
    def action_high(self) -> NDArray[np.float32]:
        """``+1`` for every action component."""
        return np.full(5, 1.0, dtype=np.float32)

    @property
    def ee_step(self) -> tuple[float, ...]:
        """Per-step maxima of a cartesian action (dx, dy, dz [m], dyaw [rad])."""
        return self._ee_step

    @property
    def joint_step(self) -> tuple[float, ...]:
        """Per-step maxima of a joint action (shoulder, elbow [rad], lift [m], wrist [rad])."""
        return self._joint_step

    @property
    def ee_target(self) -> NDArray[np.float64]:
        """The commanded tool pose ``(x, y, z, yaw)`` (yaw unwrapped)."""
        return np.array(self._target)

    @property
    def joint_target(self) -> NDArray[np.float64]:
        """The commanded joint positions (shoulder, elbow, lift, wrist)."""
        return np.array(self._q)

    @property
    def suction(self) -> bool:
        """True while suction is on."""
        return self._suction

    @property
    def gripped(self) -> int | None:
        """Index of the block held by the suction cup, or None."""
        return None if self._gripped < 0 else self._gripped

    def joint_positions(self) -> NDArray[np.float64]:
        """Measured joint positions (shoulder, elbow, lift, wrist)."""
        return np.asarray(self.data.qpos[self._qa], dtype=np.float64)

    def tool_pose(self) -> NDArray[np.float64]:
        """Measured tool pose ``(x, y, z, yaw)`` of the cup face; yaw unwrapped (from joints)."""
        d = self.data
        p = d.site_xpos[self._tip_site]
        q = d.qpos
        a = self._jnt_qpos
        return np.array([p[0], p[1], p[2], q[a[0]] + q[a[1]] + q[a[3]]])

    def reset(self, poses: ArrayLike) -> None:
        """Blocks resting on the table at ``poses`` ``(N, 3)``; arm at home, suction off."""
        p = np.asarray(poses, dtype=np.float64)
        if p.shape != (len(self.objects), 3) or not np.all(np.isfinite(p)):
            raise ConfigurationError(
                f"poses must be finite with shape ({len(self.objects)}, 3), got {p.shape}",
                argument="poses",
            )
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for i in range(len(self.objects)):
            a = int(self._blk_qpos[i])
            d.qpos[a : a + 3] = (p[i, 0], p[i, 1], self.block_height * 0.5)
            d.qpos[a + 3 : a + 7] = _yaw_quat(float(p[i, 2]))
        self._target = [self.home[0], self.home[1], self.home[2], 0.0]
        q = self._ik(self._target)
        # centre the wrist: choose the home yaw that puts the wrist at 0
        self._target[3] = q[0] + q[1]
        q[3] = 0.0
        self._q = q
        d.qpos[self._qa] = q
        d.ctrl[:4] = q
        d.eq_active[:] = 0
        self._suction = False
        self._gripped = -1
        mujoco.mj_forward(m, d)
        self._warn0 = np.array([w.number for w in d.warning], dtype=np.int64)
        self._warn0_list = self._warn0.tolist()

    def step(self, action: NDArray[np.floating[Any]]) -> None:
        """Set the servo targets and suction from ``action``; advance ``frame_skip`` steps."""
        a0, a1, a2, a3, a4 = action.tolist()[:5]
        if self._cartesian:
            t = self._target
            s = self._ee_step
            t[0] += a0 * s[0]
            t[1] += a1 * s[1]
            t[2] += a2 * s[2]
            t[3] += a3 * s[3]
            q = self._ik(t)
        else:
            q = self._q
            s = self._joint_step
            lo, hi = self._clo, self._chi
            q[0] = min(max(q[0] + a0 * s[0], lo[0]), hi[0])
            q[1] = min(max(q[1] + a1 * s[1], lo[1]), hi[1])
            q[2] = min(max(q[2] + a2 * s[2], lo[2]), hi[2])
            q[3] = min(max(q[3] + a3 * s[3], lo[3]), hi[3])
        self._q = q
        ctrl = self.data.ctrl
        ctrl[0], ctrl[1], ctrl[2], ctrl[3] = q
        on = a4 > 0.0
        if on:
            self._suction = True
            if self._gripped < 0:
                self._try_grip()
        elif self._suction:
            self._suction = False
            if self._gripped >= 0:
                self.data.eq_active[self._eq[self._gripped]] = 0
                self._gripped = -1
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        if not self._cartesian:
            self._target = _fk(q)

    def _try_grip(self) -> None:
        """Attach the block under the cup, if the cup touches (or nearly touches) its top."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        tip = d.site_xpos[self._tip_site]
        for i, b in enumerate(self._blk_body):
            rot = d.xmat[b].reshape(3, 3)
            local = rot.T @ (tip - d.xpos[b])
            hx, hy, hz = self._half[i]
            gap = local[2] - hz
            if (
                abs(local[0]) <= hx
                and abs(local[1]) <= hy
                and -SUCTION_PENETRATION <= gap <= SUCTION_REACH
            ):
                t = self._tool_body
                rt = d.xmat[t].reshape(3, 3)
                eq = self._eq[i]
                m.eq_data[eq, 0:3] = 0.0
                m.eq_data[eq, 3:6] = rt.T @ (d.xpos[b] - d.xpos[t])
                qinv = np.empty(4)
                mujoco.mju_negQuat(qinv, d.xquat[t])
                rel = np.empty(4)
                mujoco.mju_mulQuat(rel, qinv, d.xquat[b])
                m.eq_data[eq, 6:10] = rel
                d.eq_active[eq] = 1
                self._gripped = i
                return

    def object_poses(self) -> NDArray[np.float64]:
        """``(N, 3)`` block poses (x, y, yaw) from the free joints; yaw wrapped to (-pi, pi]."""
        q = self.data.qpos.tolist()  # plain Python: faster than numpy for a few blocks
        out: list[float] = []
        atan2, pi = math.atan2, math.pi
        for a in self._blk_qpos_list:
            w, x, y, z = q[a + 3], q[a + 4], q[a + 5], q[a + 6]
            yaw = atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
            out += (q[a], q[a + 1], yaw + 2.0 * pi if yaw <= -pi else yaw)
        return np.array(out, dtype=np.float64).reshape(-1, 3)

    def object_heights(self) -> NDArray[np.float64]:
        """``(N,)`` heights (z) of the block centres."""
        return np.asarray(self.data.qpos[self._blk_qpos + 2], dtype=np.float64)

    def proprioception(self) -> NDArray[np.float64]:
        """Joint positions (4), joint velocities (4), suction flag, gripped one-hot (N).

        Clipped to :attr:`proprioception_bounds`.
        """
        d = self.data
        onehot = np.zeros(len(self.objects))
        if self._gripped >= 0:
            onehot[self._gripped] = 1.0
        v = np.concatenate(
            [d.qpos[self._qa], d.qvel[self._va], [1.0 if self._suction else 0.0], onehot]
        )
        return np.clip(v, self._prop_low, self._prop_high)

    @property
    def proprioception_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Joint ranges (+-0.05), velocities +-20, flags in [0, 1]."""
        return self._prop_low.copy(), self._prop_high.copy()

    def get_state(self) -> dict[str, Any]:
        """Full integration state (``mj_getState``), weld poses, targets, suction status and
        MuJoCo's warning counters (the baseline of :meth:`fault` and the current counts)."""
        buf = np.empty(self._state_size, dtype=np.float64)
        mujoco.mj_getState(self.model, self.data, buf, self._state_sig)
        return {
            "physics": buf,
            "eq_data": self.model.eq_data[self._eq].copy(),
            "target": list(self._target),
            "q": list(self._q),
            "suction": bool(self._suction),
            "gripped": int(self._gripped),
            "warnings": self._warn0.copy(),
            "warning_counts": np.asarray(self.data.warning.number, dtype=np.int64).copy(),
        }

    _STATE_KEYS = ("physics", "eq_data", "target", "q", "suction", "gripped", "warnings",
                   "warning_counts")

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a snapshot of :meth:`get_state` exactly.

        Every field is checked before anything changes.  The warning counters
        are restored too, so that restoring a snapshot taken before a physics
        fault clears the fault.

        Raises:
            InputError: not a mapping with every key of :meth:`get_state`, an
                array of another shape, a NaN or infinite entry, or a suction
                state that is not ``True``/``False`` or an out-of-range block index.
        """
        what = "manipulator"
        snapshot_keys(state, self._STATE_KEYS, what)
        n_warn = len(self.data.warning)
        phys = snapshot_array(state, "physics", (self._state_size,), what)
        eq = snapshot_array(state, "eq_data", (len(self._eq), self.model.eq_data.shape[1]), what)
        target = snapshot_array(state, "target", (4,), what)
        q = snapshot_array(state, "q", (4,), what)
        warn0 = snapshot_array(state, "warnings", (n_warn,), what, integer=True)
        counts = snapshot_array(state, "warning_counts", (n_warn,), what, integer=True)
        gripped = snapshot_int(state, "gripped", -1, len(self.objects) - 1, what)
        suction = state["suction"]
        if not isinstance(suction, (bool, np.bool_)):
            raise InputError(f"not a snapshot of this {what}: 'suction' must be True or False, "
                             f"got {type(suction).__name__}", argument="state")
        if np.any(warn0 < 0) or np.any(counts < warn0):
            raise InputError(f"not a snapshot of this {what}: warning counts must be >= their "
                             "baseline >= 0", argument="state")
        self.model.eq_data[self._eq] = eq
        mujoco.mj_setState(self.model, self.data, phys, self._state_sig)
        self.data.warning.number[:] = counts
        self._target = target.tolist()
        self._q = q.tolist()
        self._suction = bool(suction)
        self._gripped = gripped
        self._warn0 = warn0
        self._warn0_list = warn0.tolist()
        mujoco.mj_forward(self.model, self.data)

    def fault(self) -> str | None:
        """A block off the table or fallen below its top, non-finite physics, or a MuJoCo warning."""
        d = self.data
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return "unstable physics: non-finite qpos/qvel"
        counts = d.warning.number.tolist()
        if counts != self._warn0_list:
            for k, (now, before) in enumerate(zip(counts, self._warn0_list)):
                if now > before:
                    return f"MuJoCo warning {mujoco.mjtWarning(k).name} (count {now})"
        q = d.qpos.tolist()
        width, height = self.workspace.width, self.workspace.height
        for i, a in enumerate(self._blk_qpos_list):
            x, y, z = q[a], q[a + 1], q[a + 2]
            if not (0.0 <= x <= width and 0.0 <= y <= height):
                return f"block {self.objects[i]!r} is off the table at ({x:.3f}, {y:.3f}) m"
            if z < 0.0:
                return f"block {self.objects[i]!r} fell below the table top (z = {z:.3f} m)"
        return None

    def render(self, width: int | None = None, height: int | None = None) -> NDArray[np.uint8]:
        """An ``(height, width, 3)`` RGB image from the fixed oblique overview camera.

        ``width`` and ``height`` default to ``render_size``; each is an integer
        in ``[1, 1280]``.
        """
        w, h = _check_render_size(
            (self.render_size[0] if width is None else width,
             self.render_size[1] if height is None else height), "width, height")
        if self._renderer is None or self._renderer_size != (w, h):
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = mujoco.Renderer(self.model, height=h, width=w)
            self._renderer_size = (w, h)
        self._renderer.update_scene(self.data, camera="overview")
        return np.asarray(self._renderer.render(), dtype=np.uint8)

    def close(self) -> None:
        """Free the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
            self._renderer_size = None

    # -- action commands -----------------------------------------------------------
    def commands(self, recipe: Any) -> dict[str, Any]:
        """The closed tool path for a :class:`~alice_gym.core.recipe.Recipe` (report 9.4.2).

        The path starts and ends at :attr:`home`, visits the objects in the
        recipe's order at every sub-goal, skips those that need no change and,
        for each moved object: approach, descend, suction_on, lift, carry (its
        recipe way-points), rotate, place, suction_off, retreat.  ``yaw`` is the
        tool yaw in the world (unwrapped, so that the wrist stays inside its
        limits): block yaw + a grasp offset that is constant during one carry.
        Entries while an object is targeted also give ``object_pose``, the
        block's intended ``[x, y, theta]`` there.
        """
        objs = tuple(recipe.objects)
        if objs != self.objects:
            raise ConfigurationError(
                f"recipe objects {objs!r} differ from the embodiment's {self.objects!r}",
                argument="recipe",
            )
        h = self.block_height
        home = [float(v) for v in self.home]
        yaw = float(self._home_yaw())
        path: list[dict[str, Any]] = [self._entry("home", home, yaw, None, None, None)]
        prev = np.asarray(recipe.start, dtype=np.float64)
        for k in range(len(recipe)):
            for i in recipe.moves(k):
                name = objs[i]
                start = prev[i] if k == 0 else np.asarray(recipe.achieved[k - 1, i])
                goal = np.asarray(recipe.achieved[k, i], dtype=np.float64)
                wps = [np.asarray(w, dtype=np.float64) for w in recipe.paths[k][i]]
                if wps and np.hypot(*(wps[0][:2] - start[:2])) < 1e-6 and abs(
                    float(wrap_angle(wps[0][2] - start[2]))
                ) < 1e-6:
                    wps = wps[1:]
                if not wps or np.hypot(*(wps[-1][:2] - goal[:2])) > 1e-6 or abs(
                    float(wrap_angle(wps[-1][2] - goal[2]))
                ) > 1e-6:
                    wps.append(goal)
                entries, yg = self._move_entries(name, k, start, wps, goal)
                path += entries
                yaw = yg
            prev = np.asarray(recipe.achieved[k], dtype=np.float64)
        arm_home = self._arm_angle(home[0], home[1])
        yaw_home = arm_home + float(wrap_angle(yaw - arm_home))
        path.append(self._entry("home", home, yaw_home, None, None, None))
        return {
            "format": "alice-gym/manipulator-commands",
            "version": 1,
            "platform": "manipulator",
            "objects": list(self.objects),
            "home": home,
            "travel_height": _TRAVEL_Z,
            "block_height": h,
            "path": path,
        }

    def _move_entries(self, name: str, k: int | None, start: NDArray[np.float64],
                      wps: list[NDArray[np.float64]], goal: NDArray[np.float64]
                      ) -> tuple[list[dict[str, Any]], float]:
        """The command entries of one pick-and-place of block ``name`` (approach .. retreat)
        along carry way-points ``wps`` (ending at ``goal``); also the tool yaw at the end."""
        h = self.block_height
        path: list[dict[str, Any]] = []
        # unwrapped block yaws along the carry
        thetas = [float(start[2])]
        for w in wps:
            thetas.append(thetas[-1] + float(wrap_angle(w[2] - thetas[-1])))
        xys = [start[:2]] + [w[:2] for w in wps]
        arm = [self._arm_angle(float(p[0]), float(p[1])) for p in xys]
        u = [th - a for th, a in zip(thetas, arm)]
        # wrist angle = block yaw + c - arm angle: centre it over the carry
        c = -0.5 * (min(u) + max(u))
        sx, sy = float(start[0]), float(start[1])
        gx, gy = float(goal[0]), float(goal[1])
        pose0 = [sx, sy, float(wrap_angle(start[2]))]
        y0 = thetas[0] + c
        path.append(self._entry("approach", [sx, sy, _TRAVEL_Z], y0, name, k, pose0))
        path.append(self._entry("descend", [sx, sy, h + _GRASP_CLEARANCE], y0, name, k,
                                pose0))
        path.append(self._entry("suction_on", [sx, sy, h + _GRASP_CLEARANCE], y0, name,
                                k, pose0))
        path.append(self._entry("lift", [sx, sy, _TRAVEL_Z], y0, name, k, pose0))
        for w, th in zip(wps, thetas[1:]):
            pose = [float(w[0]), float(w[1]), float(wrap_angle(w[2]))]
            path.append(self._entry("carry", [pose[0], pose[1], _TRAVEL_Z],
                                    th + c, name, k, pose))
        yg = thetas[-1] + c
        gpose = [gx, gy, float(wrap_angle(goal[2]))]
        path.append(self._entry("rotate", [gx, gy, _TRAVEL_Z], yg, name, k, gpose))
        place_z = h + _PLACE_CLEARANCE
        path.append(self._entry("place", [gx, gy, place_z], yg, name, k, gpose))
        path.append(self._entry("suction_off", [gx, gy, place_z], yg, name, k, gpose))
        path.append(self._entry("retreat", [gx, gy, _TRAVEL_Z], yg, name, k, None))
        return path, yg

    def pick_and_place_commands(self, i: int, goal: ArrayLike) -> dict[str, Any]:
        """Commands for one pick-and-place of block ``i`` from where it rests to ``goal``.

        ``goal`` ``(x, y, theta)`` is first moved onto the table (the block's
        footprint, in the goal's heading, inside it) and into the arm's reach,
        so that a block may be placed along an edge.  The path starts at the
        tool's current set-point (no home entries): approach, descend,
        suction_on, lift, carry, rotate, place, suction_off, retreat.  The
        command layer (``control="commands"``) executes one such command per
        environment step.
        """
        g = np.asarray(goal, dtype=np.float64).reshape(3)
        ws = self.workspace
        corners = footprint_corners((0.0, 0.0, float(g[2])), self.footprints[i])
        hx, hy = (float(v) for v in np.abs(corners).max(axis=0))  # the rectangle's half extents
        x = min(max(float(g[0]), hx), ws.width - hx)
        y = min(max(float(g[1]), hy), ws.height - hy)
        reach = self.clamp_target([x, y, _TRAVEL_Z, 0.0])
        g = np.array([float(reach[0]), float(reach[1]), float(wrap_angle(g[2]))])
        start = self.object_poses()[i]
        entries, _ = self._move_entries(self.objects[i], None, start, [g], g)
        return {
            "format": "alice-gym/manipulator-commands",
            "version": 1,
            "platform": "manipulator",
            "objects": list(self.objects),
            "home": [float(v) for v in self.home],
            "travel_height": _TRAVEL_Z,
            "block_height": self.block_height,
            "path": entries,
        }

    def _arm_angle(self, x: float, y: float) -> float:
        q = self._ik([x, y, _TRAVEL_Z, 0.0])
        return q[0] + q[1]

    def _home_yaw(self) -> float:
        return self._arm_angle(self.home[0], self.home[1])

    @staticmethod
    def _entry(
        kind: str,
        xyz: Sequence[float],
        yaw: float,
        obj: str | None,
        k: int | None,
        pose: Sequence[float] | None,
    ) -> dict[str, Any]:
        return {
            "kind": kind,
            "xyz": [float(v) for v in xyz],
            "yaw": float(yaw),
            "object": obj,
            "subgoal": k,
            "object_pose": None if pose is None else [float(v) for v in pose],
        }

    def controller(self, commands: dict[str, Any]) -> ManipulatorController:
        """A :class:`ManipulatorController` executing ``commands`` on this embodiment."""
        return ManipulatorController(commands, control=self.control)

    def tool_path(self, commands: dict[str, Any]) -> NDArray[np.float64]:
        """The suction cup's way-points (:func:`tool_path_xy`)."""
        return tool_path_xy(commands)


def tool_path_xy(commands: dict[str, Any]) -> NDArray[np.float64]:
    """``(M, 2)`` tool way-points (x, y) of a command path, in order (for plotting)."""
    return np.array([e["xyz"][:2] for e in commands["path"]], dtype=np.float64).reshape(-1, 2)


@dataclass(frozen=True)
class ControllerPace:
    """:class:`ManipulatorController`'s keyword arguments after ``control`` (documented
    there), with their defaults; checked by the controller."""

    speed: float = 0.006
    yaw_speed: float = math.radians(6.0)
    tolerance: float = 0.002
    yaw_tolerance: float = math.radians(1.0)
    settle_steps: int = 8
    suction_steps: int = 8
    corrections: int = 3
    max_steps_per_waypoint: int = 400


class ManipulatorController(ScriptedController):
    """Executes manipulator commands: straight-line tool moves with per-step limits.

    The controller keeps a tool set-point that moves toward the next way-point by
    at most ``speed`` metres and ``yaw_speed`` radians per step (translation and
    rotation synchronised).  In cartesian mode the action is the set-point change;
    in joint mode the set-point goes through the analytic IK and the action is the
    joint-target change.  A way-point is reached when the measured tool is within
    ``tolerance`` (2 mm) and ``yaw_tolerance`` (1 deg); ``place`` and ``descend``
    also wait ``settle_steps``.  Suction on/off waits ``suction_steps``.

    When a block is picked up, its measured pose relative to the tool is
    recorded and every later way-point of that carry is corrected by it, so that
    the *block* (not the tool) lands on ``object_pose``; before release the
    placement error is measured and corrected up to ``corrections`` times.

    Args:
        commands: the dictionary of :meth:`ManipulatorEmbodiment.commands`.
        control: the embodiment's control mode.
        speed: set-point speed, metres per step, in ``(0, 0.1]``.
        yaw_speed: set-point yaw speed, radians per step, in ``(0, pi]``.
        tolerance: way-point tolerance in metres, in ``(0, 0.05]``.
        yaw_tolerance: way-point yaw tolerance in radians, in ``(0, pi]``.
        settle_steps, suction_steps: waits in steps, integers in ``[0, 10000]``.
        corrections: placement corrections, an integer in ``[0, 100]``.
        max_steps_per_waypoint: give up waiting for a way-point after this many
            steps, an integer in ``[1, 10^6]``.

    Raises:
        ConfigurationError: an argument of the wrong type or outside its range.
    """

    def __init__(self, commands: dict[str, Any], control: str = "cartesian",
                 **pace: Any) -> None:
        """See the class docstring's Args; ``pace`` holds the others (:class:`ControllerPace`)."""
        o = resolve_options(f"{type(self).__name__}.__init__", ControllerPace, None, pace)
        if control not in CONTROL_MODES:
            raise ConfigurationError(
                f"unknown control mode {control!r}; choose {choices_text(CONTROL_MODES)}",
                argument="control",
            )
        if not isinstance(commands, dict) or not isinstance(commands.get("path"), list):
            raise ConfigurationError(
                "must be the dict of ManipulatorEmbodiment.commands() (with a 'path' list)",
                argument="commands",
            )
        self.commands = commands
        self.path: list[dict[str, Any]] = list(commands["path"])
        self.control = control
        self.speed = check_range(o.speed, "speed", 0.0, 0.1, unit="m per step", low_open=True)
        self.yaw_speed = check_range(o.yaw_speed, "yaw_speed", 0.0, math.pi,
                                     unit="rad per step", low_open=True)
        self.tolerance = check_range(o.tolerance, "tolerance", 0.0, 0.05, unit="m", low_open=True)
        self.yaw_tolerance = check_range(o.yaw_tolerance, "yaw_tolerance", 0.0, math.pi,
                                         unit="rad", low_open=True)
        self.settle_steps = check_range(o.settle_steps, "settle_steps", 0, 10_000, integer=True)
        self.suction_steps = check_range(o.suction_steps, "suction_steps", 0, 10_000,
                                         integer=True)
        self.corrections = check_range(o.corrections, "corrections", 0, 100, integer=True)
        self.max_steps = check_range(o.max_steps_per_waypoint, "max_steps_per_waypoint", 1,
                                     1_000_000, integer=True)
        self.timeouts: list[int] = []
        self.failed_grasps: list[int] = []
        self.reset()

    def reset(self) -> None:
        """Restart from the first command."""
        self._i = 0
        self._sp: list[float] | None = None
        self._count = 0
        self._wait = 0
        self._suction = False
        self._rel: tuple[float, float, float, float] | None = None  # block in tool frame
        self._fix = [0.0, 0.0, 0.0]  # placement correction (x, y, yaw)
        self._ncorr = 0
        self._goal: list[float] | None = None
        self.timeouts = []
        self.failed_grasps = []

    @property
    def done(self) -> bool:
        """True once every command has been executed."""
        return self._i >= len(self.path)

    @property
    def index(self) -> int:
        """Index of the command being executed."""
        return self._i

    def _tool_goal(self, e: dict[str, Any]) -> list[float]:
        """The tool pose for entry ``e``, corrected for the measured grasp."""
        x, y, z = e["xyz"]
        yaw = float(e["yaw"])
        pose = e.get("object_pose")
        if self._rel is not None and pose is not None and e["kind"] in (
            "carry", "rotate", "place", "suction_off"
        ):
            rx, ry, rz, rphi = self._rel
            bx, by = pose[0] + self._fix[0], pose[1] + self._fix[1]
            nominal = float(wrap_angle(pose[2] - yaw))  # = -grasp offset
            yaw = yaw - float(wrap_angle(rphi - nominal)) + self._fix[2]
            c, s = math.cos(yaw), math.sin(yaw)
            x = bx - (c * rx - s * ry)
            y = by - (s * rx + c * ry)
            if e["kind"] in ("place", "suction_off"):
                # block underside _PLACE_CLEARANCE above the table top
                h = float(self.commands.get("block_height", _BLOCK_HEIGHT))
                z = h * 0.5 + _PLACE_CLEARANCE - rz
        return [float(x), float(y), float(z), float(yaw)]

    def act(self, embodiment: Embodiment) -> NDArray[np.float32] | None:
        """The next action for ``embodiment`` (a :class:`ManipulatorEmbodiment`), or None."""
        if self.done:
            return None
        emb = embodiment
        assert isinstance(emb, ManipulatorEmbodiment)
        if self._sp is None:
            self._sp = emb.ee_target.tolist()
        e = self.path[self._i]
        kind = e["kind"]
        if self._goal is None:
            self._goal = self._tool_goal(e)
            if kind in ("lift", "retreat"):
                # straight up from where the tool is
                self._goal[0], self._goal[1], self._goal[3] = self._sp[0], self._sp[1], self._sp[3]
            self._count = 0
            self._wait = 0
        goal = self._goal
        if kind == "suction_on":
            self._suction = True
        elif kind == "suction_off":
            self._suction = False
        sp = self._sp
        # move the set-point toward the goal, translation and yaw synchronised
        d = [goal[j] - sp[j] for j in range(4)]
        dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        n = max(dist / self.speed, abs(d[3]) / self.yaw_speed, 1.0)
        new = [sp[j] + d[j] / n for j in range(4)]
        # plain floats, not numpy scalars: this runs at every control step of every command
        if emb.control == "cartesian":
            cur, st = emb.ee_target.tolist(), emb.ee_step
            out = [(new[j] - cur[j]) / st[j] for j in range(4)]
        else:
            qn = emb.inverse_kinematics(new, wrist_ref=None).tolist()
            qc, js = emb.joint_target.tolist(), emb.joint_step
            out = [(qn[j] - qc[j]) / js[j] for j in range(4)]
        out = [-1.0 if v < -1.0 else (1.0 if v > 1.0 else v) for v in out]
        out.append(1.0 if self._suction else -1.0)
        action = np.array(out, dtype=np.float32)
        self._sp = new
        self._count += 1
        if n <= 1.0 + 1e-9:
            self._check_arrival(emb, e, goal)
        return action

    def _check_arrival(self, emb: ManipulatorEmbodiment, e: dict[str, Any],
                       goal: list[float]) -> None:
        kind = e["kind"]
        tool = emb.tool_pose()
        err = math.hypot(tool[0] - goal[0], tool[1] - goal[1])
        zerr = abs(tool[2] - goal[2])
        yerr = abs(tool[3] - goal[3])
        arrived = err <= self.tolerance and zerr <= 2 * self.tolerance and yerr <= self.yaw_tolerance
        if kind in ("suction_on", "suction_off"):
            arrived = True
        timeout = self._count >= self.max_steps
        if not (arrived or timeout):
            return
        need = 0
        if kind in ("descend", "place"):
            need = self.settle_steps
        elif kind in ("suction_on", "suction_off"):
            need = self.suction_steps
        if self._wait < need and not timeout:
            self._wait += 1
            return
        if timeout and not arrived:
            self.timeouts.append(self._i)
        if kind == "place" and self._rel is not None and self._ncorr < self.corrections:
            # measure where the carried block is and correct the set-point once more
            j = emb.objects.index(e["object"])
            bp = emb.object_poses()[j]
            pose = e["object_pose"]
            ex, ey = pose[0] - bp[0], pose[1] - bp[1]
            eth = float(wrap_angle(pose[2] - bp[2]))
            if math.hypot(ex, ey) > 2e-4 or abs(eth) > math.radians(0.1):
                self._ncorr += 1
                self._fix = [self._fix[0] + ex, self._fix[1] + ey, self._fix[2] + eth]
                self._goal = self._tool_goal(e)
                self._count = 0
                self._wait = 0
                return
        if kind == "suction_on":
            g = emb.gripped
            if g is None:
                self.failed_grasps.append(self._i)
                self._rel = None
            else:
                tool = emb.tool_pose()
                bp = emb.object_poses()[g]
                bz = emb.object_heights()[g]
                c, s = math.cos(tool[3]), math.sin(tool[3])
                dx, dy = bp[0] - tool[0], bp[1] - tool[1]
                self._rel = (c * dx + s * dy, -s * dx + c * dy, float(bz - tool[2]),
                             float(wrap_angle(bp[2] - tool[3])))
            self._fix = [0.0, 0.0, 0.0]
            self._ncorr = 0
        elif kind == "suction_off":
            self._rel = None
            self._fix = [0.0, 0.0, 0.0]
            self._ncorr = 0
        self._i += 1
        self._goal = None
