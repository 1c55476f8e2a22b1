"""The part every view shares: one real environment presented to SB3 as a ``VecEnv``.

The per-robot view (:mod:`agents.per_robot`), the per-block view
(:mod:`agents.per_block`) and the per-block command view
(:mod:`agents.per_block_commands`) each run one real environment, seen as
``num_envs`` learner environments (one per robot or block, or one).  What they
do alike is here: attributes and methods go to the real environment, except
``compute_reward``, which is the view's own (HER calls it through
``env_method``).
"""

from __future__ import annotations

from typing import Any

from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

__all__ = ["OneEnvVecEnv", "ViewVecEnv"]


class ViewVecEnv(VecEnv):
    """What every view and the task mixture share: learner environments that are not gym
    wrappers and render nothing."""

    def env_is_wrapped(self, wrapper_class: Any, indices: Any = None) -> list[bool]:
        """Never reported as wrapped (a view is not a gym wrapper)."""
        return [False] * len(self._indices(indices))

    def get_images(self) -> Any:
        """No images."""
        return [None] * self.num_envs

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)


class OneEnvVecEnv(ViewVecEnv):
    """A ``VecEnv`` over one real environment ``self.env`` (set by the subclass).

    Subclasses implement ``reset``, ``step_async``, ``step_wait`` and
    ``compute_reward``; every learner environment answers with the real one.
    """

    env: Any
    _seed: int | None
    #: reset the real environment when its episode ends (a task mixture resets it itself)
    autoreset: bool = True

    def compute_reward(self, achieved_goal: NDArray[Any], desired_goal: NDArray[Any],
                       info: Any) -> Any:
        """The view's reward for ``(achieved_goal, desired_goal)`` (vectorised, for HER)."""
        raise NotImplementedError

    def reset(self) -> Any:  # type: ignore[override]
        """Reset the real environment (implemented by the view)."""
        raise NotImplementedError

    def _end_episode(self, last: dict[str, Any], infos: list[dict[str, Any]],
                     info: dict[str, Any]) -> Any:
        """At the real environment's episode end: every learner environment's
        ``terminal_observation`` from ``last`` (``(num_envs, ...)`` per key), the Monitor's
        ``episode`` record on the first, then the reset's observation (``last`` itself
        without :attr:`autoreset`)."""
        for i in range(self.num_envs):
            infos[i]["terminal_observation"] = {k: v[i] for k, v in last.items()}
        if "episode" in info:
            infos[0]["episode"] = info["episode"]
        return self.reset() if self.autoreset else last

    def close(self) -> None:
        """Close the real environment."""
        self.env.close()

    def seed(self, seed: int | None = None) -> list[int | None]:  # type: ignore[override]
        """Seed the next reset."""
        self._seed = seed
        return [seed] * self.num_envs

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """An attribute of the real environment, once per learner environment."""
        return [getattr(self.env, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute on the real environment."""
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        """``compute_reward`` is the view's own (HER); others go to the real environment."""
        if method_name == "compute_reward":
            return [self.compute_reward(*method_args, **method_kwargs)] * len(self._indices(indices))
        return [getattr(self.env, method_name)(*method_args, **method_kwargs)] * len(
            self._indices(indices))

