"""Snapshots: an environment's simulation and episode state, taken and restored exactly.

:class:`StateEnv`, the third layer of :class:`~alice_gym.bodies.env.JabberwockyEnv`:
``get_state`` / ``set_state``, ``begin_subgoal`` (what the ALICE loop needs at
every sub-goal) and pickling as constructor arguments plus a snapshot.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alice_gym.bodies.embodiment import finite_array, snapshot_array, snapshot_int, snapshot_keys
from alice_gym.bodies.task import encode_poses
from alice_gym.bodies.variant_env import VariantEnv
from alice_gym.core.errors import InputError
from alice_gym.core.numeric import pose_range_problem

__all__ = ["StateEnv"]


class StateEnv(VariantEnv):
    """The state layer: snapshots of the simulation and the episode's bookkeeping."""

    variant: str | None
    _fault: str | None
    _init_kwargs: dict[str, Any]

    def get_state(self) -> dict[str, Any]:
        """A snapshot of the simulation and the episode's bookkeeping (see :meth:`set_state`).

        After a physics fault that left NaN or infinite values in the body's
        state, the snapshot holds them and :meth:`set_state` rejects it.
        ``"variant"`` holds the variant's name and this episode's physical
        properties (:attr:`variant_properties`), which :meth:`set_state` gives
        the embodiment back.
        """
        return {
            "embodiment": self.embodiment.get_state(),
            "k": self._k,
            "steps": self._steps,
            "targets": self._targets.copy(),
            "chain": self._chain.copy(),
            "subgoal_start": self._subgoal_start.copy(),
            "start": self._start.copy(),
            "fault": self._fault,
            "achievements": [dict(a) for a in self.achievements],
            "variant": {"name": self.variant, "properties": self.variant_properties},
        }

    _STATE_KEYS = ("embodiment", "k", "steps", "targets", "chain", "subgoal_start", "start",
                   "fault", "achievements", "variant")
    _ACHIEVEMENT_KEYS = ("k", "step", "poses", "targets", "values")

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a snapshot from :meth:`get_state` exactly.

        Every field is checked before anything is changed, so a bad snapshot
        raises :class:`~alice_gym.core.errors.InputError` and leaves the environment
        as it was (the embodiment validates its own part first too).  The
        episode's fault is the snapshot's: restoring a snapshot taken before a
        physics fault clears the fault.

        Raises:
            InputError: ``state`` is not a dict with every key of
                :meth:`get_state`; a pose array has another shape or a NaN or
                infinite entry; ``k`` or ``steps`` is not an integer in range;
                ``fault`` is not None or a string; ``achievements`` is not a list
                of records; ``variant`` names another variant or holds invalid
                physical properties.
        """
        what = "environment"
        n, k_count = self.n_objects, self._n_subgoals
        snapshot_keys(state, self._STATE_KEYS, what)
        k = snapshot_int(state, "k", 0, k_count, what)
        steps = snapshot_int(state, "steps", 0, 2**62, what)
        targets = snapshot_array(state, "targets", (n, 3), what)
        chain = snapshot_array(state, "chain", (k_count, n, 3), what)
        subgoal_start = snapshot_array(state, "subgoal_start", (n, 3), what)
        start = snapshot_array(state, "start", (n, 3), what)
        for key, poses in (("targets", targets), ("chain", chain),
                           ("subgoal_start", subgoal_start), ("start", start)):
            problem = pose_range_problem(poses)
            if problem is not None:
                raise InputError(f"not a snapshot of this {what}: {key!r}: {problem}",
                                 argument="state")
        fault = state["fault"]
        if fault is not None and not isinstance(fault, str):
            raise InputError(f"not a snapshot of this {what}: 'fault' must be None or a string, "
                             f"got {type(fault).__name__}", argument="state")
        raw = state["achievements"]
        if not isinstance(raw, (list, tuple)):
            raise InputError(f"not a snapshot of this {what}: 'achievements' must be a list, got "
                             f"{type(raw).__name__}", argument="state")
        for j, record in enumerate(raw):
            snapshot_keys(record, self._ACHIEVEMENT_KEYS, f"{what} (achievement {j})")
        achievements = [dict(a) for a in raw]
        props = self._snapshot_properties(state["variant"], what)
        before = self._properties
        if props is not None:
            self._apply_properties(props)  # a no-op when they are this episode's already
        try:
            self.embodiment.set_state(state["embodiment"])
        except Exception:
            if props is not None:
                self._apply_properties(before)
            raise
        self._k, self._steps, self._chain = k, steps, chain
        self._set_targets(targets)
        self._subgoal_start, self._start, self._fault = subgoal_start, start, fault
        self.achievements = achievements
        self._last_errors = self._goal_errors(encode_poses(self.safe_poses()))

    def _snapshot_properties(self, raw: Any, what: str) -> dict[str, NDArray[np.float64]] | None:
        """The checked physical properties of a snapshot's ``"variant"`` (None: the body has none)."""
        snapshot_keys(raw, ("name", "properties"), f"{what} (variant)")
        if raw["name"] != self.variant:
            raise InputError(f"not a snapshot of this {what}: it is of variant {raw['name']!r:.40}, "
                             f"this environment's is {self.variant!r}", argument="state")
        if not self._default_properties:
            return None
        checked: dict[str, NDArray[np.float64]] = self.embodiment.check_physical_properties(
            raw["properties"], argument="state")
        return checked

    def begin_subgoal(self, k: int, targets: ArrayLike,
                      subgoal_start: ArrayLike | None = None) -> None:
        """Make sub-goal ``k`` current with the given metric targets, without stepping.

        What the ALICE loop needs at every sub-goal, whether or not the previous
        one was achieved: the same as :meth:`set_state` of the current snapshot
        with ``k``, ``targets`` and ``subgoal_start`` replaced, without rebuilding
        the simulation.  ``subgoal_start`` defaults to the current poses.

        Raises:
            InputError: ``k`` not an integer in ``0..K``; ``targets`` or
                ``subgoal_start`` not finite ``(N, 3)`` poses within the valid
                coordinate and angle ranges (:mod:`alice_gym.core.numeric`).
        """
        n, k_count = self.n_objects, self._n_subgoals
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= k_count:
            raise InputError(f"sub-goal index {k!r} out of range 0..{k_count}", argument="k")
        t = finite_array(targets, (n, 3), "targets")
        poses = self.safe_poses()
        start = (poses.copy() if subgoal_start is None
                 else finite_array(subgoal_start, (n, 3), "subgoal_start"))
        for name, value in (("targets", t), ("subgoal_start", start)):
            problem = pose_range_problem(value)
            if problem is not None:
                raise InputError(problem, argument=name)
        self._k = int(k)
        self._set_targets(t)
        self._subgoal_start = start
        self._last_errors = self._goal_errors(encode_poses(poses))

    def __getstate__(self) -> dict[str, Any]:
        """Pickle as constructor arguments plus a simulation snapshot (EzPickle-style)."""
        return {
            "init_kwargs": self._init_kwargs,
            "snapshot": self.get_state() if getattr(self, "_np_random", None) is not None else None,
            "np_random": None if getattr(self, "_np_random", None) is None
            else self.np_random.bit_generator.state,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Rebuild from the constructor arguments and restore the snapshot."""
        type(self).__init__(self, **state["init_kwargs"])
        if state["np_random"] is not None:
            self.reset()
            self.np_random.bit_generator.state = state["np_random"]
        if state["snapshot"] is not None:
            self.set_state(state["snapshot"])
