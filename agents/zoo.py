"""Our views in the RL Baselines3 Zoo's vocabulary: ``vec_env_wrapper``, ``env_wrapper`` and
``callback`` classes that an entry of ``agents/hyperparams/<algo>.yml`` names by dotted path.

The Zoo (``python -m rl_zoo3.train``) builds the environment with
``make_vec_env`` (``Monitor``, then ``env_wrapper``), wraps the vectorised
environment with ``vec_env_wrapper`` and adds ``callback`` to its own
callbacks, each with the keyword arguments the entry gives::

    Jabberwocky-Robots-v0:
      vec_env_wrapper:
        - agents.zoo.PerRobotView: {scale: 6.67}

``agents.train`` reads the same entries (and records the view in its
``config.json`` as ``per_robot`` / ``per_block`` for ``agents.evaluate`` and
the ``sb3`` generating mechanism).  ``agents`` is installed with alice-gym, so the
Zoo runs from any folder, given the YAML file's path::

    python -m rl_zoo3.train --algo sac --env Jabberwocky-Robots-v0 --gym-packages alice_gym \\
        --conf-file /path/to/alice-gym/agents/hyperparams/sac.yml

Each view's keyword arguments are its options table (:class:`agents.per_robot.PerRobotOptions`,
:class:`agents.per_block.PerBlockOptions`,
:class:`agents.per_block_commands.PerBlockCommandOptions`), checked on construction.

A model the Zoo trains through a view acts in the view's spaces (one robot,
one block); ``rl_zoo3.enjoy`` replays it through the same view.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from agents.mixture import MixtureVecEnv, SuiteOptions, set_view_factory
from agents.per_block import PerBlockOptions, PerBlockVecEnv, prefill_with_scripted
from agents.per_block_commands import (
    DEFAULT_DEAD_ZONE,
    DEFAULT_SCALE,
    PerBlockCommandOptions,
    PerBlockCommandVecEnv,
)
from agents.per_robot import PerRobotOptions, PerRobotVecEnv
from agents.train import FeasibleStarts
from alice_gym.core.errors import ConfigurationError

__all__ = ["PerRobotView", "TogetherDones", "PerBlockView", "PerBlockCommandView",
           "ScriptedPrefill", "FeasibleStarts", "SuiteView"]


def _only_env(venv: VecEnv, view: str) -> Any:
    """The single (Monitor-wrapped) environment of the Zoo's ``DummyVecEnv``."""
    if not isinstance(venv, DummyVecEnv) or venv.num_envs != 1:
        raise ConfigurationError(f"the {view} view wraps one environment of a DummyVecEnv "
                                 f"(n_envs: 1, --vec-env dummy), got {type(venv).__name__} with "
                                 f"{venv.num_envs}", argument="vec_env_wrapper")
    return venv.envs[0]


class TogetherDones(np.ndarray):  # type: ignore[type-arg]
    """The per-robot ``dones``: every robot's episode ends with the environment's, so the
    array's truth value is that one end (``rl_zoo3.enjoy`` tests ``if done`` for one
    environment); as an array it is an ordinary boolean array."""

    def __bool__(self) -> bool:
        return bool(np.all(np.asarray(self)))


class PerRobotView(PerRobotVecEnv):
    """``vec_env_wrapper``: one policy shared by every robot (:mod:`agents.per_robot`).

    Args:
        venv: the Zoo's vectorised environment (one ``Jabberwocky-Robots-v0``).
        scale: position scale of the per-robot inputs (:class:`agents.per_robot.PerRobotOptions`).
    """

    def __init__(self, venv: VecEnv, scale: float = 1.0) -> None:
        options = PerRobotOptions(scale)
        super().__init__(_only_env(venv, "per-robot"), options.scale)

    def step_wait(self) -> Any:
        """:meth:`PerRobotVecEnv.step_wait`, its ``dones`` a :class:`TogetherDones`."""
        obs, rewards, dones, infos = super().step_wait()
        return obs, rewards, np.asarray(dones).view(TogetherDones), infos


class PerBlockView(PerBlockVecEnv):
    """``vec_env_wrapper``: the manipulator one block at a time (:mod:`agents.per_block`).

    Args:
        venv: the Zoo's vectorised environment (one ``Jabberwocky-Manipulator-v0``).
        **options: the view's options (:class:`agents.per_block.PerBlockOptions`).
    """

    def __init__(self, venv: VecEnv, **options: Any) -> None:
        super().__init__(_only_env(venv, "per-block"), PerBlockOptions.from_mapping(options))


