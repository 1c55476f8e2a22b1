"""Core data types shared by every layer: demonstrations, sub-goals, scenarios.

Arrays follow the project's conventions: poses ``(T, N, 3)`` for trajectories
and ``(N, 3)`` for one configuration, ``(x, y, theta)`` in metres and radians
with theta wrapped to (-pi, pi], objects in the order of ``objects``.
Coordinates and angles must lie in the ranges of :mod:`alice_gym.core.numeric`
(``|x|, |y| <= 1000 m``, ``|theta| <= 10^4 rad``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from alice_gym.core.angles import wrap_angle
from alice_gym.core.errors import DemonstrationError
from alice_gym.core.numeric import pose_range_problem
from alice_gym.core.workspace import Workspace

__all__ = ["Subgoals", "Scenario", "check_poses_array"]


def check_poses_array(
    poses: object, n_objects: int | None = None, *, ndim: int = 3, argument: str = "poses"
) -> NDArray[np.float64]:
    """Validate and normalise a pose array: shape, finiteness, wrapped angles.

    Args:
        poses: array-like of shape ``(T, N, 3)`` (``ndim=3``) or ``(N, 3)`` (``ndim=2``).
        n_objects: expected ``N``, if known.
        ndim: 2 or 3.
        argument: the argument name used in error messages.

    Returns:
        A new float64 array with angles wrapped to (-pi, pi].

    Raises:
        DemonstrationError: a non-numeric, wrongly shaped or non-finite array, or a
            coordinate or angle outside the valid range (:mod:`alice_gym.core.numeric`).
    """
    try:
        arr = np.array(poses, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DemonstrationError(f"must be numeric, got {poses!r:.60}", argument=argument) from exc
    shape = "(T, N, 3)" if ndim == 3 else "(N, 3)"
    if arr.ndim != ndim or arr.shape[-1] != 3:
        raise DemonstrationError(f"must have shape {shape}, got {arr.shape}", argument=argument)
    if n_objects is not None and arr.shape[-2] != n_objects:
        raise DemonstrationError(
            f"has {arr.shape[-2]} objects, expected {n_objects}", argument=argument
        )
    if not np.all(np.isfinite(arr)):
        raise DemonstrationError("contains NaN or infinity", argument=argument)
    problem = pose_range_problem(arr)
    if problem is not None:
        raise DemonstrationError(problem, argument=argument)
    arr[..., 2] = wrap_angle(arr[..., 2])
    return arr


@dataclass(frozen=True)
class Subgoals:
    """Synchronised critical points of a demonstration (report 9.2.1).

    Attributes:
        objects: object names, in the demonstration's order.
        frames: ``(K,)`` indices into the demonstration's frames; always starts
            with the first frame and ends with the last.
        times: ``(K,)`` timestamps of those frames, seconds.
        poses: ``(K, N, 3)`` the model's poses at the critical points.
        granularity: the preset name (``"fine"``, ``"coarse"``, ``"end"``) or
            ``"custom"`` when explicit thresholds were given.
        direction_threshold: degrees, as used.
        rotation_threshold: degrees, as used.
        footprints: ``(N, 2)`` block footprints of the demonstration, if known.
        workspace: the demonstrator's table, if known.
    """

    objects: tuple[str, ...]
    frames: NDArray[np.int64]
    times: NDArray[np.float64]
    poses: NDArray[np.float64]
    granularity: str = "fine"
    direction_threshold: float = float("nan")
    rotation_threshold: float = float("nan")
    footprints: NDArray[np.float64] | None = None
    workspace: Workspace | None = None

    def __post_init__(self) -> None:
        if self.footprints is not None:
            fp = np.asarray(self.footprints, dtype=np.float64)
            if fp.shape != (len(self.objects), 2) or not np.all(np.isfinite(fp)) or np.any(fp <= 0):
                raise DemonstrationError(
                    f"footprints must be ({len(self.objects)}, 2) positive lengths, got {fp.shape}",
                    argument="subgoals.footprints",
                )
            object.__setattr__(self, "footprints", fp)
        if isinstance(self.objects, str) or not isinstance(self.objects, Sequence) or \
                not all(isinstance(o, str) for o in self.objects):
            raise DemonstrationError(f"objects must be a sequence of names, got "
                                     f"{self.objects!r:.60}", argument="subgoals.objects")
        try:
            frames = np.asarray(self.frames, dtype=np.int64)
            times = np.asarray(self.times, dtype=np.float64)
        except (TypeError, ValueError, OverflowError) as exc:
            raise DemonstrationError("frames and times must be numeric",
                                     argument="subgoals") from exc
        poses = check_poses_array(self.poses, len(self.objects), argument="subgoals.poses")
        if not np.all(np.isfinite(times)):
            raise DemonstrationError("times contain NaN or infinity", argument="subgoals.times")
        if frames.ndim != 1 or len(frames) != poses.shape[0] or times.shape != frames.shape:
            raise DemonstrationError(
                f"frames {frames.shape}, times {times.shape} and poses {poses.shape} disagree",
                argument="subgoals",
            )
        if frames.size and (frames[0] < 0 or np.any(np.diff(frames) <= 0)):
            raise DemonstrationError("frames must be non-negative and strictly increasing",
                                     argument="subgoals.frames")
        object.__setattr__(self, "objects", tuple(self.objects))
        object.__setattr__(self, "frames", frames)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "poses", poses)

    def __len__(self) -> int:
        return int(len(self.frames))

    def model_pair(self, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The model's ``(before, after)`` poses of sub-goal ``k``.

        Sub-goal 0 compares the first critical frame with itself (so that
        absolute metrics make their initial adjustment, report 10.1).
        """
        return self.poses[k - 1 if k > 0 else 0], self.poses[k]


