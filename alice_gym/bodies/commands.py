"""Command-level control: one environment step executes one command of the body's own vocabulary.

The low-level action spaces (wheel speeds; Cartesian or joint increments plus
suction) are the hard track for learning.  ``control="commands"`` offers the
embodiment's *action-command layer* (DESIGN "Two levels of action") as a
Gymnasium ``Box`` instead: each :meth:`~alice_gym.bodies.env.JabberwockyEnv.step`
turns the action into one parameterised command, runs the embodiment's own
scripted controller on it until the command completes (or a step cap is hit),
and returns.  Observations, goals, rewards, success and ``info`` keep their
meaning; ``info["sim_steps"]`` says how many low-level control steps the
command took, so budgets compare across levels.

Commands are parameterised so that a wrong command is physically meaningful,
never an error, and so that a stored command sequence transfers to other
starts where the metric allows it (the ALICE library keys sequences by the
model's effect):

========================  ====================================================
robots                    per robot ``(forward, left)`` of its next way-point
                          in the robot's own frame at the command's start,
                          times ``reach`` (plus a heading change times pi with
                          ``match_orientation``); all robots drive at once and
                          the command ends when all have arrived (the report's
                          synchronised platform).  Way-points are clamped onto
                          the table; a blocked robot stops where it is stopped.
                          Transfers: displacement effects (any start and
                          heading, collisions aside), since the way-point turns
                          with the robot.
manipulator               ``(select, dx, dy, dtheta)``: pick the block
                          ``select`` names (``[-1, 1]`` split into N equal
                          bins, report order) and place it displaced by
                          ``(dx, dy)`` times ``reach`` and turned by ``dtheta``
                          times pi, relative to its pose at the pick; the arm
                          goes approach, descend, suction on, lift, carry,
                          rotate, place, release, retreat.  Place poses are
                          clamped onto the table and into the arm's reach.
                          Transfers: ``relative_displacement`` and ``rotation``
                          effects (any start, collisions aside); absolute
                          metrics (``absolute_displacement``,
                          ``orientation``) and ``relative_position`` depend on
                          the start, so a stored sequence transfers only from
                          similar starts.
========================  ====================================================

A command whose displacement and turn are negligible (below
:data:`NOOP_DISTANCE` and :data:`NOOP_ANGLE`) does nothing and takes no
simulation step.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.core.angles import wrap_angle
from alice_gym.core.errors import ConfigurationError

__all__ = [
    "CommandLayer",
    "RobotsCommandLayer",
    "ManipulatorCommandLayer",
    "make_command_layer",
    "GRASP_CLEARANCE",
    "NOOP_DISTANCE",
    "NOOP_ANGLE",
]

#: A command moving less than this (m) and turning less than :data:`NOOP_ANGLE` is a no-op.
NOOP_DISTANCE = 1e-3
#: See :data:`NOOP_DISTANCE` (rad).
NOOP_ANGLE = math.radians(0.5)
#: The cup face's height (m) above a block's top face where a pick-and-place switches the
#: suction on (the ``descend`` way-point of ``ManipulatorEmbodiment.pick_and_place_commands``).
GRASP_CLEARANCE = 0.001


class CommandLayer:
    """Maps one ``Box(-1, 1)`` action to one embodiment command and executes it.

    Args:
        embodiment: the body (its ``controller`` runs the command).
        reach: metres of displacement at action 1.
        max_sim_steps: the most low-level control steps one command may take.

    Attributes:
        dim: the action's dimension.
    """

    dim: int

    def __init__(self, embodiment: Any, reach: float, max_sim_steps: int) -> None:
        if not (isinstance(reach, (int, float)) and math.isfinite(reach) and 0 < reach <= 10):
            raise ConfigurationError(f"must be a number in (0, 10] m, got {reach!r}",
                                     argument="command_reach")
        if (isinstance(max_sim_steps, bool) or not isinstance(max_sim_steps, (int, np.integer))
                or not 1 <= max_sim_steps <= 1_000_000):
            raise ConfigurationError(f"must be an integer in 1..1000000, got {max_sim_steps!r}",
                                     argument="command_max_sim_steps")
        self.embodiment = embodiment
        self.reach = float(reach)
        self.max_sim_steps = int(max_sim_steps)

    @property
    def low(self) -> NDArray[np.float32]:
        """Lower bounds of one command action."""
        return np.full(self.dim, -1.0, dtype=np.float32)

    @property
    def high(self) -> NDArray[np.float32]:
        """Upper bounds of one command action."""
        return np.full(self.dim, 1.0, dtype=np.float32)

    def commands_for(self, action: NDArray[np.float32]) -> dict[str, Any] | None:
        """The embodiment commands for one (clipped, finite) action; None for a no-op."""
        raise NotImplementedError

    def groups(self) -> list[tuple[slice, list[int]]]:
        """``(action dimensions, object indices)`` pairs: which part of the action moves
        which objects (one group for all by default); a search may fit each apart."""
        return [(slice(0, self.dim), list(range(len(self.embodiment.objects))))]

    def categorical(self) -> list[tuple[int, list[float]]]:
        """``(dimension, values)`` of action dimensions that choose among a few values
        (none by default); a search may draw them as categories."""
        return []

    def recipe_actions(self, recipe: Any, retries: int = 3) -> Iterator[NDArray[np.float32]]:
        """The analytic imitation at command level: the commands that execute ``recipe``.

        A generator, computed lazily from the state at each command (the caller
        executes each action before asking for the next), so that each command
        is relative to where the body really is.  A command that falls short
        (a move beyond ``reach``, a blocked way-point) is repeated up to
        ``retries`` times.
        """
        raise NotImplementedError

    def _controller(self, commands: dict[str, Any]) -> Any:
        """The scripted controller that executes ``commands``."""
        return self.embodiment.controller(commands)

    def _finish(self) -> int:
        """Low-level steps after the controller is done (e.g. let the bodies come to rest)."""
        return 0

    def execute(self, action: NDArray[np.float32]) -> tuple[int, str | None]:
        """Run one command on the embodiment: ``(low-level steps taken, fault or None)``.

        The controller's actions are applied with ``embodiment.step`` until it
        finishes, a fault occurs or :attr:`max_sim_steps` is reached.
        """
        emb = self.embodiment
        commands = self.commands_for(action)
        if commands is None:
            return 0, None
        controller = self._controller(commands)
        steps = 0
        while steps < self.max_sim_steps:
            a = controller.act(emb)
            if a is None:
                break
            emb.step(a)
            steps += 1
            fault = emb.fault()
            if fault is not None:
                return steps, fault
        extra = self._finish() if steps < self.max_sim_steps else 0
        return steps + extra, emb.fault()

    def rollout(self, actions: NDArray[np.float32]) -> tuple[NDArray[np.float64], int, bool]:
        """Execute ``(L, dim)`` (clipped, finite) commands in turn from the current state.

        Returns ``(poses (L, N, 3) after each command, low-level steps, fault)``;
        after a fault the remaining rows repeat the poses at the fault.
        """
        seq = np.asarray(actions, dtype=np.float32).reshape(-1, self.dim)
        emb = self.embodiment
        out = np.empty((seq.shape[0], len(emb.objects), 3), dtype=np.float64)
        total = 0
        for t in range(seq.shape[0]):
            steps, fault = self.execute(seq[t])
            total += steps
            out[t] = emb.object_poses()
            if fault is not None:
                out[t + 1 :] = out[t]
                return out, total, True
        return out, total, False


class RobotsCommandLayer(CommandLayer):
    """Robots: every robot's next way-point relative to where it stands (see the module docstring).

    Args:
        embodiment: a :class:`~alice_gym.bodies.robots.embodiment.RobotsEmbodiment`.
        reach: metres at action 1 (default 0.25 m, half the report's table).
        max_sim_steps: cap per command (default 400 steps, 20 s at 0.05 s).
        settle_steps: at most this many still steps after arrival, until every
            robot moves slower than ``settle_speed`` (m/s).
    """

    def __init__(self, embodiment: Any, reach: float = 0.25, max_sim_steps: int = 400,
                 settle_steps: int = 20, settle_speed: float = 0.01) -> None:
        super().__init__(embodiment, reach, max_sim_steps)
        self.n = len(embodiment.objects)
        self.turns = bool(embodiment.match_orientation)
        self.per = 3 if self.turns else 2
        self.dim = self.per * self.n
        self.settle_steps = int(settle_steps)
        self.settle_speed = float(settle_speed)
        ws = embodiment.workspace
        m = embodiment.robot_size * math.sqrt(0.5) + 0.002
        self._box = (m, ws.width - m, m, ws.height - m)

    def groups(self) -> list[tuple[slice, list[int]]]:
        """One group per robot: its own way-point dimensions move it."""
        return [(slice(self.per * i, self.per * (i + 1)), [i]) for i in range(self.n)]

    def waypoints(self, action: NDArray[np.float32]) -> list[tuple[float, float, float | None] | None]:
        """Per robot the absolute way-point ``(x, y, theta or None)`` an action names, or None
        where the robot is to stay."""
        poses = self.embodiment.object_poses().tolist()
        a = np.asarray(action, dtype=np.float64).reshape(self.n, self.per).tolist()
        x0, x1, y0, y1 = self._box
        out: list[tuple[float, float, float | None] | None] = []
        for (x, y, th), row in zip(poses, a):
            fwd, left = row[0] * self.reach, row[1] * self.reach
            turn = row[2] * math.pi if self.turns else 0.0
            if math.hypot(fwd, left) < NOOP_DISTANCE and abs(turn) < NOOP_ANGLE:
                out.append(None)
                continue
            c, s = math.cos(th), math.sin(th)
            gx = min(max(x + c * fwd - s * left, x0), x1)
            gy = min(max(y + s * fwd + c * left, y0), y1)
            out.append((gx, gy, float(wrap_angle(th + turn)) if self.turns else None))
        return out

    def action_towards(self, goals: NDArray[np.float64], moving: list[bool] | None = None
                       ) -> NDArray[np.float32]:
        """The action whose way-points are ``goals`` ``(N, 3)`` from the current poses
        (clipped to the action range; robots not ``moving`` stay)."""
        poses = self.embodiment.object_poses()
        a = np.zeros((self.n, self.per), dtype=np.float64)
        for i in range(self.n):
            if moving is not None and not moving[i]:
                continue
            x, y, th = poses[i]
            dx, dy = goals[i, 0] - x, goals[i, 1] - y
            c, s = math.cos(th), math.sin(th)
            a[i, 0] = (c * dx + s * dy) / self.reach
            a[i, 1] = (-s * dx + c * dy) / self.reach
            if self.turns:
                a[i, 2] = float(wrap_angle(goals[i, 2] - th)) / math.pi
        return np.clip(a.reshape(-1), -1.0, 1.0).astype(np.float32)

    def recipe_actions(self, recipe: Any, retries: int = 3) -> Iterator[NDArray[np.float32]]:
        """Per sub-goal, the robots' ``j``-th way-points of the recipe together, in turn
        (see :meth:`CommandLayer.recipe_actions`)."""
        from alice_gym.bodies.robots.embodiment import ORIENTATION_TOLERANCE, REACH_TOLERANCE

        emb = self.embodiment
        lists = emb.commands(recipe)["robots"]
        per_robot = [lists[name] for name in emb.objects]
        for k in range(len(recipe)):
            rows = [[w for w in wps if w["subgoal"] == k] for wps in per_robot]
            for j in range(max((len(r) for r in rows), default=0)):
                goals = emb.object_poses().copy()
                moving = [j < len(r) for r in rows]
                for i, r in enumerate(rows):
                    if moving[i]:
                        w = r[j]
                        goals[i, :2] = w["xy"]
                        if w["theta"] is not None:
                            goals[i, 2] = w["theta"]
                for _ in range(retries + 1):
                    now = emb.object_poses()
                    short = [m and (math.hypot(*(goals[i, :2] - now[i, :2])) >= REACH_TOLERANCE
                                    or (self.turns and abs(float(wrap_angle(goals[i, 2] - now[i, 2])))
                                        > ORIENTATION_TOLERANCE))
                             for i, m in enumerate(moving)]
                    if not any(short):
                        break
                    yield self.action_towards(goals, short)

    def commands_for(self, action: NDArray[np.float32]) -> dict[str, Any] | None:
        """One synchronised sub-goal of way-points, one per robot that moves."""
        wps = self.waypoints(action)
        if all(w is None for w in wps):
            return None
        robots: dict[str, list[dict[str, Any]]] = {}
        for name, w in zip(self.embodiment.objects, wps):
            robots[name] = [] if w is None else [{"subgoal": 0, "xy": [w[0], w[1]], "theta": w[2]}]
        return {"platform": "robots", "synchronised": True, "robots": robots}

    def _controller(self, commands: dict[str, Any]) -> Any:
        from alice_gym.bodies.robots.embodiment import RobotsController

        return RobotsController(commands, self.embodiment, max_steps=self.max_sim_steps)

    def _finish(self) -> int:
        emb = self.embodiment
        still = np.zeros(2 * self.n, dtype=np.float32)
        for t in range(self.settle_steps):
            speeds = emb.proprioception().reshape(self.n, 6)[:, 3:5]
            if float(np.max(np.hypot(speeds[:, 0], speeds[:, 1]))) < self.settle_speed:
                return t
            emb.step(still)
            if emb.fault() is not None:
                return t + 1
        return self.settle_steps


class ManipulatorCommandLayer(CommandLayer):
    """The manipulator: one pick-and-place of a selected block (see the module docstring).

    Args:
        embodiment: a :class:`~alice_gym.bodies.manipulator.embodiment.ManipulatorEmbodiment`.
        reach: metres at action 1 (default 0.25 m, half the report's table).
        max_sim_steps: cap per command (default 1500 control steps, 30 s at 20 ms).
        waypoint_steps: the controller gives up waiting for one way-point after
            this many steps (150: a reachable one takes at most about 60).
    """

    dim = 4
    #: The pick-and-place's pace (:class:`~alice_gym.bodies.manipulator.embodiment.ManipulatorController`
    #: arguments).  The low-level scripted controller's defaults (6 mm per step, 8-step settle
    #: and suction waits) took 165 control steps per command; these take 131 (shipped model on
    #: 100 fresh starts: 56,781 control steps instead of 75,765, 100 % either way; exact moves
    #: to random places: 99.4 % within the tolerances either way, median error 0.01 mm).  At
    #: 10 mm per step the same probe placed 98.3 % within them.  Set 2026-12-17.
    controller_kwargs: dict[str, Any] = {"speed": 0.008, "settle_steps": 4, "suction_steps": 4}

    def __init__(self, embodiment: Any, reach: float = 0.25, max_sim_steps: int = 1500,
                 waypoint_steps: int = 150) -> None:
        super().__init__(embodiment, reach, max_sim_steps)
        self.n = len(embodiment.objects)
        self.waypoint_steps = int(waypoint_steps)

    def block(self, select: float) -> int:
        """The block index ``select`` in ``[-1, 1]`` names (N equal bins, report order)."""
        return min(self.n - 1, max(0, int((float(select) + 1.0) * 0.5 * self.n)))

    def select_value(self, i: int) -> float:
        """The centre of block ``i``'s bin: the ``select`` value that names it."""
        return (2.0 * i + 1.0) / self.n - 1.0

    def _controller(self, commands: dict[str, Any]) -> Any:
        """The arm's controller at :attr:`controller_kwargs`' pace, giving up on a way-point
        after :attr:`waypoint_steps` steps (an unreachable place pose should not use up the
        command's whole budget)."""
        from alice_gym.bodies.manipulator.embodiment import ManipulatorController

        return ManipulatorController(commands, control=self.embodiment.control,
                                     max_steps_per_waypoint=self.waypoint_steps,
                                     **self.controller_kwargs)

    def categorical(self) -> list[tuple[int, list[float]]]:
        """``select`` (dimension 0) names one of N blocks: the centres of their bins."""
        return [(0, [self.select_value(i) for i in range(self.n)])]

    def goal(self, action: NDArray[np.float32]) -> tuple[int, NDArray[np.float64]]:
        """``(block, place pose)`` an action names (before clamping onto the table)."""
        i = self.block(float(action[0]))
        pose = self.embodiment.object_poses()[i]
        return i, np.array([pose[0] + float(action[1]) * self.reach,
                            pose[1] + float(action[2]) * self.reach,
                            float(wrap_angle(pose[2] + float(action[3]) * math.pi))])

    def action_for_move(self, i: int, goal: NDArray[np.float64]) -> NDArray[np.float32]:
        """The action that places block ``i`` at ``goal`` ``(x, y, theta)`` from its current pose
        (clipped to the action range)."""
        pose = self.embodiment.object_poses()[i]
        a = [self.select_value(i), (goal[0] - pose[0]) / self.reach,
             (goal[1] - pose[1]) / self.reach, float(wrap_angle(goal[2] - pose[2])) / math.pi]
        return np.clip(np.array(a, dtype=np.float64), -1.0, 1.0).astype(np.float32)

    def recipe_actions(self, recipe: Any, retries: int = 3) -> Iterator[NDArray[np.float32]]:
        """One pick-and-place per block the recipe moves, sub-goal by sub-goal, in the
        recipe's order (see :meth:`CommandLayer.recipe_actions`); the recipe's carry
        way-points are not needed, since the arm carries the block above the others."""
        emb = self.embodiment
        for k in range(len(recipe)):
            for i in recipe.moves(k):
                goal = np.asarray(recipe.achieved[k, i], dtype=np.float64)
                for _ in range(retries + 1):
                    now = emb.object_poses()[i]
                    if (math.hypot(goal[0] - now[0], goal[1] - now[1]) < 2 * NOOP_DISTANCE
                            and abs(float(wrap_angle(goal[2] - now[2]))) < 2 * NOOP_ANGLE):
                        break
                    yield self.action_for_move(i, goal)

    @staticmethod
    def grip_step(cup_lift: float) -> NDArray[np.float32]:
        """One low-level step of a pick-and-place's ``descend`` and ``suction_on`` phases, from
        wherever the cup is: straight down (no horizontal or wrist motion, at most one step's
        travel) to :data:`GRASP_CLEARANCE` above the block's top face, suction on, so that the
        cup attaches on arrival.  ``cup_lift`` is the cup face's height (m) above a resting
        block's top face.  For hybrids of a learned low-level policy and these phases
        (``agents/per_block.py``)."""
        from alice_gym.bodies.manipulator.embodiment import CARTESIAN_STEP

        out = np.zeros(5, dtype=np.float32)
        out[2] = float(np.clip((GRASP_CLEARANCE - float(cup_lift)) / CARTESIAN_STEP[2], -1.0, 1.0))
        out[4] = 1.0
        return out

    @staticmethod
    def place_step(cup_lift: float, release_height: float) -> NDArray[np.float32]:
        """One low-level step of a pick-and-place's ``place`` and ``suction_off`` phases: straight
        down at full speed (no horizontal or wrist motion) with the suction on, and the suction
        off once the cup face is at most ``release_height`` (m) above a resting block's top face
        (the carried block's underside that high above the table).  See :meth:`grip_step`."""
        out = np.zeros(5, dtype=np.float32)
        out[2] = -1.0
        out[4] = 1.0 if float(cup_lift) > float(release_height) else -1.0
        return out

    def commands_for(self, action: NDArray[np.float32]) -> dict[str, Any] | None:
        """One pick-and-place path (the embodiment's own command format)."""
        i, goal = self.goal(action)
        pose = self.embodiment.object_poses()[i]
        if (math.hypot(goal[0] - pose[0], goal[1] - pose[1]) < NOOP_DISTANCE
                and abs(float(wrap_angle(goal[2] - pose[2]))) < NOOP_ANGLE):
            return None
        commands: dict[str, Any] = self.embodiment.pick_and_place_commands(i, goal)
        return commands


def make_command_layer(embodiment: Any, **kwargs: Any) -> CommandLayer:
    """The command layer for ``embodiment``'s platform (``kwargs`` go to its constructor)."""
    if embodiment.name == "robots":
        return RobotsCommandLayer(embodiment, **kwargs)
    if embodiment.name == "manipulator":
        return ManipulatorCommandLayer(embodiment, **kwargs)
    raise ConfigurationError(f"no command layer for platform {embodiment.name!r}",
                             argument="control")
