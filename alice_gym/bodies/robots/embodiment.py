"""Three robots as objects (report 9.4.1): differential-drive robots simulated with pymunk.

The imitator's workspace holds no blocks; instead each demonstrated object is
'embodied' as a square 4 cm x 4 cm differential-wheel robot of the object's
colour.  The robots collide with one another and with the table's edges, and
leave coloured trails behind them (report figure 3).  They cannot match the
orientation of an object while moving, so by default only the *displacement*
effect aspect is matched (report 9.4.1); with ``match_orientation=True`` they
turn on the spot at each sub-goal's final way-point to the commanded angle.

=====================  ==================================================================
action                 ``(2N,)`` float32 in ``[-1, 1]``: left and right wheel speed of
                       every robot, in :attr:`RobotsEmbodiment.objects` order, as a
                       fraction of ``max_wheel_speed`` (m/s)
object poses           ``(N, 3)`` robot poses ``(x, y, theta)``, metres and radians
proprioception         ``(6N,)`` per robot ``x, y, theta, vx, vy, omega``
commands               ``{"platform": "robots", "synchronised": bool, "robots":
                       {name: [{"subgoal": k, "xy": [x, y], "theta": float | None}]}}``
=====================  ==================================================================

Physics.  Each robot is a dynamic pymunk box.  Every substep, its wheels
apply the traction force that takes the body's current velocity to the
commanded one, ``(l + r) / 2`` along its heading with no sideways slip, limited
to the wheels' grip ``mu * m * g`` (so the wheel-speed limit and a finite
acceleration are real constraints); pymunk then integrates the velocity and
resolves the contacts with the walls and the other robots in the same solve,
so a robot driving into an edge simply stops there.  The angular velocity
``(r - l) / wheel_base`` is set directly; the robot's moment of inertia is
infinite (its wheels grip the table), so collisions can push a robot but never
spin it, and its heading evolves exactly with the wheel command.  pymunk
integrates positions before velocities, so a drive command acts with one
substep of latency; the drive direction of each substep is the heading at the
middle of the substep in which that velocity acts.

Speed.  :meth:`step` calls pymunk's own C entry points (``cpSpaceStep``,
``cpBodySetForce``...) directly, skipping its Python wrappers, when the
installed pymunk exposes them (it falls back to the public API otherwise).

State.  pymunk keeps contact solver caches that cannot be read (warm-start
impulses and position-correction biases of touching bodies), so
:meth:`get_state` cannot capture them.  Instead :meth:`set_state` (and :meth:`reset`) rebuild the
space from scratch, and :meth:`get_state` by default also rebuilds the live
space from the snapshot it returns (``canonicalise=True``), which drops those
caches.  The continuation after ``get_state()`` is therefore bit-identical to
the continuation after ``set_state()`` of that snapshot, in this or any other
instance with the same configuration.  Rendering never happens inside
:meth:`step`.
"""

from __future__ import annotations

import atexit
import gc
import math
import weakref
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pymunk
from numpy.typing import NDArray
from PIL import Image, ImageDraw

from alice_gym.bodies.embodiment import (
    Embodiment,
    ScriptedController,
    check_masses_and_frictions,
    finite_array,
    snapshot_array,
    snapshot_int,
    snapshot_keys,
)
from alice_gym.core.errors import ConfigurationError, InputError, choices_text
from alice_gym.core.validate import check_flag, check_range, resolve_options
from alice_gym.core.workspace import Workspace, footprint_corners

__all__ = [
    "RobotsEmbodiment",
    "RobotsController",
    "RobotsDrive",
    "ROBOT_COLOURS",
    "REACH_TOLERANCE",
    "ORIENTATION_TOLERANCE",
]

#: Mass of one robot (kg).
ROBOT_MASS = 0.1
#: Wheel-table friction coefficient; traction force is ``mu * m * g``.
WHEEL_FRICTION = 0.8
#: Standard gravity (m/s^2), only used for the traction force.
GRAVITY = 9.81
#: Coulomb friction between robot bodies and against the table's edges.
BODY_FRICTION = 0.3
#: Radius of the static edge segments (m); their inner surface lies on the table's edge.
WALL_RADIUS = 0.02
#: pymunk's allowed contact overlap (m); pymunk's default (0.1) assumes pixels.
COLLISION_SLOP = 1e-4
#: A way-point counts as reached within this distance (m).
REACH_TOLERANCE = 0.002
#: A commanded orientation counts as reached within this angle (rad).
ORIENTATION_TOLERANCE = math.radians(1.0)
#: A robot centre further than this (m) inside an edge means it tunnelled through the edge.
TUNNEL_TOLERANCE = 0.005
#: m: the gap the analytic fallback keeps between two robots' swept circles (``planning_footprints``)
PLANNING_CLEARANCE = 0.01

#: Largest ``substeps`` (pymunk steps per :meth:`RobotsEmbodiment.step`).
MAX_SUBSTEPS = 1000
#: Largest ``trail_length`` (steps of trail kept per robot).
MAX_TRAIL_LENGTH = 1_000_000

#: Colours of the robots named after a colour (the report's objects, the families' blocks);
#: others use :data:`_PALETTE`.
ROBOT_COLOURS: dict[str, tuple[int, int, int]] = {
    "red": (220, 40, 40),
    "green": (30, 160, 60),
    "blue": (40, 80, 220),
    "yellow": (230, 198, 25),
    "orange": (240, 127, 14),
    "purple": (144, 80, 192),
}
_PALETTE = [(230, 150, 20), (150, 60, 190), (20, 170, 170), (120, 120, 120), (200, 90, 140)]

try:  # pymunk's own C entry points: the hot loop calls them without the Python wrappers
    from pymunk._chipmunk_cffi import lib as _cp

    _FAST = all(
        hasattr(_cp, f)
        for f in (
            "cpSpaceStep",
            "cpBodySetForce",
            "cpBodyGetVelocity",
            "cpBodySetAngularVelocity",
            "cpBodyGetPosition",
            "cpBodyGetAngle",
        )
    )
except ImportError:  # pragma: no cover - other pymunk builds use the public API
    _FAST = False


def _set_force(body: pymunk.Body, f: tuple[float, float]) -> None:
    body.force = f


def _get_velocity(body: pymunk.Body) -> Any:
    return body.velocity


def _set_angular_velocity(body: pymunk.Body, w: float) -> None:
    body.angular_velocity = w


def _get_position(body: pymunk.Body) -> Any:
    return body.position


def _get_angle(body: pymunk.Body) -> float:
    return body.angle


_ANGLE_REJECTION = (
    "the robots platform cannot match orientation while moving (report 9.4.1); "
    "pass match_orientation=True to turn on the spot at way-points"
)


