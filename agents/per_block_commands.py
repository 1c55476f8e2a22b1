"""The manipulator at command level, one block at a time: a shared pick-and-place policy.

``Jabberwocky-Manipulator-v0`` with ``control="commands"`` takes one
``(select, dx, dy, dtheta)`` pick-and-place per step: one policy must both
choose the block (a binned ``select``) and place it, with a ``4N``-number goal.
:class:`PerBlockCommandVecEnv` presents the environment to stable-baselines3 as
``N`` goal-conditioned single-block environments that step together, as
:mod:`agents.per_robot` does for the robots: every block has its own goal (its
target of the current sub-goal), and one policy, shared by every block,
decides for each block whether to move it and where to put it.

| key | shape | content |
|---|---|---|
| ``observation`` | ``(5 + 2 (N - 1),)`` | own ``x, y, cos theta, sin theta``; progress ``k / K``; the other blocks' ``x, y`` |
| ``achieved_goal`` | ``(4,)`` | own ``x, y, cos theta, sin theta`` |
| ``desired_goal`` | ``(4,)`` | own target of the current sub-goal, same encoding |

Positions are ``(p - 0.25 m) * scale``.  ``observation`` holds nothing derived
from the goal (no block-to-target offset, no "within tolerance" flag):
hindsight relabelling replaces ``desired_goal`` only, and such a feature would
then contradict it.  The network sees both goals and forms their difference.

Action ``(3,)`` per block: ``dx, dy, dtheta``, the place pose relative to the
block's pose, in the command layer's units (``reach`` metres and pi radians at
1.0; :class:`~alice_gym.bodies.manipulator.commands.ManipulatorCommandLayer`).  A block
*stays* when its move lies inside the *dead zone*, ``dead_zone`` (default 0.5)
times the environment's position and angle tolerances (0.5 cm and 2.5 degrees
by default): such a move could not take a block from outside the tolerances to
inside.  Staying is therefore "put it where it is", which the same linear map
from goal offset to action gives, and no separate decision is learned.

One step of the view executes, in report order, one pick-and-place for every
block that does not stay (one environment step each), stopping early only when
the environment's episode ends; if every block stays, one no-op command passes
a step of the environment (no simulation step), so that a policy that never
moves runs into the environment's step limit.  Every block's ``info`` carries
the step's ``sim_steps`` (physics control steps), ``env_steps`` (commands) and
whether the block ``moved``.

Reward per block: minus its term of the environment's reward against the goal
the action was chosen for (metres, ``position error + angle_weight * angle
error``; aspects the block's metric does not use count zero).

A fourth action dimension gating the move (``move > 0``) with a cost per
pick-and-place was tried and removed: early moves are random and make things
worse, and hindsight relabelling mostly rewards a block for staying where it
already is, so the learner settles on never moving.

:class:`PerBlockCommandPolicy` puts a trained model back on the real
environment, one command per step: it scores every block from the current
observation and executes, among the blocks the model moves, the first (report
order) whose target footprint no other block covers.  When every moved
block's target is covered (a swap: on report-run2 a ``relative_position``
block's target follows another block), it *makes room*: the first block covering the first moved block's
target gets a way-point goal, the nearest parking spot
(:meth:`BlockCommands.parking_spot`) that keeps clear of every other block and
every target, and the same model places it there (the goal is substituted,
the placement is learned).  With no parking spot, or a model that would not
move the block, it takes the first moved block as before; with nothing moved,
a no-op.  It recomputes after every command, where the view executes the
commands chosen at the start of its step, in report order; with one block to
move per sub-goal (``granularity="fine"``) the two agree.  The
free-target preference matters where several blocks move in one sub-goal
(``granularity="end"``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from agents.per_block import BlockView, covering_blocks, target_free
from agents.views import OneEnvVecEnv
from alice_gym.bodies.manipulator.embodiment import ManipulatorEmbodiment
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.validate import check_in_range, options_from_mapping

__all__ = ["PerBlockCommandOptions", "PerBlockCommandVecEnv", "PerBlockCommandPolicy", "command_block_spaces",
           "DEFAULT_SCALE", "DEFAULT_DEAD_ZONE", "PARK_CLEARANCE", "PARK_GRID"]

#: position scale about the table centre (unit-variance inputs on the 0.5 m table)
DEFAULT_SCALE = 6.67
#: the dead zone as a fraction of the environment's tolerances (see the module doc)
DEFAULT_DEAD_ZONE = 0.5
#: a parking spot keeps this clearance (m) beyond the half diagonals of two footprints
PARK_CLEARANCE = 0.01
#: spacing (m) of the candidate parking spots on the table
PARK_GRID = 0.01
_CENTER = 0.25
#: the platform the view acts on
VIEW_PLATFORM = ManipulatorEmbodiment.name


@dataclass(frozen=True)
class PerBlockCommandOptions:
    """The per-block command view's options (``agents.zoo.PerBlockCommandView``; a run's
    ``config.json`` records them as ``per_block_commands_kwargs``), checked on construction:
    a bad value is a ``ValueError`` naming the option.

    Args:
        scale: position scale of the per-block inputs (rewards stay in metres), a number > 0.
        dead_zone: moves within this fraction of the tolerances are stays, in [0, 1].
    """

    scale: float = DEFAULT_SCALE
    dead_zone: float = DEFAULT_DEAD_ZONE

    def __post_init__(self) -> None:
        if check_in_range("scale", self.scale, 0.0, what="a number > 0") <= 0.0:
            raise ValueError(f"scale must be a number > 0, got {self.scale!r}")
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "dead_zone", check_in_range("dead_zone", self.dead_zone, 0.0, 1.0))

    @classmethod
    def from_mapping(cls, kwargs: Mapping[str, Any] | None) -> PerBlockCommandOptions:
        """Options from a mapping; an unknown key is an error naming the valid ones."""
        return options_from_mapping(cls, kwargs, "per-block command")


def command_block_spaces(n: int) -> tuple[spaces.Dict, spaces.Box]:
    """The single-block observation and action spaces for ``n`` blocks."""
    obs = spaces.Dict({
        "observation": spaces.Box(-10.0, 10.0, (5 + 2 * (n - 1),), np.float32),
        "achieved_goal": spaces.Box(-10.0, 10.0, (4,), np.float32),
        "desired_goal": spaces.Box(-10.0, 10.0, (4,), np.float32),
    })
    return obs, spaces.Box(-1.0, 1.0, (3,), np.float32)


def _check_view_env(env: Any) -> Any:
    """The unwrapped manipulator environment at command level, or a ConfigurationError."""
    u = env.unwrapped
    if getattr(getattr(u, "embodiment", None), "name", None) != VIEW_PLATFORM or \
            getattr(u, "command_layer", None) is None:
        raise ConfigurationError("the per-block command view needs Jabberwocky-Manipulator-v0 "
                                 "with control='commands'", argument="env")
    return u


class BlockCommands:
    """Per-block observations, rewards and commands of one command-level manipulator.

    Args:
        env: the (unwrapped) manipulator environment at ``control="commands"``.
        scale: position scale of the learner's inputs.
        dead_zone: moves within this fraction of the tolerances are stays, in [0, 1].
    """

    def __init__(self, env: Any, scale: float = DEFAULT_SCALE,
                 dead_zone: float = DEFAULT_DEAD_ZONE) -> None:
        u = _check_view_env(env)
        if not scale > 0:
            raise ConfigurationError(f"scale must be > 0, got {scale!r}", argument="scale")
        if not 0.0 <= dead_zone <= 1.0:
            raise ConfigurationError(f"dead_zone must be in [0, 1], got {dead_zone!r}",
                                     argument="dead_zone")
        self.scale = float(scale)
        self.dead_zone = float(dead_zone)
        self.blocks = BlockView(u, self.scale)
        self.layer = u.command_layer
        self.n = self.blocks.n
        self.check_aspects()

    def check_aspects(self) -> None:
        """Every block constrains the same aspects (the goal encoding has no per-block flag).

        Raises:
            ConfigurationError: the metric's blocks differ in their aspects.
        """
        if len({a[:2] for a in self.blocks.aspects}) != 1:
            raise ConfigurationError("the per-block command view needs a metric whose blocks all "
                                     "constrain the same aspects (position, angle)",
                                     argument="metrics")

    def observe(self, obs: dict[str, NDArray[Any]]) -> dict[str, NDArray[np.float32]]:
        """The environment's observation -> ``(N, ...)`` per-block observations."""
        parts = self.blocks.parts(obs)
        ach, des = parts["achieved"], parts["desired"]
        s, c = self.scale, _CENTER

        def scaled(p: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.column_stack([(p[:, 0] - c) * s, (p[:, 1] - c) * s, p[:, 2], p[:, 3]])

        a, d = scaled(ach), scaled(des)
        rows = [np.concatenate([a[i], [parts["progress"]], np.delete(a[:, :2], i, axis=0).ravel()])
                for i in range(self.n)]
        return {"observation": np.clip(np.array(rows), -10.0, 10.0).astype(np.float32),
                "achieved_goal": a.astype(np.float32), "desired_goal": d.astype(np.float32)}

    def moves(self, action: NDArray[Any]) -> bool:
        """Whether a block's ``(3,)`` action leaves the dead zone (a pick-and-place)."""
        a = np.clip(np.asarray(action, np.float64).reshape(3), -1.0, 1.0)
        b = self.blocks
        return bool(np.hypot(a[0], a[1]) * self.layer.reach > self.dead_zone * b.position_tolerance
                    or abs(a[2]) * np.pi > self.dead_zone * b.angle_tolerance)

    def command(self, i: int, action: NDArray[Any]) -> NDArray[np.float32]:
        """The environment's action that picks block ``i`` and places it as ``action``'s
        ``dx, dy, dtheta`` say."""
        a = np.clip(np.asarray(action, np.float32).reshape(3), -1.0, 1.0)
        return np.array([self.layer.select_value(i), a[0], a[1], a[2]], np.float32)

    def parking_spot(self, parts: dict[str, Any], j: int) -> NDArray[np.float64] | None:
        """The nearest place ``(x, y)`` (m) for block ``j`` that is out of everyone's way, or
        None.

        Candidates lie on a :data:`PARK_GRID` grid over the table, far enough from its edges
        for ``j``'s footprint in any heading, within one command's reach of ``j``
        (``|dx|, |dy| <= reach``) and inside the arm's reach.  A spot keeps the two
        half diagonals plus :data:`PARK_CLEARANCE` from every other block where it lies and
        from every target of the current sub-goal other than ``j``'s own: circles rather
        than footprints, so the heading the block arrives in does not matter.
        """
        ach, des = parts["achieved"], parts["desired"]
        r = self.blocks.half_diagonals
        emb = self.layer.embodiment
        edge = r[j] + 0.5 * PARK_CLEARANCE
        xs = np.arange(edge, emb.workspace.width - edge + 1e-9, PARK_GRID)
        ys = np.arange(edge, emb.workspace.height - edge + 1e-9, PARK_GRID)
        if not len(xs) or not len(ys):
            return None
        gx, gy = (g.ravel() for g in np.meshgrid(xs, ys))
        here = ach[j, :2]
        ok = (np.abs(gx - here[0]) <= self.layer.reach) & (np.abs(gy - here[1]) <= self.layer.reach)
        others = [k for k in range(self.n) if k != j]
        for centres in (ach[others, :2], des[others, :2]):
            for (cx, cy), rk in zip(centres, r[others]):
                ok &= np.hypot(gx - cx, gy - cy) >= r[j] + rk + PARK_CLEARANCE
        for idx in np.flatnonzero(ok)[np.argsort(np.hypot(gx[ok] - here[0], gy[ok] - here[1]),
                                                 kind="stable")]:
            spot = np.array([gx[idx], gy[idx]])
            if np.allclose(emb.clamp_target([spot[0], spot[1], 0.1, 0.0])[:2], spot, atol=1e-6):
                return spot
        return None

    def noop(self) -> NDArray[np.float32]:
        """A command that moves nothing (block 0, zero displacement): no simulation step."""
        return np.array([self.layer.select_value(0), 0.0, 0.0, 0.0], np.float32)

    def reward(self, achieved: NDArray[Any], desired: NDArray[Any]) -> NDArray[np.float64]:
        """Minus the goal error between ``(..., 4)`` scaled goals (m)."""
        return np.asarray(self.blocks.goal_reward(achieved, desired))


class PerBlockCommandVecEnv(OneEnvVecEnv):
    """One command-level manipulator seen as ``N`` single-block goal environments (module doc).

    Args:
        env: a ``Jabberwocky-Manipulator-v0`` environment with ``control="commands"``
            (wrappers such as ``Monitor`` are kept for stepping).
        scale: position scale of the per-block inputs (rewards stay in metres).
        dead_zone: moves within this fraction of the tolerances are stays, in [0, 1].
    """

    def __init__(self, env: Any, scale: float = DEFAULT_SCALE,
                 dead_zone: float = DEFAULT_DEAD_ZONE) -> None:
        self.env = env
        self.view = self.view_class(env, scale, dead_zone)
        self.n = self.view.n
        obs_space, act_space = self.spaces()
        super().__init__(self.n, obs_space, act_space)
        self._actions = np.zeros((self.n, 3), np.float32)
        self._obs: dict[str, NDArray[np.float32]] | None = None
        self._seed: int | None = None

    #: the per-block observations, commands and rewards
    view_class: type[BlockCommands] = BlockCommands

    def spaces(self) -> tuple[spaces.Dict, spaces.Box]:
        """The single-block observation and action spaces."""
        return command_block_spaces(self.n)

    # ----------------------------------------------------------- VecEnv API
    def reset(self) -> dict[str, NDArray[np.float32]]:  # type: ignore[override]
        """Reset the environment (seeded once by :meth:`seed`)."""
        obs, _ = self.env.reset(seed=self._seed)
        self._seed = None
        self._obs = self.view.observe(obs)
        return self._obs

    def step_async(self, actions: NDArray[Any]) -> None:
        """Store the ``(N, 3)`` actions."""
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.n, 3)

    def step_wait(self) -> Any:
        """Execute the moved blocks' commands in report order (see the module doc)."""
        if self._obs is None:
            self.reset()
        assert self._obs is not None
        before = self._obs
        moved = [self.view.moves(a) for a in self._actions]
        commands = [self.view.command(i, self._actions[i]) for i in range(self.n) if moved[i]]
        sim_steps, taken, terminated, truncated, info = 0, 0, False, False, {}
        for command in commands or [self.view.noop()]:
            obs, _, terminated, truncated, info = self.env.step(command)
            taken += 1
            sim_steps += int(info.get("sim_steps", 0))
            if terminated or truncated:
                break
        split = self.view.observe(obs)
        rewards = self.view.reward(split["achieved_goal"], before["desired_goal"])
        done = bool(terminated or truncated)
        infos: list[dict[str, Any]] = [
            {"is_success": bool(info.get("is_success", False)), "moved": bool(moved[i]),
             "TimeLimit.truncated": bool(truncated and not terminated),
             "sim_steps": sim_steps, "env_steps": taken} for i in range(self.n)]
        if done:
            split = self._end_episode(split, infos, info)
        self._obs = split
        return split, rewards.astype(np.float32), np.full(self.n, done), infos

    def compute_reward(self, achieved_goal: NDArray[Any], desired_goal: NDArray[Any],
                       info: Any) -> NDArray[np.float64]:
        """The per-block reward for ``(..., 4)`` scaled goals (vectorised, for HER)."""
        return self.view.reward(achieved_goal, desired_goal)



