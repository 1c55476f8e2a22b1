"""The per-robot and per-block command views with set observations (:mod:`agents.sets`).

Each is its count-bound view with the others' concatenated positions replaced by
the padded set ``others`` / ``others_mask``, so that one model acts on any
number of objects up to :data:`agents.sets.MAX_OBJECTS`:

| view | ``observation`` | goals | action |
|---|---|---|---|
| :class:`SetRobotVecEnv` (robots, wheel speeds or way-points) | own ``x, y, cos, sin, vx, vy, omega`` (7) | own ``x, y`` (2) | ``(2,)`` |
| :class:`SetBlockCommandVecEnv` (manipulator, ``control="commands"``) | own ``x, y, cos, sin``, progress (5) | own ``x, y, cos, sin`` and the block's metric flags ``uses position, uses angle, half-turn symmetric`` (7) | ``(3,)`` |

The block goals carry the metric's flags in both the achieved and the desired
goal (constant over an episode, so hindsight relabelling keeps them): the
reward, minus ``uses_position * position error + angle_weight * uses_angle *
angle error``, then depends on the goals alone, and one model serves families
whose metrics differ (``swap`` ignores the angle, ``rotate-all`` does not).

:class:`SetRobotPolicy` and :class:`SetBlockCommandPolicy` put a trained set
model back on a real environment of any count, as :class:`~agents.per_robot.PerRobotPolicy`
and :class:`~agents.per_block_commands.PerBlockCommandPolicy` do (the block
policy keeps the free-target order and making room).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from agents.per_block_commands import (
    _CENTER,
    BlockCommands,
    PerBlockCommandPolicy,
    PerBlockCommandVecEnv,
)
from agents.per_robot import PerRobotPolicy, PerRobotVecEnv, split_observation
from agents.sets import MAX_OBJECTS, others_features, set_spaces

__all__ = ["SetRobotVecEnv", "SetBlockCommandVecEnv", "SetRobotPolicy", "SetBlockCommandPolicy",
           "SetBlockCommands", "check_count", "ROBOT_OWN", "BLOCK_OWN", "BLOCK_GOAL"]

#: own features of a robot, a block, and the block goal's width
ROBOT_OWN, BLOCK_OWN, BLOCK_GOAL = 7, 5, 7


def check_count(n: int, what: str = "the environment") -> None:
    """Raise ``ValueError`` (one line) when ``n`` objects exceed a set model's padding."""
    if n > MAX_OBJECTS:
        raise ValueError(f"a set model acts on at most {MAX_OBJECTS} objects; {what} has {n}")


def robot_set_observation(obs: dict[str, NDArray[Any]], n: int, scale: float
                          ) -> dict[str, NDArray[np.float32]]:
    """The robots environment's observation as ``(n, ...)`` per-robot set observations."""
    check_count(n)
    split = split_observation(obs, n, scale)
    others, mask = others_features(split["achieved_goal"])
    return {"observation": split["observation"][:, :ROBOT_OWN], "others": others,
            "others_mask": mask, "achieved_goal": split["achieved_goal"],
            "desired_goal": split["desired_goal"]}


class SetRobotVecEnv(PerRobotVecEnv):
    """The per-robot view with set observations (module table)."""

    def __init__(self, env: Any, scale: float = 1.0) -> None:
        super().__init__(env, scale)
        self.observation_space, self.action_space = set_spaces(ROBOT_OWN, 2, 2)

    def split(self, obs: dict[str, NDArray[Any]]) -> dict[str, NDArray[np.float32]]:
        """Per-robot set observations."""
        return robot_set_observation(obs, self.n, self.scale)


class SetRobotPolicy(PerRobotPolicy):
    """A set model on a robots environment of any count (the count is read from each
    observation's goal)."""

    def split(self, obs: dict[str, NDArray[Any]]) -> dict[str, NDArray[np.float32]]:
        """Per-robot set observations for the observation's number of robots."""
        n = int(np.asarray(obs["desired_goal"]).size // 4)
        self.n = n
        self.action_space = spaces.Box(-1.0, 1.0, (2 * n,), np.float32)
        return robot_set_observation(obs, n, self.scale)


def block_goal_errors(achieved: NDArray[Any], desired: NDArray[Any]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Position (scaled units) and angle (rad) errors of ``(..., 7)`` block goals, each
    weighted by the desired goal's flags (an unused aspect counts zero)."""
    a, d = np.asarray(achieved, np.float64), np.asarray(desired, np.float64)
    pos = np.hypot(a[..., 0] - d[..., 0], a[..., 1] - d[..., 1])
    dth = np.abs(np.arctan2(a[..., 3] * d[..., 2] - a[..., 2] * d[..., 3],
                            a[..., 2] * d[..., 2] + a[..., 3] * d[..., 3]))
    sym = d[..., 6] > 0.5
    ang = np.where(sym, np.minimum(dth, math.pi - dth), dth)
    return pos * (d[..., 4] > 0.5), ang * (d[..., 5] > 0.5)


class SetBlockCommands(BlockCommands):
    """:class:`~agents.per_block_commands.BlockCommands` with set observations and goals that
    carry the metric's flags (module table): blocks may differ in their aspects."""

    def check_aspects(self) -> None:
        """Any mix of aspects is allowed (the goals carry them); the count must fit."""
        check_count(self.n)
        self._flags = np.array([[float(p), float(a), float(s)] for p, a, s in self.blocks.aspects])

    def observe(self, obs: dict[str, NDArray[Any]]) -> dict[str, NDArray[np.float32]]:
        """The environment's observation -> ``(N, ...)`` per-block set observations."""
        parts = self.blocks.parts(obs)
        s, c = self.scale, _CENTER

        def goal(p: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.column_stack([(p[:, 0] - c) * s, (p[:, 1] - c) * s, p[:, 2], p[:, 3],
                                    self._flags])

        a, d = goal(parts["achieved"]), goal(parts["desired"])
        own = np.column_stack([a[:, :4], np.full(self.n, parts["progress"])])
        others, mask = others_features(a[:, :2])
        return {"observation": np.clip(own, -10.0, 10.0).astype(np.float32), "others": others,
                "others_mask": mask, "achieved_goal": a.astype(np.float32),
                "desired_goal": d.astype(np.float32)}

    def reward(self, achieved: NDArray[Any], desired: NDArray[Any]) -> NDArray[np.float64]:
        """Minus the flagged goal error between ``(..., 7)`` goals (m)."""
        pos, ang = block_goal_errors(achieved, desired)
        return np.asarray(-(pos / self.scale + self.blocks.angle_weight * ang))


class SetBlockCommandVecEnv(PerBlockCommandVecEnv):
    """The per-block command view with set observations (module table)."""

    view_class = SetBlockCommands

    def spaces(self) -> tuple[spaces.Dict, spaces.Box]:
        """The set view's single-block spaces."""
        return set_spaces(BLOCK_OWN, BLOCK_GOAL, 3)


class SetBlockCommandPolicy(PerBlockCommandPolicy):
    """A set command model on a manipulator of any count (module doc)."""

    view_class = SetBlockCommands