@dataclass(frozen=True)
class Scenario:
    """A bundled or generated experiment: demonstration(s), the imitator's start, the table.

    Attributes:
        name: the scenario's name: a bundled name (``"report-run1"``), a family
            name (``"line-up"``) or a family spec string naming the parameters
            that differ from the family's defaults (``"line-up:seed=3,n_objects=4"``);
            :func:`alice_gym.scenarios.load` of it gives this scenario again.
        demonstration: the captured model behaviour (a ``Demonstration``); the
            first of :attr:`demonstrations`.
        imitator_start: ``(N, 3)`` the imitator's initial configuration.
        workspace: the imitator's table.
        description: free text.
        metrics: metric specs to use with this scenario; the first is the
            intended one for a generated family (for the report's runs: the
            specs of report section 10, in the report's order).
        granularity: the granularity preset to use with it.
        demonstrations: every demonstration of the same task (same intended
            effect) from different demonstrator starts; empty means
            ``(demonstration,)`` (filled in on construction).
        intended_metrics: the metric spec a demonstrator of the task means;
            empty means ``metrics[0]`` (or ``""`` without metrics).
        family: the task family (empty means ``name``).
        params: the family parameters used (every one, defaults included), so
            that ``alice_gym.scenarios.load(family, **params)`` regenerates it.
    """

    name: str
    demonstration: object  # alice_gym.core.demonstration.Demonstration (avoids an import cycle)
    imitator_start: NDArray[np.float64]
    workspace: Workspace = field(default_factory=Workspace)
    description: str = ""
    metrics: tuple[str, ...] = ()
    granularity: str = "fine"
    demonstrations: tuple[object, ...] = ()
    intended_metrics: str = ""
    family: str = ""
    params: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Fill the defaults that follow from other fields (see the attributes)."""
        demos = tuple(self.demonstrations)
        if not demos:
            demos = (self.demonstration,)
        elif demos[0] is not self.demonstration:
            raise DemonstrationError("demonstrations[0] must be the scenario's demonstration",
                                     argument="demonstrations")
        object.__setattr__(self, "demonstrations", demos)
        object.__setattr__(self, "metrics", tuple(self.metrics))
        if not self.intended_metrics and self.metrics:
            object.__setattr__(self, "intended_metrics", self.metrics[0])
        if not self.family:
            object.__setattr__(self, "family", self.name)
        object.__setattr__(self, "params", dict(self.params))