class PerBlockCommandPolicy:
    """A shared single-block command model acting on the real environment (module doc).

    ``predict(obs)`` takes the environment's observation and returns one
    ``(4,)`` command, like an SB3 model's ``predict``.

    Args:
        model: the trained SB3 model (single-block spaces).
        env: the environment it acts on (its command layer names the blocks).
        scale: the position scale the model was trained with.
        dead_zone: the dead zone it was trained with.
    """

    #: the platform this view acts on
    platform = VIEW_PLATFORM
    #: the per-block observations and commands
    view_class: type[BlockCommands] = BlockCommands

    def __init__(self, model: Any, env: Any, scale: float = DEFAULT_SCALE,
                 dead_zone: float = DEFAULT_DEAD_ZONE) -> None:
        self.model = model
        self.view = self.view_class(env, scale, dead_zone)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)

    def predict(self, obs: dict[str, NDArray[Any]], deterministic: bool = True) -> tuple[Any, None]:
        """The command of the first moved block (report order) whose target is free, else of
        the first moved block, or a no-op (module doc)."""
        actions, _ = self.model.predict(self.view.observe(obs), deterministic=deterministic)
        actions = np.asarray(actions, dtype=np.float32).reshape(self.view.n, 3)
        moved = [i for i in range(self.view.n) if self.view.moves(actions[i])]
        if not moved:
            return self.view.noop(), None
        parts = self.view.blocks.parts(obs)
        free = [i for i in moved if target_free(self.view.blocks, parts, i)]
        if not free:
            room = self.make_room(obs, parts, moved[0], deterministic)
            if room is not None:
                return room, None
        i = (free or moved)[0]
        return self.view.command(i, actions[i]), None

    def make_room(self, obs: dict[str, NDArray[Any]], parts: dict[str, Any], i: int,
                  deterministic: bool = True) -> NDArray[np.float32] | None:
        """The command that parks the first block covering block ``i``'s target (module doc),
        or None (no such block, no parking spot, or the model would not move it there)."""
        cover = covering_blocks(self.view.blocks, parts, i)
        if not cover:
            return None
        j = cover[0]
        ach = parts["achieved"]
        spot = self.view.parking_spot(parts, j)
        if spot is None:
            return None
        waypoint = {**obs, "desired_goal": np.array(obs["desired_goal"], np.float32, copy=True)}
        goal = waypoint["desired_goal"].reshape(self.view.n, 4)
        goal[j] = (spot[0], spot[1], ach[j, 2], ach[j, 3])  # there, in the heading it has
        actions, _ = self.model.predict(self.view.observe(waypoint), deterministic=deterministic)
        action = np.asarray(actions, dtype=np.float32).reshape(self.view.n, 3)[j]
        return self.view.command(j, action) if self.view.moves(action) else None