def _release_spaces_at_exit() -> None:
    """Free every live embodiment's pymunk space while pymunk can still free it.

    pymunk frees a space in an ``ffi.gc`` callback that looks up its own
    module's globals.  An embodiment that outlives those globals (held, for
    example, by a frame that a library keeps in a stored traceback, until the
    interpreter wipes the modules at shutdown) made that callback fail with
    "Exception ignored from callback for ffi.gc <cdata 'struct cpSpace *'>".
    At exit, before that teardown, every live embodiment drops its space, and
    the bodies' and shapes' reference cycles are collected while pymunk works.
    """
    live = list(_LIVE)
    if not live:
        return
    for emb in live:
        emb._release()
    del live, emb
    gc.collect()


def _wrap(a: float) -> float:
    """Wrap a float angle to (-pi, pi]."""
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w == -math.pi else w


def _colour(name: str, index: int) -> tuple[int, int, int]:
    return ROBOT_COLOURS.get(name, _PALETTE[index % len(_PALETTE)])


def _checked_names(objects: Any) -> tuple[str, ...]:
    """``objects`` as a tuple of unique, non-empty names (a ConfigurationError names ``objects``)."""
    objs = tuple(objects) if isinstance(objects, Sequence) and not isinstance(objects, str) else ()
    if not objs or not all(isinstance(o, str) and o for o in objs):
        raise ConfigurationError(
            f"must be a non-empty sequence of names, got {objects!r}", argument="objects"
        )
    if len(set(objs)) != len(objs):
        raise ConfigurationError(f"names must be unique, got {objs!r}", argument="objects")
    return objs


@dataclass(frozen=True)
class RobotsDrive:
    """The robots' size, drive and time step: :class:`RobotsEmbodiment`'s keyword arguments
    ``robot_size``, ``max_wheel_speed``, ``wheel_base``, ``control_dt`` and ``substeps``
    (documented there), with their defaults; checked by the embodiment."""

    robot_size: float = 0.04
    max_wheel_speed: float = 0.15
    wheel_base: float = 0.035
    control_dt: float = 0.05
    substeps: int = 5


