"""One policy shared by every robot of ``Jabberwocky-Robots-v0`` (parameter sharing).

The robots platform's reward is a sum over robots of each robot's own distance
to its own target, and a robot's wheels move only that robot (collisions
aside).  :class:`PerRobotVecEnv` therefore presents one environment with ``N``
robots to stable-baselines3 as ``N`` goal-conditioned single-robot
environments that step together:

| key | shape | content |
|---|---|---|
| ``observation`` | ``(7 + 2 (N - 1),)`` | own ``x, y, cos theta, sin theta, vx, vy, omega``; the other robots' ``x, y`` |
| ``achieved_goal`` | ``(2,)`` | own ``x, y`` |
| ``desired_goal`` | ``(2,)`` | own target ``x, y`` of the current sub-goal |

Action ``(2,)``: the robot's left and right wheel speeds.  Reward: minus the
robot's distance to its target (the robot's term of the environment's reward
for displacement metrics).  Every robot's episode ends when the environment's
does.  Each step of the real environment gives ``N`` transitions, so a learner
sees ``N`` times the data, and the single-robot problem (a 2-D goal) is much
smaller than the joint one (``2N`` actions, ``4N``-D goal).

:class:`PerRobotPolicy` puts a trained shared policy back on the real
environment: it splits the environment's observation per robot, predicts each
robot's wheel speeds and concatenates them.  Displacement metrics only (the
robots cannot match orientation anyway).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from agents.views import OneEnvVecEnv
from alice_gym.bodies.robots.embodiment import RobotsEmbodiment
from alice_gym.core.validate import check_in_range, options_from_mapping

__all__ = ["PerRobotOptions", "PerRobotVecEnv", "PerRobotPolicy", "split_observation", "robot_spaces"]


@dataclass(frozen=True)
class PerRobotOptions:
    """The per-robot view's options (``agents.zoo.PerRobotView``; a run's ``config.json``
    records ``scale`` as ``per_robot_scale``), checked on construction: a bad value is a
    ``ValueError`` naming the option.

    Args:
        scale: position scale of the per-robot inputs (:func:`split_observation`;
            rewards stay in metres), a number > 0.
    """

    scale: float = 1.0

    def __post_init__(self) -> None:
        if check_in_range("scale", self.scale, 0.0, what="a number > 0") <= 0.0:
            raise ValueError(f"scale must be a number > 0, got {self.scale!r}")
        object.__setattr__(self, "scale", float(self.scale))

    @classmethod
    def from_mapping(cls, kwargs: Mapping[str, Any] | None) -> PerRobotOptions:
        """Options from a mapping; an unknown key is an error naming the valid ones."""
        return options_from_mapping(cls, kwargs, "per-robot")


def robot_spaces(n: int) -> tuple[spaces.Dict, spaces.Box]:
    """The single-robot observation and action spaces for ``n`` robots."""
    obs_dim = 7 + 2 * (n - 1)
    obs = spaces.Dict({
        "observation": spaces.Box(-10.0, 10.0, (obs_dim,), np.float32),
        "achieved_goal": spaces.Box(-10.0, 10.0, (2,), np.float32),
        "desired_goal": spaces.Box(-10.0, 10.0, (2,), np.float32),
    })
    return obs, spaces.Box(-1.0, 1.0, (2,), np.float32)


def split_observation(obs: dict[str, NDArray[Any]], n: int, scale: float = 1.0,
                      center: float = 0.25) -> dict[str, NDArray[np.float32]]:
    """The environment's observation -> ``(n, ...)`` per-robot observations.

    Positions (own, the others', achieved and desired goals) are given as
    ``(p - center) * scale`` (``scale=1, center=0.25``... ``scale`` around 6.7
    makes the table's positions about unit-variance inputs).
    """
    o = np.asarray(obs["observation"], dtype=np.float64)
    proprio = o[: 6 * n].reshape(n, 6)
    goal = (np.asarray(obs["desired_goal"], dtype=np.float64).reshape(n, 4) - center) * scale
    xy = (proprio[:, :2] - center) * scale
    rows = []
    for i in range(n):
        others = np.delete(xy, i, axis=0).ravel()
        own = [xy[i, 0], xy[i, 1], np.cos(proprio[i, 2]), np.sin(proprio[i, 2]),
               *(proprio[i, 3:6] * np.array([5.0, 5.0, 0.2]))]
        rows.append(np.concatenate([own, others]))
    return {
        "observation": np.clip(np.array(rows), -10.0, 10.0).astype(np.float32),
        "achieved_goal": xy.astype(np.float32),
        "desired_goal": goal[:, :2].astype(np.float32),
    }


class PerRobotVecEnv(OneEnvVecEnv):
    """One robots environment seen as ``N`` single-robot goal environments (see module doc).

    Args:
        env: a ``Jabberwocky-Robots-v0`` environment (wrappers such as ``Monitor``
            are kept for stepping; the robots are read from ``env.unwrapped``).
        scale: position scale of :func:`split_observation` (rewards stay in metres).
    """

    def __init__(self, env: Any, scale: float = 1.0) -> None:
        self.env = env
        self.scale = float(scale)
        self.n = int(env.unwrapped.n_objects)
        obs_space, act_space = robot_spaces(self.n)
        super().__init__(self.n, obs_space, act_space)
        self._actions: NDArray[np.float32] = np.zeros((self.n, 2), np.float32)
        self._seed: int | None = None

    # ----------------------------------------------------------- VecEnv API
    def reset(self) -> dict[str, NDArray[np.float32]]:  # type: ignore[override]
        """Reset the environment (seeded once by :meth:`seed`)."""
        obs, _ = self.env.reset(seed=self._seed)
        self._seed = None
        return self.split(obs)

    def split(self, obs: dict[str, NDArray[Any]]) -> dict[str, NDArray[np.float32]]:
        """The environment's observation as the learner's per-robot observations."""
        return split_observation(obs, self.n, self.scale)

    def step_async(self, actions: NDArray[Any]) -> None:
        """Store the ``(N, 2)`` actions."""
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.n, 2)

    def step_wait(self) -> Any:
        """Step the real environment with the concatenated actions."""
        obs, _, terminated, truncated, info = self.env.step(self._actions.reshape(-1))
        split = self.split(obs)
        rewards = self.compute_reward(split["achieved_goal"], split["desired_goal"], None)
        done = bool(terminated or truncated)
        infos: list[dict[str, Any]] = [
            {"is_success": bool(info.get("is_success", False)),
             "TimeLimit.truncated": bool(truncated and not terminated),
             "sim_steps": int(info.get("sim_steps", 1))} for _ in range(self.n)]
        if done:
            split = self._end_episode(split, infos, info)
        return split, rewards.astype(np.float32), np.full(self.n, done), infos

    def compute_reward(self, achieved_goal: NDArray[Any], desired_goal: NDArray[Any],
                       info: Any) -> NDArray[np.float64]:
        """Minus the distance (m) between ``(..., 2)`` scaled positions (vectorised, for HER)."""
        diff = np.asarray(achieved_goal, np.float64) - np.asarray(desired_goal, np.float64)
        return -np.linalg.norm(diff, axis=-1) / self.scale



class PerRobotPolicy:
    """A shared single-robot SB3 model acting on the full robots environment.

    ``predict(obs)`` takes the environment's observation and returns the
    ``(2N,)`` action, like an SB3 model's ``predict``.
    """

    #: the platform this view acts on
    platform = RobotsEmbodiment.name

    def __init__(self, model: Any, n: int = 3, scale: float = 1.0) -> None:
        self.model = model
        self.n = n
        self.scale = float(scale)
        self.action_space = spaces.Box(-1.0, 1.0, (2 * n,), np.float32)

    def predict(self, obs: dict[str, NDArray[Any]], deterministic: bool = True) -> tuple[Any, None]:
        """The concatenated per-robot actions."""
        actions, _ = self.model.predict(self.split(obs), deterministic=deterministic)
        return np.asarray(actions, dtype=np.float32).reshape(-1), None

    def split(self, obs: dict[str, NDArray[Any]]) -> dict[str, NDArray[np.float32]]:
        """The environment's observation as the model's per-robot observations."""
        return split_observation(obs, self.n, self.scale)
