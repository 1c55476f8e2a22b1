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
model's effect).  Each body's layer lives beside its embodiment, with its
vocabulary and what transfers documented there
(:mod:`alice_gym.bodies.robots.commands`: way-points;
:mod:`alice_gym.bodies.manipulator.commands`: pick-and-place); its environment
class names it (``command_layer_class``).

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

from alice_gym.core.errors import ConfigurationError

__all__ = [
    "CommandLayer",
    "NOOP_DISTANCE",
    "NOOP_ANGLE",
]

#: A command moving less than this (m) and turning less than :data:`NOOP_ANGLE` is a no-op.
NOOP_DISTANCE = 1e-3
#: See :data:`NOOP_DISTANCE` (rad).
NOOP_ANGLE = math.radians(0.5)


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
    #: The width of one object's part of an action (:meth:`split`, :meth:`compose`); None
    #: where actions do not split per object.
    object_width: int | None = None
    #: Whether an object's part can turn it (its last column is the turn).
    turns: bool = False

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

    def split(self, actions: NDArray[np.floating[Any]]) -> list[tuple[NDArray[np.int64], NDArray[np.float32]]]:
        """Per object, ``(step indices, (L_i, object_width) rows)``: the part of each command
        of ``(L, dim)`` ``actions`` that acts on that object, no-op parts left out.

        A part re-targeted to object ``j`` by :meth:`compose` acts on ``j`` as it acted on
        its own object (effects relative to the object, collisions aside): what lets the
        ALICE library store one object's sequence and apply it to another.
        """
        raise NotImplementedError(f"{type(self).__name__} does not split actions per object")

    def compose(self, parts: list[tuple[int, NDArray[np.floating[Any]]]]) -> NDArray[np.float32]:
        """The ``(L, dim)`` commands that perform each ``(object index, part rows)`` on that
        object (the inverse of :meth:`split`; see there)."""
        raise NotImplementedError(f"{type(self).__name__} does not compose per-object parts")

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