class RobotsEmbodiment(Embodiment):
    """One differential-drive robot per demonstrated object (report 9.4.1).

    Args:
        objects: robot names, one per demonstrated object (report order).
        workspace: the table (default 0.5 m x 0.5 m).
        robot_size: side of the square robots, in ``[0.01, 0.25]`` m.
        max_wheel_speed: wheel speed at action 1, in ``(0, 2]`` m/s.
        wheel_base: distance between the two wheels, in ``[0.005, 0.5]`` m.
        control_dt: simulated seconds per :meth:`step`, in ``[0.001, 1]``.
        substeps: pymunk steps per :meth:`step`, an integer in ``[1, 1000]``.
        match_orientation: turn on the spot at sub-goal way-points to the
            commanded angle; adds ``"orientation"`` to :attr:`aspects`.
        synchronised: default mode of :meth:`commands` (report 10: the robots
            wait for one another at every sub-goal).
        trail_length: number of steps of trail kept per robot (a ring buffer),
            an integer in ``[2, 1_000_000]``.

    Every argument but ``objects`` and ``workspace`` is keyword-only; ``robot_size``
    to ``substeps`` travel as one :class:`RobotsDrive`.

    Attributes:
        step_count: :meth:`step` calls since the last :meth:`reset` (restored by
            :meth:`set_state`); the time stamp of each trail entry.
        space: the pymunk space (rebuilt by :meth:`reset` and :meth:`set_state`).

    Raises:
        ConfigurationError: on an invalid argument, or when one substep at full
            speed would move a robot more than a quarter of its size (tunnelling).
    """

    name = "robots"
    #: the robots drive around one another (:attr:`Embodiment.blocked_move_policy`)
    blocked_move_policy = "plan"
    #: without ``match_orientation`` the robots match displacement only
    aspects = frozenset({"displacement"})
    #: drawn as circles in the recipe figures
    plot_style = "robots"
    #: effect keys in the robot's own frame by default
    effect_frame = "imitator"

    def __init__(
        self,
        objects: Sequence[str] = ("red", "green", "blue"),
        workspace: Workspace | None = None,
        *,
        match_orientation: bool = False,
        synchronised: bool = True,
        trail_length: int = 4096,
        **drive: Any,
    ) -> None:
        """See the class docstring's Args; ``drive`` holds the robots' numbers (:class:`RobotsDrive`)."""
        d = resolve_options(f"{type(self).__name__}.__init__", RobotsDrive, None, drive)
        robot_size, max_wheel_speed, wheel_base = d.robot_size, d.max_wheel_speed, d.wheel_base
        control_dt, substeps = d.control_dt, d.substeps
        objs = _checked_names(objects)
        robot_size = check_range(robot_size, "robot_size", 0.01, 0.25, unit="m")
        max_wheel_speed = check_range(max_wheel_speed, "max_wheel_speed", 0.0, 2.0, unit="m/s",
                                      low_open=True)
        wheel_base = check_range(wheel_base, "wheel_base", 0.005, 0.5, unit="m")
        control_dt = check_range(control_dt, "control_dt", 0.001, 1.0, unit="s")
        substeps = check_range(substeps, "substeps", 1, MAX_SUBSTEPS, integer=True)
        trail_length = check_range(trail_length, "trail_length", 2, MAX_TRAIL_LENGTH, integer=True)
        match_orientation = check_flag(match_orientation, "match_orientation")
        synchronised = check_flag(synchronised, "synchronised")
        if workspace is not None and not isinstance(workspace, Workspace):
            raise ConfigurationError(
                f"must be a Workspace or None, got {type(workspace).__name__}", argument="workspace"
            )
        self.workspace = workspace if workspace is not None else Workspace()
        self.objects = objs
        self.robot_size = float(robot_size)
        if self.robot_size * 2 > min(self.workspace.width, self.workspace.height):
            raise ConfigurationError(
                f"robots of {robot_size} m do not fit on the {self.workspace.width:g} m x "
                f"{self.workspace.height:g} m table",
                argument="robot_size",
            )
        self.max_wheel_speed = float(max_wheel_speed)
        self.wheel_base = float(wheel_base)
        self.control_dt = float(control_dt)
        self.substeps = substeps
        self.match_orientation = bool(match_orientation)
        self.synchronised = bool(synchronised)
        self.aspects = (
            frozenset({"displacement", "orientation"})
            if self.match_orientation
            else frozenset({"displacement"})
        )
        self._h = self.control_dt / substeps
        step_travel = self.max_wheel_speed * self._h
        if step_travel > 0.25 * self.robot_size:
            raise ConfigurationError(
                f"one substep at full speed moves {step_travel * 1e3:.1f} mm, more than a "
                f"quarter of the robot ({self.robot_size * 250:.1f} mm): robots could tunnel; "
                "raise substeps or lower control_dt",
                argument="substeps",
            )
        self._n = len(objs)
        self._omega_scale = self.max_wheel_speed / self.wheel_base
        self._max_omega = 2.0 * self._omega_scale
        #: per-robot physical properties (see :meth:`physical_properties`)
        self._masses = [ROBOT_MASS] * self._n
        self._wheel_friction = [WHEEL_FRICTION] * self._n
        self._body_friction = [BODY_FRICTION] * self._n
        self._update_drive()
        # per-substep heading offsets (see module docstring): middle of the substep
        # in which the velocity set before substep j acts.
        self._phase = [(j + 1.5) * self._h for j in range(substeps)]
        self._trail_length = trail_length
        self._trail = np.zeros((trail_length, 2 * self._n), dtype=np.float64)
        self._trail_steps = np.zeros(trail_length, dtype=np.int64)
        self._trail_count = 0
        self.step_count = 0
        self._setup_bounds()
        w, h = self.workspace.width, self.workspace.height
        # default placement: spread along the table's middle row
        xs = (np.arange(self._n) + 0.5) * (w / self._n)
        start = np.stack([xs, np.full(self._n, h / 2), np.zeros(self._n)], axis=1)
        self._build(start[:, :2], start[:, 2], np.zeros((self._n, 2)), np.zeros(self._n))
        self._clear_trail()
        _LIVE.add(self)

    def _release(self) -> None:
        """Drop the pymunk space and bodies (at interpreter exit; the embodiment is unusable after)."""
        for name in ("space", "_bodies", "_sp", "_bp"):
            self.__dict__.pop(name, None)

    # -- physics ---------------------------------------------------------
    def _setup_bounds(self) -> None:
        """The action bounds (wheel fractions) and the proprioception's bounds."""
        low = np.full(2 * self._n, -1.0, dtype=np.float32)
        self._action_low = low
        self._action_high = -low
        w, h = self.workspace.width, self.workspace.height
        vbound = 2.0 * self.max_wheel_speed
        per_low = [0.0, 0.0, -math.pi, -vbound, -vbound, -self._max_omega]
        per_high = [w, h, math.pi, vbound, vbound, self._max_omega]
        self._prop_low = np.array(per_low * self._n, dtype=np.float64)
        self._prop_high = np.array(per_high * self._n, dtype=np.float64)

    def _build(
        self,
        positions: NDArray[np.float64],
        angles: NDArray[np.float64],
        velocities: NDArray[np.float64],
        angular_velocities: NDArray[np.float64],
    ) -> None:
        """(Re)create the pymunk space deterministically from body states."""
        space = pymunk.Space()
        space.damping = 1.0
        space.gravity = (0.0, 0.0)
        space.collision_slop = COLLISION_SLOP
        space.iterations = 10
        w, h, r = self.workspace.width, self.workspace.height, WALL_RADIUS
        for a, b in (
            ((-r, -r), (w + r, -r)),
            ((w + r, -r), (w + r, h + r)),
            ((w + r, h + r), (-r, h + r)),
            ((-r, h + r), (-r, -r)),
        ):
            seg = pymunk.Segment(space.static_body, a, b, r)
            seg.friction = BODY_FRICTION
            seg.elasticity = 0.0
            space.add(seg)
        bodies: list[pymunk.Body] = []
        size = (self.robot_size, self.robot_size)
        for i in range(self._n):
            body = pymunk.Body(self._masses[i], math.inf)
            body.position = (float(positions[i, 0]), float(positions[i, 1]))
            body.angle = float(angles[i])
            body.velocity = (float(velocities[i, 0]), float(velocities[i, 1]))
            body.angular_velocity = float(angular_velocities[i])
            shape = pymunk.Poly.create_box(body, size, 0.0)
            shape.friction = self._body_friction[i]
            shape.elasticity = 0.0
            space.add(body, shape)
            bodies.append(body)
        self.space = space
        self._bodies = bodies
        if _FAST:
            self._sp: Any = space._space
            self._bp: list[Any] = [b._body for b in bodies]
            self._f_step: Any = _cp.cpSpaceStep
            self._f_set_f: Any = _cp.cpBodySetForce
            self._f_vel: Any = _cp.cpBodyGetVelocity
            self._f_set_w: Any = _cp.cpBodySetAngularVelocity
            self._f_pos: Any = _cp.cpBodyGetPosition
            self._f_angle: Any = _cp.cpBodyGetAngle
        else:  # pragma: no cover
            self._sp = space
            self._bp = list(bodies)
            self._f_step = pymunk.Space.step
            self._f_set_f = _set_force
            self._f_vel = _get_velocity
            self._f_set_w = _set_angular_velocity
            self._f_pos = _get_position
            self._f_angle = _get_angle
        self._last_omega = [float(v) for v in angular_velocities]
        self._read_poses()
        self._fresh = False

    def _read_poses(self) -> None:
        """Cache poses, positions and the proprioceptive state after a step (read once)."""
        flat: list[float] = []
        xy: list[float] = []
        prop: list[float] = []
        get_pos, get_angle, get_v = self._f_pos, self._f_angle, self._f_vel
        omegas = getattr(self, "_last_omega", None)
        for i, ptr in enumerate(self._bp):
            pos = get_pos(ptr)
            x = pos.x
            y = pos.y
            angle = get_angle(ptr)
            flat += (x, y, angle)
            xy += (x, y)
            vel = get_v(ptr)
            w = omegas[i] if omegas is not None else self._bodies[i].angular_velocity
            prop += (x, y, _wrap(angle), vel.x, vel.y, w)
        self._pose_flat = flat
        self._xy_flat = xy
        self._prop_flat = prop

    def _clear_trail(self) -> None:
        self._trail_count = 0
        self._record_trail()

    def _record_trail(self) -> None:
        idx = self._trail_count % self._trail_length
        self._trail[idx] = self._xy_flat
        self._trail_steps[idx] = self.step_count
        self._trail_count += 1

    @property
    def planning_footprints(self) -> NDArray[np.float64]:
        """``(N, 2)`` the squares the analytic fallback plans a robot's moves with
        (:func:`alice_gym.core.rearrange.rearrange`): a robot turns to face where it drives,
        so it sweeps its circumscribed circle; its diagonal plus :data:`PLANNING_CLEARANCE`."""
        side = self.robot_size * math.sqrt(2.0) + PLANNING_CLEARANCE
        return np.full((len(self.objects), 2), side)

    @property
    def bodies(self) -> tuple[pymunk.Body, ...]:
        """The robots' pymunk bodies (for inspection; rebuilt by reset and set_state)."""
        return tuple(self._bodies)

    # -- physical properties (the environments' TestFootprint and TestDynamics variants) --
    #: Keys of :meth:`physical_properties`.
    PROPERTY_KEYS = ("size", "masses", "wheel_friction", "body_friction")

    def _update_drive(self) -> None:
        """Per-robot drive constants of :meth:`step` from the masses and wheel frictions."""
        h = self._h
        self._gains = [m / h for m in self._masses]
        self._dv_max = [(mu * m * GRAVITY) / (m / h)
                        for m, mu in zip(self._masses, self._wheel_friction)]
        self._dv_max2 = [d * d for d in self._dv_max]

    def physical_properties(self) -> dict[str, NDArray[np.float64]]:
        """The robots' physical properties (new arrays).

        ``size`` (shape ``()``): the side of every robot (m); ``masses``
        ``(N,)`` (kg, default 0.1); ``wheel_friction`` ``(N,)``: the wheels'
        grip ``mu`` (traction ``mu m g``, default 0.8); ``body_friction``
        ``(N,)``: Coulomb friction of the robot's body against other robots and
        the table's edges (pymunk multiplies the two shapes', default 0.3).
        """
        return {"size": np.array(self.robot_size, dtype=np.float64),
                "masses": np.array(self._masses, dtype=np.float64),
                "wheel_friction": np.array(self._wheel_friction, dtype=np.float64),
                "body_friction": np.array(self._body_friction, dtype=np.float64)}

    def check_physical_properties(self, properties: Any, argument: str = "properties"
                                  ) -> dict[str, NDArray[np.float64]]:
        """``properties`` (as :meth:`physical_properties` gives them) checked, as new arrays.

        Valid: ``size`` in ``[0.01, 0.25]`` m, at most half the table's shorter
        side and at least four times one substep's travel at full speed (no
        tunnelling); masses in ``(0, 100]`` kg; frictions in ``[0, 10]``.

        Raises:
            InputError: naming ``argument``: a missing key, another shape, a
                non-finite value or one out of range.
        """
        what = "robots' physical properties"
        snapshot_keys(properties, self.PROPERTY_KEYS, what, argument)
        n = self._n
        out = {key: finite_array(properties[key], () if key == "size" else (n,), argument,
                                 prefix=f"{key!r} ") for key in self.PROPERTY_KEYS}
        size = float(out["size"])
        w, h = self.workspace.width, self.workspace.height
        lowest = max(0.01, 4.0 * self.max_wheel_speed * self._h)
        highest = min(0.25, 0.5 * min(w, h))
        if not lowest <= size <= highest:
            raise InputError(f"'size' must be in [{lowest:g}, {highest:g}] m (on this table, "
                             f"without tunnelling), got {size:g}", argument=argument)
        check_masses_and_frictions(out, ("wheel_friction", "body_friction"), argument)
        return out

    def set_physical_properties(self, properties: Any) -> None:
        """Give the robots ``properties`` (see :meth:`physical_properties`), keeping their state.

        The space is rebuilt from the current body states when anything
        changes (as :meth:`set_state` does); equal properties change nothing.

        Raises:
            InputError: see :meth:`check_physical_properties`; nothing changes then.
        """
        p = self.check_physical_properties(properties)
        current = self.physical_properties()
        if all(np.array_equal(p[k], current[k]) for k in self.PROPERTY_KEYS):
            return
        self.robot_size = float(p["size"])
        self._masses = p["masses"].tolist()
        self._wheel_friction = p["wheel_friction"].tolist()
        self._body_friction = p["body_friction"].tolist()
        self._update_drive()
        self._restore_bodies(self._body_arrays())

    # -- Embodiment interface ------------------------------------------
    @property
    def action_low(self) -> NDArray[np.float32]:
        """``-1`` for every wheel."""
        return self._action_low.copy()

    @property
    def action_high(self) -> NDArray[np.float32]:
        """``+1`` for every wheel."""
        return self._action_high.copy()

    def check_metrics_aspects(self, uses_angle: bool) -> None:
        """Raise :class:`ConfigurationError` if an angular metric is asked for but cannot be met.

        Args:
            uses_angle: True when any object's metric has an angular aspect
                (rotation, orientation, ...).
        """
        if uses_angle and not self.match_orientation:
            raise ConfigurationError(_ANGLE_REJECTION, argument="metrics")

    def check_aspects(self, aspects: Iterable[str]) -> None:
        """Raise :class:`ConfigurationError` for an aspect the robots cannot match."""
        wanted = set(aspects)
        unknown = wanted - {"displacement", "orientation"}
        if unknown:
            raise ConfigurationError(
                f"unknown aspect(s) {sorted(unknown)!r}; valid: "
                f"{choices_text(['displacement', 'orientation'])}",
                argument="aspects",
            )
        self.check_metrics_aspects("orientation" in wanted)

    def reset(self, poses: NDArray[np.float64]) -> None:
        """Place the robots at ``poses`` ``(N, 3)`` at rest, rebuild the space, clear the trails.

        Raises:
            ConfigurationError: wrong shape, non-finite values, or a robot off the table.
        """
        p = np.asarray(poses, dtype=np.float64)
        if p.shape != (self._n, 3):
            raise ConfigurationError(
                f"must have shape ({self._n}, 3), got {p.shape}", argument="poses"
            )
        if not np.all(np.isfinite(p)):
            raise ConfigurationError("must be finite", argument="poses")
        half = self.robot_size / 2
        w, h = self.workspace.width, self.workspace.height
        for i, name in enumerate(self.objects):
            if not (half <= p[i, 0] <= w - half and half <= p[i, 1] <= h - half):
                raise ConfigurationError(
                    f"robot {name!r} at ({p[i, 0]:.4f}, {p[i, 1]:.4f}) m does not fit on the "
                    f"{w:g} m x {h:g} m table (its centre must keep {half:g} m from the edges)",
                    argument="poses",
                )
        self.step_count = 0
        self._build(p[:, :2], p[:, 2], np.zeros((self._n, 2)), np.zeros(self._n))
        self._clear_trail()

    def step(self, action: NDArray[np.floating[Any]]) -> None:
        """Drive every robot for ``control_dt`` with the wheel speeds in ``action`` ``(2N,)``.

        Values are clipped to ``[-1, 1]`` (the wheel-speed limit).
        """
        a = action.tolist() if getattr(action, "ndim", 0) == 1 else np.ravel(action).tolist()
        n = self._n
        if len(a) != 2 * n:
            raise ConfigurationError(
                f"must have {2 * n} wheel speeds, got {len(a)}", argument="action"
            )
        vmax = self.max_wheel_speed
        oscale = self._omega_scale
        bp = self._bp
        last_omega = self._last_omega
        set_w = self._f_set_w
        pose = self._pose_flat
        speeds = [0.0] * n
        omegas = [0.0] * n
        for i in range(n):
            left = a[2 * i]
            right = a[2 * i + 1]
            left = -1.0 if left < -1.0 else (1.0 if left > 1.0 else left)
            right = -1.0 if right < -1.0 else (1.0 if right > 1.0 else right)
            speeds[i] = 0.5 * (left + right) * vmax
            omega = (right - left) * oscale
            omegas[i] = omega
            if omega != last_omega[i]:
                set_w(bp[i], omega)
                last_omega[i] = omega
        get_v = self._f_vel
        set_f = self._f_set_f
        cos, sin = math.cos, math.sin
        space_step, sp = self._f_step, self._sp
        h = self._h
        # per robot: the force that changes the velocity by dv in one substep is m dv / h
        # (gains); traction mu m g caps dv at dv_max (see _update_drive)
        gains, dv_maxs, dv_max2s = self._gains, self._dv_max, self._dv_max2
        sqrt = math.sqrt
        bases = [pose[3 * i + 2] for i in range(n)]
        for phase in self._phase:
            for i in range(n):
                ptr = bp[i]
                vel = get_v(ptr)
                v = speeds[i]
                if v == 0.0:
                    dx = -vel.x
                    dy = -vel.y
                else:
                    # heading at the end of the last step (pose cache) + turn so far
                    th = bases[i] + omegas[i] * phase
                    dx = v * cos(th) - vel.x
                    dy = v * sin(th) - vel.y
                d2 = dx * dx + dy * dy
                if d2 == 0.0:
                    continue
                if d2 > dv_max2s[i]:
                    scale = dv_maxs[i] / sqrt(d2)
                    dx *= scale
                    dy *= scale
                gain = gains[i]
                set_f(ptr, (dx * gain, dy * gain))
            space_step(sp, h)
        self.step_count += 1
        self._read_poses()
        self._fresh = True  # fault() may use the state just read
        self._record_trail()

    def rollout(self, actions: NDArray[np.floating[Any]]) -> NDArray[np.float64]:
        """:meth:`step` through ``(L, 2N)`` actions; ``(L, N, 3)`` poses after each.

        The same numbers as ``step`` + :meth:`object_poses` per action, read from
        the pose cache that ``step`` fills, without an array per step.
        """
        seq = np.asarray(actions)
        rows: list[list[float]] = []
        for t in range(seq.shape[0]):
            self.step(seq[t])
            rows.append(self._pose_flat)
        n = self._n
        out = np.array(rows, dtype=np.float64).reshape(len(rows), n, 3)
        if rows:
            out[:, :, 2] = np.array([_wrap(a) for a in out[:, :, 2].ravel().tolist()]
                                    ).reshape(len(rows), n)
        return out

    def object_poses(self) -> NDArray[np.float64]:
        """``(N, 3)`` robot poses, angles wrapped to (-pi, pi]."""
        p = np.array(self._pose_flat, dtype=np.float64).reshape(self._n, 3)
        p[:, 2] = [_wrap(t) for t in p[:, 2].tolist()]
        return p

    def proprioception(self) -> NDArray[np.float64]:
        """Per robot ``x, y, theta, vx, vy, omega`` (flat ``(6N,)``), clipped to the bounds."""
        arr = np.array(self._prop_flat, dtype=np.float64)
        return np.clip(arr, self._prop_low, self._prop_high)

    @property
    def proprioception_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Table extent, (-pi, pi], +-2 x max wheel speed and +-(2 v_max / wheel_base)."""
        return self._prop_low.copy(), self._prop_high.copy()

    def _body_arrays(self) -> dict[str, NDArray[np.float64]]:
        pos = np.array([tuple(b.position) for b in self._bodies], dtype=np.float64)
        vel = np.array([tuple(b.velocity) for b in self._bodies], dtype=np.float64)
        return {
            "positions": pos.reshape(self._n, 2),
            "angles": np.array([b.angle for b in self._bodies], dtype=np.float64),
            "velocities": vel.reshape(self._n, 2),
            "angular_velocities": np.array(
                [b.angular_velocity for b in self._bodies], dtype=np.float64
            ),
        }

    def get_state(self, *, canonicalise: bool = True) -> dict[str, Any]:
        """A snapshot of every body, the trails and the step counter.

        Args:
            canonicalise: also rebuild the live space from the snapshot (drops
                pymunk's unreadable solver caches), so that continuing from here
                is bit-identical to continuing after :meth:`set_state` of the
                result.  With False the live simulation is untouched and the
                continuations agree only to rounding error while contacts are active.
        """
        state: dict[str, Any] = self._body_arrays()
        state.update(
            {
                "objects": list(self.objects),
                "step_count": int(self.step_count),
                "trail": self._trail.copy(),
                "trail_steps": self._trail_steps.copy(),
                "trail_count": int(self._trail_count),
            }
        )
        if canonicalise:
            self._restore_bodies(state)
        return state

    def _restore_bodies(self, state: dict[str, Any]) -> None:
        self._build(
            np.asarray(state["positions"], dtype=np.float64),
            np.asarray(state["angles"], dtype=np.float64),
            np.asarray(state["velocities"], dtype=np.float64),
            np.asarray(state["angular_velocities"], dtype=np.float64),
        )

    _STATE_KEYS = ("objects", "positions", "angles", "velocities", "angular_velocities",
                   "step_count", "trail", "trail_steps", "trail_count")

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` snapshot by rebuilding the space deterministically.

        Every field is checked before anything changes.

        Raises:
            InputError: not a mapping with every key of :meth:`get_state`, a
                snapshot of other robots, an array of another shape, a NaN or
                infinite entry, or a negative counter.
        """
        what = "robots embodiment"
        snapshot_keys(state, self._STATE_KEYS, what)
        objects = state["objects"]
        if not isinstance(objects, (list, tuple)) or list(objects) != list(self.objects):
            raise InputError(
                f"snapshot is of robots {objects!r:.80}, this embodiment has "
                f"{list(self.objects)!r}",
                argument="state",
            )
        n = self._n
        bodies = {
            "positions": snapshot_array(state, "positions", (n, 2), what),
            "angles": snapshot_array(state, "angles", (n,), what),
            "velocities": snapshot_array(state, "velocities", (n, 2), what),
            "angular_velocities": snapshot_array(state, "angular_velocities", (n,), what),
        }
        trail = snapshot_array(state, "trail", self._trail.shape, what)
        trail_steps = snapshot_array(state, "trail_steps", self._trail_steps.shape, what,
                                     integer=True)
        big = 2**62
        step_count = snapshot_int(state, "step_count", 0, big, what)
        trail_count = snapshot_int(state, "trail_count", 0, big, what)
        self._restore_bodies(bodies)
        self.step_count = step_count
        self._trail[...] = trail
        self._trail_steps[...] = trail_steps
        self._trail_count = trail_count

    def fault(self) -> str | None:
        """A non-finite robot state, or a robot centre through a table edge (tunnelling)."""
        w, h = self.workspace.width, self.workspace.height
        lo = self.robot_size / 2 - TUNNEL_TOLERANCE
        if not self._fresh:  # re-read the live state: it may have been changed from outside
            self._read_poses()
        self._fresh = False
        prop = self._prop_flat
        if all(math.isfinite(v) for v in prop) and all(
            lo <= prop[6 * i] <= w - lo and lo <= prop[6 * i + 1] <= h - lo
            for i in range(self._n)
        ):
            return None
        for i, name in enumerate(self.objects):
            x, y = prop[6 * i], prop[6 * i + 1]
            values = tuple(prop[6 * i : 6 * i + 6])
            if not all(math.isfinite(v) for v in values):
                return f"robot {name!r} has a non-finite state {values!r} (unstable physics)"
            if not (lo <= x <= w - lo and lo <= y <= h - lo):
                return (
                    f"robot {name!r} at ({x:.4f}, {y:.4f}) m went through the edge of the "
                    f"{w:g} m x {h:g} m table"
                )
        return None

    # -- trails and rendering --------------------------------------------
    def trails(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """``(steps (T,), positions (T, N, 2))`` of the kept trail, oldest first.

        ``steps[t]`` is :attr:`step_count` after which ``positions[t]`` was
        recorded (0 = the reset pose).  At most ``trail_length`` entries are kept.
        """
        count, length = self._trail_count, self._trail_length
        if count <= length:
            idx = np.arange(count)
        else:
            idx = (np.arange(length) + count) % length
        return self._trail_steps[idx].copy(), self._trail[idx].reshape(-1, self._n, 2).copy()

    def render(self, width: int = 480, height: int = 480) -> NDArray[np.uint8]:
        """Top-down ``(height, width, 3)`` image: table, 5 cm grid, trails, robots with heading."""
        if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
            raise ConfigurationError(
                f"image size must be positive integers, got {width!r} x {height!r}",
                argument="width",
            )
        tw, th = self.workspace.width, self.workspace.height
        margin = 4
        scale = min((width - 2 * margin) / tw, (height - 2 * margin) / th)
        ox = (width - scale * tw) / 2
        oy = (height + scale * th) / 2

        def px(x: float, y: float) -> tuple[float, float]:
            return (ox + x * scale, oy - y * scale)

        img = Image.new("RGB", (width, height), (70, 70, 70))
        draw = ImageDraw.Draw(img)
        draw.rectangle([px(0, th), px(tw, 0)], fill=(236, 236, 230))
        grid = 0.05
        for k in range(int(math.floor(tw / grid + 1e-9)) + 1):
            draw.line([px(k * grid, 0), px(k * grid, th)], fill=(200, 200, 195), width=1)
        for k in range(int(math.floor(th / grid + 1e-9)) + 1):
            draw.line([px(0, k * grid), px(tw, k * grid)], fill=(200, 200, 195), width=1)
        draw.rectangle([px(0, th), px(tw, 0)], outline=(40, 40, 40), width=2)
        _, trail = self.trails()
        line_w = max(2, round(scale * 0.004))
        for i, name in enumerate(self.objects):
            col = _colour(name, i)
            pts = [px(float(x), float(y)) for x, y in trail[:, i]]
            if len(pts) >= 2:
                draw.line(pts, fill=tuple(int(0.5 * c + 0.5 * 236) for c in col), width=line_w)
        poses = self.object_poses()
        for i, name in enumerate(self.objects):
            col = _colour(name, i)
            corners = footprint_corners(poses[i], (self.robot_size, self.robot_size))
            draw.polygon([px(float(x), float(y)) for x, y in corners], fill=col, outline=(0, 0, 0))
            x, y, theta = poses[i]
            reach = 0.5 * self.robot_size
            tip = (x + reach * math.cos(theta), y + reach * math.sin(theta))
            draw.line([px(x, y), px(*tip)], fill=(255, 255, 255), width=max(1, line_w))
        return np.asarray(img, dtype=np.uint8)

    # -- action commands -----------------------------------------------
    def commands(self, recipe: Any, *, synchronised: bool | None = None) -> dict[str, Any]:
        """Way-point lists per robot for a :class:`~alice_gym.core.recipe.Recipe` (report 9.4.1).

        One way-point per recipe path way-point; the final way-point of each
        sub-goal is the recipe's achieved pose (appended if the path does not
        end there).  Robots that stay still get duplicate way-points (report
        footnote 14).  ``theta`` is the achieved angle at each sub-goal's final
        way-point when ``match_orientation`` is on, else None.

        Args:
            recipe: the recipe; its objects must be this embodiment's robots.
            synchronised: override the constructor's mode.
        """
        objects = tuple(getattr(recipe, "objects", ()))
        if set(objects) != set(self.objects) or len(objects) != len(self.objects):
            raise ConfigurationError(
                f"recipe is for objects {list(objects)!r}, the robots are "
                f"{list(self.objects)!r}",
                argument="recipe",
            )
        achieved = np.asarray(recipe.achieved, dtype=np.float64)
        robots: dict[str, list[dict[str, Any]]] = {}
        for name in self.objects:
            i = objects.index(name)
            wps: list[dict[str, Any]] = []
            for k in range(achieved.shape[0]):
                goal = achieved[k, i]
                path = np.asarray(recipe.paths[k][i], dtype=np.float64).reshape(-1, 3)
                pts = [[float(p[0]), float(p[1])] for p in path]
                if pts and math.hypot(pts[-1][0] - goal[0], pts[-1][1] - goal[1]) < 1e-9:
                    pts[-1] = [float(goal[0]), float(goal[1])]
                else:
                    pts.append([float(goal[0]), float(goal[1])])
                for j, xy in enumerate(pts):
                    last = j == len(pts) - 1
                    theta = _wrap(float(goal[2])) if (last and self.match_orientation) else None
                    wps.append({"subgoal": k, "xy": xy, "theta": theta})
            robots[name] = wps
        return {
            "platform": "robots",
            "synchronised": self.synchronised if synchronised is None else bool(synchronised),
            "robots": robots,
        }

    def controller(self, commands: dict[str, Any]) -> RobotsController:
        """A go-to-goal :class:`RobotsController` executing ``commands``."""
        return RobotsController(commands, self)


class _Waypoint:
    __slots__ = ("subgoal", "x", "y", "theta", "final")

    def __init__(self, subgoal: int, x: float, y: float, theta: float | None, final: bool):
        self.subgoal = subgoal
        self.x = x
        self.y = y
        self.theta = theta
        self.final = final


class RobotsController(ScriptedController):
    """Go-to-goal way-point following for every robot, with synchronisation and yielding.

    Each robot turns toward its next way-point, drives there in a straight
    line with proportional heading correction (forwards or backwards,
    whichever needs less turning), slows down near it, and counts it reached
    within :data:`REACH_TOLERANCE`.  A way-point with a ``theta`` is then
    matched by turning on the spot to within :data:`ORIENTATION_TOLERANCE`.

    In synchronised mode (the report's experiments) no robot starts sub-goal
    ``k + 1`` before every robot has reached its final way-point of sub-goal
    ``k``; otherwise each robot runs through its own list.

    Yielding: a robot whose straight path is blocked by a moving robot waits
    for it; one blocked by a robot that is standing still (finished, or
    itself waiting for this one and of higher priority, i.e. earlier in the
    object order) drives around it on a side lane.  A robot whose way-point
    is occupied waits.  After ``max_steps`` actions the controller gives up
    (:attr:`failure` says why).

    Args:
        commands: the dictionary of :meth:`RobotsEmbodiment.commands`.
        embodiment: the robots that execute them.
        max_steps: None (from the way-points' path length) or an integer in
            ``[1, 10^9]``.
        reverse: whether a robot may drive backwards (a bool).

    Attributes:
        events: ``(step, robot, subgoal, "start" | "finish")`` in order;
            ``step`` is the embodiment's ``step_count`` when it happened.
        reached: ``(K, N, 3)`` poses at which each robot finished each
            sub-goal (NaN until then).
        failure: None, or why the controller stopped early.
    """

    def __init__(
        self,
        commands: dict[str, Any],
        embodiment: RobotsEmbodiment,
        *,
        max_steps: int | None = None,
        reverse: bool = True,
    ) -> None:
        if not isinstance(commands, dict) or commands.get("platform") != "robots":
            raise ConfigurationError(
                "commands must be a dict with platform 'robots'", argument="commands"
            )
        robots = commands.get("robots")
        objects = embodiment.objects
        if not isinstance(robots, dict) or set(robots) != set(objects):
            got = sorted(robots) if isinstance(robots, dict) else robots
            raise ConfigurationError(
                f"commands must list way-points for robots {choices_text(objects)}, got {got!r}",
                argument="commands",
            )
        self.synchronised = bool(commands.get("synchronised", True))
        self._emb = embodiment
        self._n = len(objects)
        self._wps: list[list[_Waypoint]] = []
        n_sub = 0
        for name in objects:
            raw = robots[name]
            wps: list[_Waypoint] = []
            for j, entry in enumerate(raw):
                try:
                    k = int(entry["subgoal"])
                    x, y = (float(v) for v in entry["xy"])
                    theta = entry.get("theta")
                    theta = None if theta is None else float(theta)
                except (KeyError, TypeError, ValueError) as exc:
                    raise ConfigurationError(
                        f"robot {name!r} way-point {j} is malformed: {exc}", argument="commands"
                    ) from exc
                if wps and k < wps[-1].subgoal:
                    raise ConfigurationError(
                        f"robot {name!r} way-point {j}: sub-goals must not decrease",
                        argument="commands",
                    )
                wps.append(_Waypoint(k, x, y, theta, False))
            for j, wp in enumerate(wps):
                wp.final = j == len(wps) - 1 or wps[j + 1].subgoal != wp.subgoal
            self._wps.append(wps)
            if wps:
                n_sub = max(n_sub, wps[-1].subgoal + 1)
        self.n_subgoals = n_sub
        e = embodiment
        self._vmax = e.max_wheel_speed
        self._half_base = e.wheel_base / 2
        self._max_omega = 2 * e.max_wheel_speed / e.wheel_base
        self._dt = e.control_dt
        self._clearance = e.robot_size * math.sqrt(2.0) + 0.002
        self._lane = self._clearance + 0.004
        if max_steps is not None:
            max_steps = check_range(max_steps, "max_steps", 1, 10**9, integer=True)
        self._reverse = check_flag(reverse, "reverse")
        if max_steps is None:
            length = 0.0
            for wps in self._wps:
                total, prev = 0.0, None
                for wp in wps:
                    if prev is not None:
                        total += math.hypot(wp.x - prev.x, wp.y - prev.y)
                    prev = wp
                length = max(length, total)
            count = max((len(w) for w in self._wps), default=0)
            max_steps = int(10 * length / (self._vmax * self._dt)) + 40 * count + 1000
        self.max_steps = int(max_steps)
        self.reset()

    def reset(self) -> None:
        """Restart from the first command."""
        n = self._n
        self._idx = [0] * n
        self._turned = [False] * n
        self._detour: list[list[tuple[float, float]]] = [[] for _ in range(n)]
        self._ignore: list[int | None] = [None] * n
        self._status = ["hold"] * n
        self._blocker: list[int | None] = [None] * n
        self._wait_count = [0] * n
        self._started = [-1] * n
        self._current = 0
        self._ticks = 0
        self._done = self.n_subgoals == 0
        self.failure: str | None = None
        self.events: list[tuple[int, int, int, str]] = []
        self.reached = np.full((self.n_subgoals, n, 3), np.nan)

    @property
    def done(self) -> bool:
        """True once every command has been executed (or the controller gave up)."""
        return self._done

    @property
    def current_subgoal(self) -> int:
        """The sub-goal the robots work on (synchronised mode), K when finished."""
        return self._current

    def _active(self, i: int) -> _Waypoint | None:
        """Robot ``i``'s next way-point, or None if it must hold."""
        wps = self._wps[i]
        if self._idx[i] >= len(wps):
            return None
        wp = wps[self._idx[i]]
        if self.synchronised and wp.subgoal > self._current:
            return None
        return wp

    def act(self, embodiment: Embodiment) -> NDArray[np.float32] | None:
        """Wheel speeds for the next step, or None when every robot has finished."""
        if self._done:
            return None
        n = self._n
        step = int(getattr(embodiment, "step_count", self._ticks))
        poses = embodiment.object_poses()
        p = poses.tolist()
        action = [0.0] * (2 * n)
        for i in range(n):
            self._pass_reached(i, p[i], step)
        if self.synchronised:
            self._next_subgoal(step)
        if self._stopped():
            return None
        self._ticks += 1
        prev_status = list(self._status)
        prev_blocker = list(self._blocker)
        for i in range(n):
            self._steer(i, p, prev_status, prev_blocker, action)
        return np.asarray(action, dtype=np.float32)

    def _pass_reached(self, i: int, pose: list[float], step: int) -> None:
        """Advance robot ``i`` (at ``pose``) past the way-points (and detour points) it has
        reached, recording the sub-goals it starts and finishes."""
        while True:
            wp = self._active(i)
            if wp is None:
                break
            if self._started[i] < wp.subgoal:
                self._started[i] = wp.subgoal
                self.events.append((step, i, wp.subgoal, "start"))
            x, y, th = pose
            if self._detour[i]:
                dx_, dy_ = self._detour[i][0]
                if math.hypot(dx_ - x, dy_ - y) < 2.5 * REACH_TOLERANCE:
                    self._detour[i].pop(0)
                    if not self._detour[i]:
                        self._ignore[i] = None
                    continue
                break
            if math.hypot(wp.x - x, wp.y - y) >= REACH_TOLERANCE:
                break
            if wp.theta is not None and not self._turned[i]:
                if abs(_wrap(wp.theta - th)) > ORIENTATION_TOLERANCE:
                    break
            self._turned[i] = False
            if wp.final:
                self.reached[wp.subgoal, i] = pose
                self.events.append((step, i, wp.subgoal, "finish"))
            self._idx[i] += 1

    def _next_subgoal(self, step: int) -> None:
        """Synchronised mode: move on to the next sub-goal once no robot has a way-point of
        the current one left; the robots with a way-point of the new one start it."""
        n = self._n
        while self._current < self.n_subgoals and all(
            self._idx[i] >= len(self._wps[i])
            or self._wps[i][self._idx[i]].subgoal > self._current
            for i in range(n)
        ):
            self._current += 1
        if self._current < self.n_subgoals:
            # robots whose next way-point belongs to the new sub-goal start now
            for i in range(n):
                wp = self._active(i)
                if wp is not None and self._started[i] < wp.subgoal:
                    self._started[i] = wp.subgoal
                    self.events.append((step, i, wp.subgoal, "start"))

    def _stopped(self) -> bool:
        """Whether the controller is done: every robot finished, or it gives up after
        :attr:`max_steps` actions (:attr:`failure` says why)."""
        n = self._n
        if all(self._idx[i] >= len(self._wps[i]) for i in range(n)):
            self._current = self.n_subgoals
            self._done = True
            return True
        if self._ticks >= self.max_steps:
            self._done = True
            self.failure = (
                f"gave up after {self._ticks} steps at sub-goal {self._current} "
                f"(robots stuck or blocked)"
            )
            return True
        return False

    def _steer(self, i: int, p: list[list[float]], prev_status: list[str],
               prev_blocker: list[int | None], action: list[float]) -> None:
        """Robot ``i``'s wheel speeds in ``action``: hold, turn on its way-point, wait for or
        drive around a robot in its way, or drive (``p``: every robot's pose; ``prev_*``:
        the statuses and blockers of the previous step)."""
        wp = self._active(i)
        self._blocker[i] = None
        if wp is None:
            self._status[i] = "hold"
            return
        x, y, th = p[i]
        if self._detour[i]:
            tx, ty = self._detour[i][0]
        else:
            tx, ty = wp.x, wp.y
        d = math.hypot(tx - x, ty - y)
        if d < REACH_TOLERANCE and not self._detour[i]:
            # on the way-point: turn on the spot to the commanded angle (if any);
            # it is marked reached at the next call
            err = 0.0 if wp.theta is None else _wrap(wp.theta - th)
            omega = max(-self._max_omega, min(self._max_omega, 0.5 * err / self._dt))
            self._set(action, i, 0.0, omega)
            self._status[i] = "turn"
            return
        blocker = self._blocked(i, p, x, y, tx, ty, d)
        if blocker is not None:
            self._blocker[i] = blocker
            j = blocker
            stationary = prev_status[j] in ("hold", "wait")
            mutual = prev_status[j] == "wait" and prev_blocker[j] == i
            occupied = math.hypot(p[j][0] - wp.x, p[j][1] - wp.y) < self._clearance
            self._wait_count[i] += 1
            go_around = (
                not occupied
                and not self._detour[i]
                and (
                    (stationary and not mutual)
                    or (mutual and i > j)
                    or self._wait_count[i] > 60
                )
            )
            if go_around and self._plan_detour(i, p, j, wp):
                self._wait_count[i] = 0
                tx, ty = self._detour[i][0]
                d = math.hypot(tx - x, ty - y)
            else:
                self._set(action, i, 0.0, 0.0)
                self._status[i] = "wait"
                return
        else:
            self._wait_count[i] = 0
        v, omega = self._go_to(x, y, th, tx, ty, d)
        self._set(action, i, v, omega)
        self._status[i] = "drive"

    def _set(self, action: list[float], i: int, v: float, omega: float) -> None:
        """Write wheel fractions for forward speed ``v`` and turn rate ``omega``."""
        omega = max(-self._max_omega, min(self._max_omega, omega))
        room = self._vmax - abs(omega) * self._half_base
        v = max(-room, min(room, v))
        left = (v - omega * self._half_base) / self._vmax
        right = (v + omega * self._half_base) / self._vmax
        action[2 * i] = max(-1.0, min(1.0, left))
        action[2 * i + 1] = max(-1.0, min(1.0, right))

    def _go_to(
        self, x: float, y: float, th: float, tx: float, ty: float, d: float
    ) -> tuple[float, float]:
        """Forward speed and turn rate toward ``(tx, ty)``."""
        bearing = math.atan2(ty - y, tx - x)
        err = _wrap(bearing - th)
        direction = 1.0
        if self._reverse and abs(err) > 0.5 * math.pi:
            err = _wrap(err - math.pi)
            direction = -1.0
        gain = 0.5 / self._dt
        if abs(err) > 0.3:
            return 0.0, gain * err
        v = direction * min(self._vmax, gain * d) * math.cos(err)
        return v, gain * err

    def _blocked(
        self, i: int, p: list[list[float]], x: float, y: float, tx: float, ty: float, d: float
    ) -> int | None:
        """The nearest robot in ``i``'s corridor toward ``(tx, ty)``, or None."""
        ux, uy = (tx - x) / d, (ty - y) / d
        best, best_t = None, math.inf
        reach = min(d + self._clearance, self._clearance + 0.02)
        for j in range(self._n):
            if j == i or j == self._ignore[i]:
                continue
            rx, ry = p[j][0] - x, p[j][1] - y
            t = rx * ux + ry * uy
            lat = abs(rx * uy - ry * ux)
            if 0.0 < t < reach and lat < self._clearance and t < best_t:
                best, best_t = j, t
        return best

    def _plan_detour(self, i: int, p: list[list[float]], j: int, wp: _Waypoint) -> bool:
        """Side-lane way-points that take robot ``i`` around robot ``j``; False if none fits."""
        x, y = p[i][0], p[i][1]
        d = math.hypot(wp.x - x, wp.y - y)
        ux, uy = (wp.x - x) / d, (wp.y - y) / d
        nx, ny = -uy, ux
        jx, jy = p[j][0], p[j][1]
        s_i = nx * (x - jx) + ny * (y - jy)
        t_goal = ux * (wp.x - jx) + uy * (wp.y - jy)
        ahead = max(0.0, min(self._lane, t_goal))
        e = self._emb
        lo = e.robot_size / math.sqrt(2.0) + 0.002
        hi_x, hi_y = e.workspace.width - lo, e.workspace.height - lo
        lat_j = nx * (jx - x) + ny * (jy - y)
        sides = (-1.0, 1.0) if lat_j > 0 else (1.0, -1.0)
        for side in sides:
            off = side * self._lane
            ax, ay = x + nx * (off - s_i), y + ny * (off - s_i)
            bx, by = jx + nx * off + ux * ahead, jy + ny * off + uy * ahead
            if all(lo <= px_ <= hi_x for px_ in (ax, bx)) and all(
                lo <= py_ <= hi_y for py_ in (ay, by)
            ):
                self._detour[i] = [(ax, ay), (bx, by)]
                self._ignore[i] = j
                return True
        return False


#: Embodiments alive now (their spaces are released at interpreter exit).
_LIVE: weakref.WeakSet[RobotsEmbodiment] = weakref.WeakSet()
atexit.register(_release_spaces_at_exit)
