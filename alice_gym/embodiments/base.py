"""The interface every target embodiment implements.

An embodiment owns its simulator (MuJoCo, pymunk, ...) and knows nothing of
gymnasium or torch.  Environments (``alice_gym.envs``) wrap one embodiment
each; the ALICE loop reaches it only through the environment.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.workspace import Workspace

__all__ = ["Embodiment", "ScriptedController", "ASPECTS"]

#: Effect aspects an embodiment may be able to match.
ASPECTS = ("displacement", "orientation")


class ScriptedController(ABC):
    """Turns target-specific action commands into low-level actions, one step at a time."""

    @abstractmethod
    def reset(self) -> None:
        """Restart from the first command."""

    @abstractmethod
    def act(self, embodiment: Embodiment) -> NDArray[np.float32] | None:
        """The next action in ``embodiment.action_low..action_high``, or None when finished."""

    @property
    @abstractmethod
    def done(self) -> bool:
        """True once every command has been executed."""


class Embodiment(ABC):
    """A simulated imitator body acting in the 2D table workspace.

    Attributes:
        name: short platform name (``"manipulator"``, ``"robots"``).
        objects: names of the tracked objects (or robots), report order.
        workspace: the table.
        aspects: effect aspects it can match (a subset of :data:`ASPECTS`).
        control_dt: seconds of simulated time per :meth:`step`.
    """

    name: str = "embodiment"
    objects: tuple[str, ...]
    workspace: Workspace
    aspects: frozenset[str] = frozenset(ASPECTS)
    control_dt: float = 0.02

    @property
    @abstractmethod
    def action_low(self) -> NDArray[np.float32]:
        """Lower bounds of one low-level action."""

    @property
    @abstractmethod
    def action_high(self) -> NDArray[np.float32]:
        """Upper bounds of one low-level action."""

    @abstractmethod
    def reset(self, poses: NDArray[np.float64]) -> None:
        """Place objects (or robots) at ``poses`` ``(N, 3)`` and the body at its home."""

    @abstractmethod
    def step(self, action: NDArray[np.floating[Any]]) -> None:
        """Apply one (already clipped, finite) action for ``control_dt`` seconds."""

    @abstractmethod
    def object_poses(self) -> NDArray[np.float64]:
        """Current ``(N, 3)`` table-plane poses of the objects (or robots)."""

    def rollout(self, actions: NDArray[np.floating[Any]]) -> NDArray[np.float64]:
        """Apply ``(L, A)`` (already clipped, finite) actions in turn; ``(L, N, 3)`` poses after each
        (a new array, which the caller may keep).

        The physics of ``L`` :meth:`step` calls, each followed by
        :meth:`object_poses`, for planners and generating mechanisms that score
        candidate sequences; embodiments may override it with a faster
        equivalent.
        """
        seq = np.asarray(actions)
        out: NDArray[np.float64] | None = None
        for t in range(seq.shape[0]):
            self.step(seq[t])
            poses = self.object_poses()
            if out is None:
                out = np.empty((seq.shape[0], *poses.shape), dtype=np.float64)
            out[t] = poses
        if out is None:
            return np.empty((0, *self.object_poses().shape), dtype=np.float64)
        return out

    @abstractmethod
    def proprioception(self) -> NDArray[np.float64]:
        """The body's own state as a flat vector (joint positions, velocities, suction...)."""

    @property
    @abstractmethod
    def proprioception_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Bounds (low, high) of :meth:`proprioception`."""

    @abstractmethod
    def get_state(self) -> dict[str, Any]:
        """A snapshot (numpy arrays and plain values) that :meth:`set_state` restores exactly."""

    @abstractmethod
    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a snapshot taken by :meth:`get_state`."""

    @abstractmethod
    def fault(self) -> str | None:
        """A description of a fault (object off the table, unstable physics), or None."""

    @abstractmethod
    def render(self, width: int = 480, height: int = 480) -> NDArray[np.uint8]:
        """An ``(height, width, 3)`` RGB image of the current state."""

    @abstractmethod
    def commands(self, recipe: Any) -> dict[str, Any]:
        """Target-specific, JSON-serialisable action commands for a :class:`~alice_gym.recipe.Recipe`."""

    @abstractmethod
    def controller(self, commands: dict[str, Any]) -> ScriptedController:
        """A scripted controller that executes ``commands`` (the analytic generating mechanism)."""

    def close(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Release simulator resources (renderers)."""
