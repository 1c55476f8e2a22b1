"""The robots' command layer: one synchronised set of way-points per step
(see :mod:`alice_gym.bodies.commands`).

An action is, per robot, ``(forward, left)`` of its next way-point in the
robot's own frame at the command's start, times ``reach`` (plus a heading
change times pi with ``match_orientation``); all robots drive at once and the
command ends when all have arrived (the report's synchronised platform).
Way-points are clamped onto the table; a blocked robot stops where it is
stopped.  Transfers: displacement effects (any start and heading, collisions
aside), since the way-point turns with the robot.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.bodies.commands import NOOP_ANGLE, NOOP_DISTANCE, CommandLayer
from alice_gym.bodies.robots.embodiment import (
    ORIENTATION_TOLERANCE,
    REACH_TOLERANCE,
    RobotsController,
)
from alice_gym.core.angles import wrap_angle

__all__ = ["RobotsCommandLayer"]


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
        self.object_width = self.per
        self.settle_steps = int(settle_steps)
        self.settle_speed = float(settle_speed)
        ws = embodiment.workspace
        m = embodiment.robot_size * math.sqrt(0.5) + 0.002
        self._box = (m, ws.width - m, m, ws.height - m)

    def groups(self) -> list[tuple[slice, list[int]]]:
        """One group per robot: its own way-point dimensions move it."""
        return [(slice(self.per * i, self.per * (i + 1)), [i]) for i in range(self.n)]

    def split(self, actions: NDArray[np.floating[Any]]) -> list[tuple[NDArray[np.int64], NDArray[np.float32]]]:
        """Per robot, its way-points ``(forward, left[, turn])`` (see
        :meth:`CommandLayer.split`); a robot's no-op way-points are left out."""
        seq = np.asarray(actions, dtype=np.float32).reshape(-1, self.n, self.per)
        move = np.hypot(seq[..., 0], seq[..., 1]) * self.reach >= NOOP_DISTANCE
        if self.turns:
            move |= np.abs(seq[..., 2]) * math.pi >= NOOP_ANGLE
        out = []
        for i in range(self.n):
            idx = np.flatnonzero(move[:, i]).astype(np.int64)
            out.append((idx, np.ascontiguousarray(seq[idx, i, :], dtype=np.float32)))
        return out

    def compose(self, parts: list[tuple[int, NDArray[np.floating[Any]]]]) -> NDArray[np.float32]:
        """The parts side by side, each robot's ``t``-th way-point in command ``t`` (the others
        stay once their part ends; see :meth:`CommandLayer.compose`)."""
        arrs = [(i, np.asarray(p, dtype=np.float64).reshape(-1, self.per)) for i, p in parts]
        length = max((len(a) for _, a in arrs), default=0)
        out = np.zeros((length, self.n, self.per))
        for i, a in arrs:
            out[: len(a), i, :] = a
        return np.clip(out.reshape(length, self.dim), -1.0, 1.0).astype(np.float32)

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
