"""The ``sb3`` generating mechanism: a trained stable-baselines3 policy proposes the actions.

    from alice_gym.alice import generators
    import agents  # registers "sb3"
    mechanism = generators.get("sb3", path="runs/robots-sac-her/model.zip")

**Security.** A stable-baselines3 model zip stores Python objects with
cloudpickle; loading one runs code from the file.  :class:`SB3Generator` loads
only the path its caller names (never a path discovered or downloaded on its
own): load only model files you trust, such as those you trained yourself.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.errors import ConfigurationError, choices_text

__all__ = ["SB3Generator", "register_sb3", "load_model"]

_ALGOS = ("sac", "td3", "ppo", "a2c", "ddpg", "dqn")


def _config(path: Path) -> dict[str, Any]:
    """The ``config.json`` that agents.train wrote beside the zip (``{}`` if none)."""
    config = path.parent / "config.json"
    if not config.exists():
        return {}
    try:
        data = json.loads(config.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def _algo_from_config(path: Path) -> str | None:
    algo = _config(path).get("algo")
    return str(algo).lower() if algo else None


def load_model(path: str | Path, algo: str | None = None) -> Any:
    """Load the SB3 model zip at ``path`` (which runs pickled code: trust the file).

    The algorithm is ``algo`` if given, else the ``algo`` field of a
    ``config.json`` beside the zip (as :mod:`agents.train` writes it).

    Raises:
        ConfigurationError: a missing file, an unknown or undeterminable algorithm.
    """
    p = Path(path)
    if not p.is_file():
        raise ConfigurationError(f"no model file at {str(p)!r}", argument="path")
    name = (algo or _algo_from_config(p) or "").lower()
    if not name:
        raise ConfigurationError(
            f"cannot tell the algorithm of {str(p)!r}: pass algo= ({choices_text(_ALGOS)}) "
            "or keep the config.json written by agents.train beside it",
            argument="algo",
        )
    if name not in _ALGOS:
        raise ConfigurationError(f"unknown algorithm {name!r}; valid: {choices_text(_ALGOS)}",
                                 argument="algo")
    import stable_baselines3 as sb3

    cls = getattr(sb3, name.upper())
    custom: dict[str, Any] = {}
    if name in ("sac", "td3", "ddpg", "dqn"):
        # only the policy is used: no (HER) replay buffer, which would need the training env
        custom = {"replay_buffer_class": None, "replay_buffer_kwargs": {}, "buffer_size": 1}
    return cls.load(str(p), device="cpu", custom_objects=custom)


class SB3Generator:
    """Propose by rolling a trained policy out from the snapshot until the sub-goal passes.

    The policy acts on ``env.observe()`` and then on each step's observation
    (a model trained with ``per_robot: true`` -- see :mod:`agents.per_robot` --
    acts per robot, one trained with ``per_block: true`` -- :mod:`agents.per_block`
    -- one block at a time, as recorded in the ``config.json`` beside it);
    the rollout stops when ``env.subgoal_index`` passes ``situation.subgoal``,
    the episode ends (termination, truncation or a fault), or after
    ``situation.max_steps`` actions.  The snapshot is restored before returning.

    Args:
        path: the model zip, e.g. ``runs/NAME/model.zip`` -- loading it unpickles
            code (cloudpickle), so name only files you trust.
        deterministic: use the policy's mean action (default) rather than sampling.
        algo: the SB3 algorithm (``sac``, ``td3``, ``ppo``, ...); default read from
            ``config.json`` beside ``path``.
    """

    name = "sb3"

    def __init__(self, path: str | Path, deterministic: bool = True, algo: str | None = None) -> None:
        self.path = Path(path)
        self.deterministic = bool(deterministic)
        self.model = load_model(self.path, algo)
        config = _config(self.path)
        self.per_robot = bool(config.get("per_robot", False))
        self.per_robot_scale = float(config.get("per_robot_scale", 1.0))
        self.per_block = bool(config.get("per_block", False))
        self.per_block_kwargs = dict(config.get("per_block_kwargs") or {})
        self.policy: Any = self.model

    def _require_view(self, view_space: Any, what: str, n: int) -> None:
        """The model's observation must be the per-robot / per-block view's for ``n`` objects."""
        if self.model.observation_space["observation"].shape != view_space["observation"].shape:
            raise ConfigurationError(
                f"the per-{what[:-1]} model {str(self.path)!r} was trained for another number of "
                f"{what} than the environment's {n}", argument="path")

    def _check_spaces(self, env: Any) -> None:
        if self.per_robot:
            from agents.per_robot import PerRobotPolicy, robot_spaces

            n = int(env.n_objects)
            self._require_view(robot_spaces(n)[0], "robots", n)
            self.policy = PerRobotPolicy(self.model, n, self.per_robot_scale)
            return
        if self.per_block:
            from agents.per_block import PerBlockPolicy, block_spaces

            n = int(env.n_objects)
            if getattr(env.embodiment, "name", None) != "manipulator":
                raise ConfigurationError(
                    f"the per-block model {str(self.path)!r} acts on the manipulator platform, "
                    f"not {getattr(env.embodiment, 'name', '?')!r}", argument="path")
            self._require_view(block_spaces(n, bool(self.per_block_kwargs.get("fine", False)))[0],
                               "blocks", n)
            self.policy = PerBlockPolicy.from_kwargs(self.model, env, self.per_block_kwargs)
            return
        model_obs = self.model.observation_space
        env_obs = env.observation_space
        keys = getattr(model_obs, "spaces", None)
        if keys is not None:
            for key, space in keys.items():
                if key not in env_obs.spaces or env_obs.spaces[key].shape != space.shape:
                    raise ConfigurationError(
                        f"the model {str(self.path)!r} was trained on observation {key!r} of shape "
                        f"{space.shape}, the environment gives {getattr(env_obs.spaces.get(key), 'shape', None)}",
                        argument="path")
        if self.model.action_space.shape != env.action_space.shape:
            raise ConfigurationError(
                f"the model {str(self.path)!r} acts in shape {self.model.action_space.shape}, the "
                f"environment in {env.action_space.shape}", argument="path")

    def propose(self, env: Any, situation: Any) -> NDArray[np.float32]:
        """The policy's actions from the snapshot until the sub-goal is passed (restores it)."""
        env = getattr(env, "unwrapped", env)
        self._check_spaces(env)
        low = np.asarray(env.action_space.low, dtype=np.float32)
        high = np.asarray(env.action_space.high, dtype=np.float32)
        env.set_state(situation.snapshot)
        actions: list[NDArray[np.float32]] = []
        try:
            obs = env.observe()
            while len(actions) < situation.max_steps:
                action, _ = self.policy.predict(obs, deterministic=self.deterministic)
                a = np.clip(np.asarray(action, dtype=np.float32).reshape(low.shape), low, high)
                actions.append(a)
                obs, _, terminated, truncated, info = env.step(a)
                if env.subgoal_index > situation.subgoal or terminated or truncated or "fault" in info:
                    break
        finally:
            env.set_state(situation.snapshot)
        return np.ascontiguousarray(np.stack(actions), dtype=np.float32)


def register_sb3() -> None:
    """Register :class:`SB3Generator` as ``"sb3"`` with :mod:`alice_gym.alice.generators`.

    Does nothing if that module is not importable (an older alice-gym).
    """
    try:
        from alice_gym.alice import generators
    except ImportError:
        return
    generators.register("sb3", SB3Generator, replace=True)
