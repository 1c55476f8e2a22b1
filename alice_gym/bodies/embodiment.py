"""The interface every target embodiment implements.

An embodiment owns its simulator (MuJoCo, pymunk, ...) and knows nothing of
gymnasium or torch.  Environments (``alice_gym.bodies``) wrap one embodiment
each; the ALICE loop reaches it only through the environment.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.core.errors import InputError
from alice_gym.core.numeric import fmt
from alice_gym.core.workspace import Workspace

__all__ = [
    "Embodiment",
    "ScriptedController",
    "ASPECTS",
    "snapshot_keys",
    "snapshot_array",
    "snapshot_int",
    "finite_array",
    "check_masses_and_frictions",
]

#: Effect aspects an embodiment may be able to match.
ASPECTS = ("displacement", "orientation")




def snapshot_keys(state: Any, keys: Sequence[str], what: str, argument: str = "state") -> None:
    """Check that ``state`` is a mapping with every key of a ``what`` snapshot.

    Raises:
        InputError: not a mapping, or a key is missing (named with the full key list).
    """
    listed = ", ".join(repr(k) for k in keys)
    if not isinstance(state, Mapping):
        raise InputError(f"not a snapshot of this {what}: expected a dict with keys {listed} "
                         f"(from get_state()), got {type(state).__name__}", argument=argument)
    missing = [k for k in keys if k not in state]
    if missing:
        raise InputError(f"not a snapshot of this {what}: missing key(s) "
                         f"{', '.join(repr(k) for k in missing)} (expected {listed})",
                         argument=argument)


#: the range of a body's mass (kg) and of a friction coefficient that physical properties accept
MAX_MASS = 100.0
MAX_FRICTION = 10.0


def check_masses_and_frictions(properties: dict[str, NDArray[np.float64]],
                               frictions: Sequence[str], argument: str) -> None:
    """``properties["masses"]`` in ``(0, 100]`` kg and each of ``frictions`` in ``[0, 10]``
    (the variants' physical properties, :mod:`alice_gym.bodies.variants`).

    Raises:
        InputError: naming ``argument``, the key, its range and the values given.
    """
    masses = properties["masses"]
    if not np.all((masses > 0.0) & (masses <= MAX_MASS)):
        raise InputError(f"'masses' must be in (0, {MAX_MASS:g}] kg, got {masses.tolist()}",
                         argument=argument)
    for key in frictions:
        if not np.all((properties[key] >= 0.0) & (properties[key] <= MAX_FRICTION)):
            raise InputError(f"{key!r} must be in [0, {MAX_FRICTION:g}], got "
                             f"{np.ravel(properties[key]).tolist()}", argument=argument)


def finite_array(value: Any, shape: tuple[int, ...], argument: str, *, prefix: str = "",
                 integer: bool = False) -> NDArray[Any]:
    """``value`` as a new finite float64 (or, with ``integer``, int64) array of exactly ``shape``.

    Raises:
        InputError: naming ``argument`` (``prefix`` starts the message): not
            numeric, another shape, NaN or infinite entries, or non-integers.
    """
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{prefix}must be a numeric array of shape {shape}, got "
                         f"{type(value).__name__}", argument=argument) from None
    if arr.shape != shape:
        raise InputError(f"{prefix}must have shape {shape}, got {arr.shape}", argument=argument)
    if not np.isfinite(arr).all():
        raise InputError(f"{prefix}must be finite, got NaN or infinity", argument=argument)
    if integer:
        if not np.all(arr == np.round(arr)) or np.any(np.abs(arr) > 2.0**62):
            raise InputError(f"{prefix}must hold integers", argument=argument)
        return arr.astype(np.int64)
    return arr


def snapshot_array(state: Mapping[str, Any], key: str, shape: tuple[int, ...], what: str, *,
                   argument: str = "state", integer: bool = False) -> NDArray[Any]:
    """``state[key]`` checked by :func:`finite_array`, for a ``what`` snapshot.

    Raises:
        InputError: not numeric, another shape, or NaN or infinite entries.
    """
    return finite_array(state[key], shape, argument, integer=integer,
                        prefix=f"not a snapshot of this {what}: {key!r} ")


def snapshot_int(state: Mapping[str, Any], key: str, low: int, high: int, what: str, *,
                 argument: str = "state") -> int:
    """``state[key]`` as an int in ``[low, high]`` (``bool`` and floats are rejected).

    Raises:
        InputError: not an integer, or out of range.
    """
    value = state[key]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InputError(f"not a snapshot of this {what}: {key!r} must be an integer, got "
                         f"{type(value).__name__} {value!r:.40}", argument=argument)
    if not low <= int(value) <= high:
        raise InputError(f"not a snapshot of this {what}: {key!r} = {fmt(value)} is out of range "
                         f"{low}..{high}", argument=argument)
    return int(value)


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
        blocked_move_policy: how this body gets a block past others, as the solver's
            blocked-move policy (:data:`alice_gym.core.motion.BLOCKED_POLICIES`): ``"stop"``
            (the report's 9.3 simulation: it cannot), ``"clamp"`` (it lifts the block over
            them), ``"plan"`` (it drives around them).  The analytic generating mechanism
            plans with it (:class:`alice_gym.alice.generators.AnalyticMechanism`).
        plot_style: how the recipe figures draw its objects (``style`` of
            :func:`alice_gym.core.viz.plot_recipe`): ``"blocks"`` (footprint outlines,
            the default) or ``"robots"`` (circles).
        effect_frame: the frame its effect keys use when the loop's ``effect_frame``
            is ``"auto"`` (:class:`alice_gym.alice.loop.LoopConfig`): ``"world"`` (the
            default) or ``"imitator"``.

    A subclass's class-level :attr:`aspects` are those it matches when built with
    its default arguments (what ``alice-gym imitate`` runs).
    """

    name: str = "embodiment"
    objects: tuple[str, ...]
    workspace: Workspace
    aspects: frozenset[str] = frozenset(ASPECTS)
    control_dt: float = 0.02
    blocked_move_policy: str = "stop"
    plot_style: str = "blocks"
    effect_frame: str = "world"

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
        """Restore a snapshot taken by :meth:`get_state`.

        Anything else (not a dict, a missing key, an array of another shape, a
        NaN or infinite entry) raises :class:`~alice_gym.core.errors.InputError`
        before anything changes.
        """

    @abstractmethod
    def fault(self) -> str | None:
        """A description of a fault (object off the table, unstable physics), or None."""

    @abstractmethod
    def render(self, width: int = 480, height: int = 480) -> NDArray[np.uint8]:
        """An ``(height, width, 3)`` RGB image of the current state."""

    @abstractmethod
    def commands(self, recipe: Any) -> dict[str, Any]:
        """Target-specific, JSON-serialisable action commands for a :class:`~alice_gym.core.recipe.Recipe`."""

    @abstractmethod
    def controller(self, commands: dict[str, Any]) -> ScriptedController:
        """A scripted controller that executes ``commands`` (the analytic generating mechanism)."""

    def tool_path(self, commands: dict[str, Any]) -> NDArray[np.float64] | None:
        """``(M, 2)`` way-points (x, y) of a tool that ``commands`` move, in order, for the
        commands figure; None (the default) for a body without one."""
        return None

    def close(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Release simulator resources (renderers)."""
