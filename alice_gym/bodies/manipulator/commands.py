"""The manipulator's command layer: one pick-and-place per step
(see :mod:`alice_gym.bodies.commands`).

An action is ``(select, dx, dy, dtheta)``: pick the block ``select`` names
(``[-1, 1]`` split into N equal bins, report order) and place it displaced by
``(dx, dy)`` times ``reach`` and turned by ``dtheta`` times pi, relative to its
pose at the pick; the arm goes approach, descend, suction on, lift, carry,
rotate, place, release, retreat.  Place poses are clamped onto the table and
into the arm's reach.  Transfers: ``relative_displacement`` and ``rotation``
effects (any start, collisions aside); absolute metrics
(``absolute_displacement``, ``orientation``) and ``relative_position`` depend on
the start, so a stored sequence transfers only from similar starts.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.bodies.commands import NOOP_ANGLE, NOOP_DISTANCE, CommandLayer
from alice_gym.bodies.manipulator.embodiment import CARTESIAN_STEP, ManipulatorController
from alice_gym.core.angles import wrap_angle
from alice_gym.core.motion import Obstacles

__all__ = ["ManipulatorCommandLayer", "GRASP_CLEARANCE"]

#: The cup face's height (m) above a block's top face where a pick-and-place switches the
#: suction on (the ``descend`` way-point of ``ManipulatorEmbodiment.pick_and_place_commands``).
GRASP_CLEARANCE = 0.001
#: The gap (m) an intermediate place pose of a long move keeps from the other blocks
#: (:meth:`ManipulatorCommandLayer.hop`), and how many poses along the line it tries.
HOP_CLEARANCE = 0.01
HOP_SAMPLES = 20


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
    object_width = 3
    turns = True
    #: The pick-and-place's pace (:class:`~alice_gym.bodies.manipulator.embodiment.ManipulatorController`
    #: arguments): 8 mm per step and 4-step settle and suction waits, faster than the
    #: scripted controller's defaults (6 mm per step, 8-step waits).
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
        return ManipulatorController(commands, control=self.embodiment.control,
                                     max_steps_per_waypoint=self.waypoint_steps,
                                     **self.controller_kwargs)

    def categorical(self) -> list[tuple[int, list[float]]]:
        """``select`` (dimension 0) names one of N blocks: the centres of their bins."""
        return [(0, [self.select_value(i) for i in range(self.n)])]

    def split(self, actions: NDArray[np.floating[Any]]) -> list[tuple[NDArray[np.int64], NDArray[np.float32]]]:
        """Per block, its pick-and-places' ``(dx, dy, dtheta)`` (see :meth:`CommandLayer.split`);
        a command that would move its block less than the no-op bounds is left out."""
        seq = np.asarray(actions, dtype=np.float32).reshape(-1, self.dim)
        owner = [self.block(float(a)) for a in seq[:, 0]]
        moving = ((np.hypot(seq[:, 1], seq[:, 2]) * self.reach >= NOOP_DISTANCE)
                  | (np.abs(seq[:, 3]) * math.pi >= NOOP_ANGLE))
        out = []
        for i in range(self.n):
            idx = np.array([t for t in range(len(seq)) if owner[t] == i and moving[t]],
                           dtype=np.int64)
            out.append((idx, np.ascontiguousarray(seq[idx, 1:], dtype=np.float32)))
        return out

    def compose(self, parts: list[tuple[int, NDArray[np.floating[Any]]]]) -> NDArray[np.float32]:
        """The parts one after another, each row a pick-and-place of its block (see
        :meth:`CommandLayer.compose`)."""
        rows = [np.concatenate([[self.select_value(i)], row]) for i, part in parts
                for row in np.asarray(part, dtype=np.float64).reshape(-1, 3)]
        if not rows:
            return np.zeros((0, self.dim), dtype=np.float32)
        return np.clip(np.array(rows), -1.0, 1.0).astype(np.float32)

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
                    yield self.action_for_move(i, self.hop(i, goal))

    def hop(self, i: int, goal: NDArray[np.float64]) -> NDArray[np.float64]:
        """Where one pick-and-place should put block ``i`` on its way to ``goal``: ``goal`` if
        it is within ``reach`` on both axes, else the farthest pose within reach along the
        straight line (the goal's orientation) whose footprint is clear of the other blocks,
        so that a long move never sets a block down on another.  If none is clear, the
        clipped place pose (what :meth:`action_for_move` alone names)."""
        emb = self.embodiment
        poses = emb.object_poses()
        start = poses[i]
        delta = goal[:2] - start[:2]
        over = float(np.max(np.abs(delta))) / self.reach
        if over <= 1.0:
            return goal
        others = [j for j in range(self.n) if j != i]
        obstacles = Obstacles(poses[others], emb.footprints[others] + 2 * HOP_CLEARANCE,
                              emb.workspace)
        fractions = np.linspace(1.0 / over, 0.0, HOP_SAMPLES, endpoint=False)
        candidates = np.column_stack([start[0] + fractions * delta[0],
                                      start[1] + fractions * delta[1],
                                      np.full(len(fractions), goal[2])])
        free = np.flatnonzero(obstacles.free(candidates, emb.footprints[i]))
        if len(free) == 0:
            return goal
        return candidates[free[0]]

    @staticmethod
    def grip_step(cup_lift: float) -> NDArray[np.float32]:
        """One low-level step of a pick-and-place's ``descend`` and ``suction_on`` phases, from
        wherever the cup is: straight down (no horizontal or wrist motion, at most one step's
        travel) to :data:`GRASP_CLEARANCE` above the block's top face, suction on, so that the
        cup attaches on arrival.  ``cup_lift`` is the cup face's height (m) above a resting
        block's top face.  For hybrids of a learned low-level policy and these phases
        (``agents/per_block.py``)."""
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