class PerBlockCommandView(PerBlockCommandVecEnv):
    """``vec_env_wrapper``: the command-level manipulator, every block its own goal
    (:mod:`agents.per_block_commands`).

    Args:
        venv: the Zoo's vectorised environment (one ``Jabberwocky-Manipulator-v0`` with
            ``env_kwargs: {control: commands}``).
        scale, dead_zone: the view's options
            (:class:`agents.per_block_commands.PerBlockCommandOptions`).
    """

    def __init__(self, venv: VecEnv, scale: float = DEFAULT_SCALE,
                 dead_zone: float = DEFAULT_DEAD_ZONE) -> None:
        options = PerBlockCommandOptions(scale, dead_zone)
        super().__init__(_only_env(venv, "per-block command"), options.scale, options.dead_zone)

    def step_wait(self) -> Any:
        """:meth:`PerBlockCommandVecEnv.step_wait`, its ``dones`` a :class:`TogetherDones`."""
        obs, rewards, dones, infos = super().step_wait()
        return obs, rewards, np.asarray(dones).view(TogetherDones), infos


def find_view(env: Any) -> PerBlockVecEnv:
    """The per-block view inside ``env`` (a model's environment, possibly wrapped again)."""
    seen = env
    for _ in range(10):
        if isinstance(seen, PerBlockVecEnv):
            return seen
        seen = getattr(seen, "venv", None)
    raise ConfigurationError("agents.zoo.ScriptedPrefill needs the per-block view "
                             "(vec_env_wrapper: agents.zoo.PerBlockView)", argument="callback")


class ScriptedPrefill(BaseCallback):
    """``callback``: the scripted controller's episodes in the replay buffer before learning.

    At the start of training, ``episodes`` environment episodes of the analytic
    solver's recipe, executed by the scripted controller, go through the
    per-block view into the replay buffer
    (:func:`agents.per_block.prefill_with_scripted`).  Those steps and the
    view's scripted prefixes (``prefix_starts``) are environment steps, so they
    count in the budget: learning stops once the learner's steps plus these
    reach ``n_timesteps``, as with ``agents.train``.  (The Zoo's own counters,
    its logs and ``learning_starts`` see the learner's steps only.)

    Args:
        episodes: scripted environment episodes (0: none; the budget still counts
            the prefixes).
    """

    def __init__(self, episodes: int = 100, verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 0:
            raise ConfigurationError(f"episodes must be an integer >= 0, got {episodes!r}",
                                     argument="callback")
        self.episodes = episodes
        #: environment steps of the scripted episodes
        self.scripted_steps = 0
        self._budget = 0
        self._view: PerBlockVecEnv | None = None

    def _on_training_start(self) -> None:
        view = find_view(self.model.get_env())
        if not hasattr(self.model, "replay_buffer"):
            raise ConfigurationError("agents.zoo.ScriptedPrefill needs an off-policy algorithm "
                                     "(a replay buffer)", argument="callback")
        self._view = view
        self._budget = int(self.locals.get("total_timesteps", 0))
        if self.episodes:
            self.scripted_steps = prefill_with_scripted(self.model, view, self.episodes)
            if self.verbose:
                print(f"[ScriptedPrefill] {self.episodes} episodes, {self.scripted_steps} steps")

    def _on_step(self) -> bool:
        assert self._view is not None
        taken = self.num_timesteps + self.scripted_steps + self._view.prefix_steps
        return not self._budget or taken < self._budget


class SuiteView(MixtureVecEnv):
    """``vec_env_wrapper``: a task mixture across the suite seen by one count-free per-object
    policy (:mod:`agents.mixture`, :mod:`agents.set_views`).  The Zoo's one environment names
    the body and its keyword arguments; the mixture builds its own per task.

    Args:
        venv: the Zoo's vectorised environment (one robots or command-level manipulator).
        **options: the suite's options (:class:`agents.mixture.SuiteOptions`).
    """

    def __init__(self, venv: VecEnv, **options: Any) -> None:
        suite = SuiteOptions.from_mapping(options)
        spec = _only_env(venv, "suite").unwrapped.spec
        env_kwargs = {k: v for k, v in (spec.kwargs or {}).items()
                      if k not in ("scenario", "variant", "imitator_start")}
        venv.close()
        super().__init__(spec.id, env_kwargs, suite.mixture(),
                         set_view_factory(suite, spec.id == "Jabberwocky-Robots-v0"),
                         suite.slot_count())
