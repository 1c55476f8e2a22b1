"""What the ALICE layer needs of an environment: :class:`ImitationEnv` and its parts.

The loop (:func:`alice_gym.alice.loop.run`) and the generating mechanisms
(:mod:`alice_gym.alice.generators`) talk to an environment only through these
protocols, so that any environment with these members can be imitated in: the
suite's :class:`~alice_gym.bodies.env.JabberwockyEnv` has every one of them
(``tests/alice/test_protocol.py`` checks both bodies, at both control levels).

=====================  =====================================================
:class:`ImitationEnv`  the task (sub-goals, metric, tolerances), episodes
                       (``reset``, ``step``, ``begin_subgoal``, snapshots) and
                       the imitator's body
:class:`ImitatorBody`  the imitator's embodiment: its objects' poses, its
                       proprioception, a fast physics rollout and its own
                       scripted controller
:class:`CommandLevel`  the command layer at ``control="commands"``: one action
                       is one command
=====================  =====================================================
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from alice_gym.core.metrics import MetricSpec
from alice_gym.core.types import Subgoals
from alice_gym.core.workspace import Workspace

__all__ = ["ImitationEnv", "ImitatorBody", "CommandLevel", "ActionBox", "Controller"]


class ActionBox(Protocol):
    """The bounds of the action space (a Gymnasium ``Box``)."""

    @property
    def low(self) -> NDArray[Any]:
        """The lowest value of each action dimension."""
        ...

    @property
    def high(self) -> NDArray[Any]:
        """The highest value of each action dimension."""
        ...


class Controller(Protocol):
    """A body's scripted controller for one recipe (``ImitatorBody.controller``)."""

    def act(self, embodiment: Any) -> NDArray[np.floating[Any]] | None:
        """The next low-level action from the body's current state, or None when done."""
        ...


@runtime_checkable
class ImitatorBody(Protocol):
    """The imitator's embodiment, as the loop and the mechanisms use it.

    A body may also have ``imitation_footprints`` (``(N, 2)``, the imitator's own
    footprints, which the analytic mechanism plans with where the demonstration's
    do not fit); it is optional.
    """

    @property
    def name(self) -> str:
        """The platform's short name (``"manipulator"``, ``"robots"``)."""
        ...

    @property
    def effect_frame(self) -> str:
        """The frame of its effect keys when the loop's ``effect_frame`` is ``"auto"``."""
        ...

    @property
    def blocked_move_policy(self) -> str:
        """How this body gets a block past others (the solver's ``on_blocked``)."""
        ...

    def object_poses(self) -> NDArray[np.float64]:
        """``(N, 3)`` the poses of the objects the imitator moves, now."""
        ...

    def proprioception(self) -> NDArray[np.float64]:
        """The body's own state (joint angles, wheel speeds, ...), as a flat array."""
        ...

    def rollout(self, actions: NDArray[np.floating[Any]]) -> NDArray[np.float64]:
        """Execute ``(L, A)`` clipped low-level actions: the object poses after each."""
        ...

    def fault(self) -> str | None:
        """What went wrong physically (e.g. a robot off the table), or None."""
        ...

    def commands(self, recipe: Any) -> dict[str, Any]:
        """The solver's recipe as this body's commands."""
        ...

    def controller(self, commands: dict[str, Any]) -> Any:
        """A scripted :class:`Controller` executing ``commands``."""
        ...


@runtime_checkable
class CommandLevel(Protocol):
    """The command layer of a command-level environment (one action is one command)."""

    def rollout(self, actions: NDArray[np.float32]) -> tuple[NDArray[np.float64], int, bool]:
        """Execute ``(L, A)`` commands: ``(poses (L, N, 3), low-level steps, fault)``."""
        ...

    def recipe_actions(self, recipe: Any) -> Iterator[NDArray[np.float32]]:
        """The solver's recipe as this layer's actions, one per command."""
        ...

    def groups(self) -> Sequence[tuple[Any, Any]]:
        """``(action dimensions, objects)`` pairs: which dimensions move which objects."""
        ...

    def categorical(self) -> Sequence[tuple[int, Any]]:
        """``(dimension, values)`` of each action dimension that takes one of a few values."""
        ...


@runtime_checkable
class ImitationEnv(Protocol):
    """An environment the ALICE loop can imitate in (the unwrapped environment).

    Every member is read-only here: an attribute of the environment satisfies it.
    Optional: ``scenario_name`` and ``control`` (recorded in a run's configuration
    when present).
    """

    @property
    def embodiment(self) -> ImitatorBody:
        """The imitator's body."""
        ...

    @property
    def command_layer(self) -> CommandLevel | None:
        """The command layer at ``control="commands"``, else None."""
        ...

    @property
    def subgoals(self) -> Subgoals:
        """The model's sub-goals (the demonstration's critical points)."""
        ...

    @property
    def metric_spec(self) -> MetricSpec:
        """The effect metric the sub-goals are scored by."""
        ...

    @property
    def angle_weight(self) -> float:
        """Metres per radian in the summed metric."""
        ...

    @property
    def position_tolerance(self) -> float:
        """A sub-goal's position tolerance (m)."""
        ...

    @property
    def angle_tolerance(self) -> float:
        """A sub-goal's angle tolerance (rad)."""
        ...

    @property
    def n_objects(self) -> int:
        """How many objects the imitator moves."""
        ...

    @property
    def granularity(self) -> str:
        """The sub-goal granularity (``"end"``, ``"coarse"``, ``"fine"``)."""
        ...

    @property
    def footprints(self) -> NDArray[np.float64]:
        """``(N, 2)`` the demonstration's block footprints (m)."""
        ...

    @property
    def workspace(self) -> Workspace:
        """The table."""
        ...

    @property
    def action_space(self) -> ActionBox:
        """The action bounds (a Gymnasium ``Box``)."""
        ...

    @property
    def default_sequence_length(self) -> int:
        """The longest sequence a mechanism proposes by default."""
        ...

    @property
    def subgoal_index(self) -> int:
        """The current sub-goal ``k`` (``len(subgoals)`` once all are done)."""
        ...

    @property
    def targets(self) -> NDArray[np.float64]:
        """``(N, 3)`` the current sub-goal's metric targets."""
        ...

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        """Start a new episode (``options`` may hold an ``imitator_start``)."""
        ...

    def step(self, action: NDArray[np.floating[Any]]) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Apply one action: ``(observation, reward, terminated, truncated, info)``."""
        ...

    def observe(self) -> Any:
        """The current observation, without stepping."""
        ...

    def get_state(self) -> dict[str, Any]:
        """A restorable snapshot of the simulation and the episode's bookkeeping."""
        ...

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a snapshot of :meth:`get_state`."""
        ...

    def begin_subgoal(self, k: int, targets: Any, subgoal_start: Any = None) -> None:
        """Make sub-goal ``k`` current with the given metric targets, without stepping."""
        ...

    def sample_start(self) -> NDArray[np.float64]:
        """A random valid imitator start, drawn from the environment's ``np_random``."""
        ...

    def safe_poses(self) -> NDArray[np.float64]:
        """The object poses to score after a fault (the last valid ones)."""
        ...
