"""The embodiment-independent imitation recipe (report 4, footnote 4; 9.3).

A :class:`Recipe` holds, for every sub-goal ``k`` and object ``i``, the metric's
target pose, the pose the solver could actually reach in the 2D workspace, the
path from the previous sub-goal's achieved pose to it, and the residual metric
value.  Sub-goal 0 is the demonstration's first frame: its path starts at the
imitator's start configuration (absolute metrics make an initial adjustment
there, report 10.1).

JSON schema (``format: "alice-gym/recipe"``, ``version: 1``)::

    {
      "format": "alice-gym/recipe", "version": 1,
      "objects": ["red", "green", "blue"],
      "metrics": "red=absolute_displacement+orientation,...",
      "granularity": "fine",
      "on_blocked": "stop",
      "order": ["red", "green", "blue"],     # the solver's per-sub-goal order
      "start": {name: [x, y, theta]},
      "subgoals": [
        {"frame": int,
         "targets":   {name: [x, y, theta]},
         "achieved":  {name: [x, y, theta]},
         "paths":     {name: [[x, y, theta], ...]},
         "residuals": {name: float}}
      ]
    }

Metres and radians throughout; floats are written with ``repr`` precision so
that a round trip is exact.  Reading checks every field for consistency (see
:meth:`Recipe.from_dict`) and bounds the file (:data:`MAX_RECIPE_BYTES`,
:data:`alice_gym.core.io.MAX_JSON_DEPTH`); every failure is a
:class:`~alice_gym.core.errors.RecipeError` naming the file.
"""

from __future__ import annotations

import json
import math
import os
import reprlib
from dataclasses import dataclass, field
from os import PathLike
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.core.demonstration import MAX_NAME_LENGTH
from alice_gym.core.errors import MetricSpecError, RecipeError, choices_text
from alice_gym.core.io import atomic_write_text, load_json_file, parse_json_text
from alice_gym.core.metrics import parse_metrics
from alice_gym.core.motion import BLOCKED_POLICIES
from alice_gym.core.numeric import pose_range_problem
from alice_gym.core.subgoals import GRANULARITIES

__all__ = ["Recipe", "RECIPE_FORMAT", "RECIPE_VERSION", "MAX_RECIPE_BYTES", "PATH_TOLERANCE",
           "STILL_POSITION", "STILL_ANGLE"]

RECIPE_FORMAT = "alice-gym/recipe"
RECIPE_VERSION = 1
#: The default bound of :meth:`Recipe.from_json`: the most bytes of a recipe file.
MAX_RECIPE_BYTES = 64 << 20
#: How closely a path's ends must meet the poses they join (relative to the
#: coordinates' magnitude, at least 1 m or 1 rad): the solver drops way-points
#: within ``numpy.allclose`` of the previous one, so an end may differ slightly.
PATH_TOLERANCE = 1e-4
#: Within these (m, rad) of its previous pose an object does not move in a sub-goal
#: (:meth:`Recipe.moves`).
STILL_POSITION = 1e-4
STILL_ANGLE = math.radians(0.1)


@dataclass(frozen=True)
class Recipe:
    """Per sub-goal, per object: target, achieved pose, path and residual.

    Attributes:
        objects: object names ``(N,)``.
        metrics: the metric spec string used.
        granularity: the sub-goal granularity used.
        frames: ``(K,)`` demonstration frame of each sub-goal.
        start: ``(N, 3)`` imitator start configuration.
        targets: ``(K, N, 3)`` metric minimisers.
        achieved: ``(K, N, 3)`` poses actually reached in the workspace.
        paths: ``paths[k][i]`` is a ``(P, 3)`` array of way-points from the
            previous achieved pose (or the start) to ``achieved[k, i]``.
        residuals: ``(K, N)`` metric value at the achieved pose (0 = met).
        on_blocked: the blocked-move policy used.
        order: the order in which the solver moved the objects within each
            sub-goal (objects under ``relative_position`` last); an embodiment
            that moves one object at a time must follow it for the recipe's
            collision-freeness to hold.  Empty means ``objects`` order.
    """

    objects: tuple[str, ...]
    metrics: str
    granularity: str
    frames: NDArray[np.int64]
    start: NDArray[np.float64]
    targets: NDArray[np.float64]
    achieved: NDArray[np.float64]
    paths: tuple[tuple[NDArray[np.float64], ...], ...]
    residuals: NDArray[np.float64]
    on_blocked: str = "stop"
    order: tuple[str, ...] = ()
    info: dict[str, Any] = field(default_factory=dict, compare=False)

    def __len__(self) -> int:
        return int(len(self.frames))

    # -- serialisation -------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dictionary of the documented schema."""

        def pose(p: NDArray[np.float64]) -> list[float]:
            return [float(v) for v in p]

        subgoals = []
        for k in range(len(self.frames)):
            subgoals.append(
                {
                    "frame": int(self.frames[k]),
                    "targets": {n: pose(self.targets[k, i]) for i, n in enumerate(self.objects)},
                    "achieved": {n: pose(self.achieved[k, i]) for i, n in enumerate(self.objects)},
                    "paths": {
                        n: [pose(w) for w in self.paths[k][i]] for i, n in enumerate(self.objects)
                    },
                    "residuals": {n: float(self.residuals[k, i]) for i, n in enumerate(self.objects)},
                }
            )
        return {
            "format": RECIPE_FORMAT,
            "version": RECIPE_VERSION,
            "objects": list(self.objects),
            "metrics": self.metrics,
            "granularity": self.granularity,
            "on_blocked": self.on_blocked,
            "order": list(self.order or self.objects),
            "start": {n: pose(self.start[i]) for i, n in enumerate(self.objects)},
            "subgoals": subgoals,
        }

    def to_json(self, path: str | PathLike[str] | None = None, *, indent: int | None = 1) -> str:
        """Serialise to a JSON string; also write it atomically to ``path`` if given."""
        text = json.dumps(self.to_dict(), indent=indent, allow_nan=False)
        if path is not None:
            atomic_write_text(path, text + "\n")
        return text

    @classmethod
    def from_dict(cls, data: Any, *, source: str | None = None) -> Recipe:
        """Build a recipe from the documented dictionary; validates every field.

        Checked: the format and version; no unknown fields; ``objects`` a
        non-empty list of distinct names; ``metrics`` a spec that
        :func:`alice_gym.core.metrics.parse_metrics` accepts for those objects;
        ``granularity`` one of :data:`alice_gym.core.subgoals.GRANULARITIES` or
        ``"custom"``; ``on_blocked`` one of :data:`alice_gym.core.motion.BLOCKED_POLICIES`;
        ``order`` a permutation of ``objects``; at least one sub-goal, with
        non-negative integer frames in strictly increasing order; every
        per-object mapping (``start``, ``targets``, ``achieved``, ``paths``,
        ``residuals``) naming exactly ``objects``; poses ``[x, y, theta]`` of
        finite numbers; residuals finite and ``>= 0``; every path at least one
        way-point, from the previous achieved pose (or the start) to the
        achieved pose (within :data:`PATH_TOLERANCE`, angles modulo 2 pi).

        Raises:
            RecipeError: naming ``source`` (or ``<recipe>``) and the field.
        """
        where = source or "<recipe>"
        _check_recipe_header(data, where)
        objects = _object_names(data["objects"], "objects", where)
        metrics = data["metrics"]
        if not isinstance(metrics, str):
            raise RecipeError(f"'metrics' must be a spec string, got {_short(metrics)}", path=where)
        try:
            parse_metrics(metrics, objects)
        except MetricSpecError as exc:
            raise RecipeError(f"'metrics': {exc.reason}", path=where) from None
        granularity = data["granularity"]
        if granularity not in _GRANULARITIES or not isinstance(granularity, str):
            raise RecipeError(
                f"unknown granularity {_short(granularity)}; valid: {choices_text(_GRANULARITIES)}",
                path=where,
            )
        on_blocked = data.get("on_blocked", "stop")
        if on_blocked not in BLOCKED_POLICIES or not isinstance(on_blocked, str):
            raise RecipeError(
                f"unknown 'on_blocked' {_short(on_blocked)}; valid: "
                f"{choices_text(BLOCKED_POLICIES)}",
                path=where,
            )
        order = _object_names(data.get("order", list(objects)), "order", where)
        if sorted(order) != sorted(objects):
            raise RecipeError(
                f"'order' {list(order)} must list each of 'objects' {list(objects)} once",
                path=where,
            )
        start = _poses_of(data["start"], objects, "start", where)
        raw_subgoals = data["subgoals"]
        if not isinstance(raw_subgoals, list) or not raw_subgoals:
            raise RecipeError("malformed recipe: 'subgoals' must be a non-empty list", path=where)
        parts = [_subgoal(raw, k, objects, where) for k, raw in enumerate(raw_subgoals)]
        frames = np.array([p[0] for p in parts], dtype=np.int64)
        if np.any(np.diff(frames) <= 0):
            k = int(np.flatnonzero(np.diff(frames) <= 0)[0]) + 1
            raise RecipeError(
                f"subgoals[{k}].frame {frames[k]} does not follow subgoals[{k - 1}].frame "
                f"{frames[k - 1]}: frames must increase",
                path=where,
            )
        achieved = np.array([p[2] for p in parts], dtype=np.float64).reshape(-1, len(objects), 3)
        paths = tuple(p[3] for p in parts)
        _check_path_ends(paths, start, achieved, objects, where)
        return cls(
            objects=objects,
            metrics=metrics,
            granularity=granularity,
            frames=frames,
            start=start,
            targets=np.array([p[1] for p in parts], dtype=np.float64).reshape(achieved.shape),
            achieved=achieved,
            paths=paths,
            residuals=np.array([p[4] for p in parts], dtype=np.float64).reshape(achieved.shape[:2]),
            on_blocked=on_blocked,
            order=order,
        )

    @classmethod
    def from_json(
        cls, text_or_path: str | PathLike[str], *, max_bytes: int = MAX_RECIPE_BYTES
    ) -> Recipe:
        """Read a recipe from a JSON string or from a file path.

        A string that starts with ``{`` (after white space) is JSON text; any
        other string or path names a file, of at most ``max_bytes`` bytes
        (default :data:`MAX_RECIPE_BYTES`, 64 MiB).  The document may nest at
        most :data:`alice_gym.core.io.MAX_JSON_DEPTH` deep; then :meth:`from_dict`
        checks every field.

        Raises:
            RecipeError: naming the file (and line, for invalid JSON): missing,
                a directory, unreadable, too large, empty, not UTF-8 text (an
                npz or npy file is named as such), invalid or too deeply nested
                JSON, or any field :meth:`from_dict` rejects.
        """
        text = os.fspath(text_or_path) if isinstance(text_or_path, PathLike) else text_or_path
        if not isinstance(text, str):
            raise RecipeError(
                f"expected JSON text or a file path, got {_short(text)}", path="<recipe>"
            )
        if isinstance(text_or_path, PathLike) or not text.lstrip().startswith("{"):
            doc = load_json_file(
                text, error=RecipeError, max_bytes=max_bytes, what="recipe JSON file"
            )
            return cls.from_dict(doc, source=text)
        doc = parse_json_text(text, error=RecipeError, path="<recipe>", what="recipe JSON document")
        return cls.from_dict(doc, source=None)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Recipe):
            return NotImplemented
        return (
            self.objects == other.objects
            and self.metrics == other.metrics
            and self.granularity == other.granularity
            and self.on_blocked == other.on_blocked
            and tuple(self.order or self.objects) == tuple(other.order or other.objects)
            and np.array_equal(self.frames, other.frames)
            and np.array_equal(self.start, other.start)
            and np.array_equal(self.targets, other.targets)
            and np.array_equal(self.achieved, other.achieved)
            and np.array_equal(self.residuals, other.residuals)
            and len(self.paths) == len(other.paths)
            and all(
                len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
                for a, b in zip(self.paths, other.paths)
            )
        )

    __hash__ = None  # type: ignore[assignment]

    def moves(self, k: int, *, position_tolerance: float = STILL_POSITION,
              angle_tolerance: float = STILL_ANGLE) -> list[int]:
        """Indices of objects whose pose changes during sub-goal ``k``, in :attr:`order`.

        Objects that need no change are left out (report 9.4.2: "that object is
        ignored").
        """
        prev = self.start if k == 0 else self.achieved[k - 1]
        out = []
        names = self.order or self.objects
        for i in (self.objects.index(o) for o in names):
            d = np.hypot(*(self.achieved[k, i, :2] - prev[i, :2]))
            a = abs(math.remainder(float(self.achieved[k, i, 2] - prev[i, 2]), 2 * math.pi))
            if d > position_tolerance or a > angle_tolerance:
                out.append(i)
        return out


# ------------------------------------------------------------------ validation

_FIELDS = ("format", "version", "objects", "metrics", "granularity", "on_blocked", "order",
           "start", "subgoals")  # fmt: skip
_REQUIRED = ("objects", "metrics", "granularity", "start", "subgoals")
_SUBGOAL_FIELDS = ("frame", "targets", "achieved", "paths", "residuals")
_GRANULARITIES = (*GRANULARITIES, "custom")
_MAX_FRAME = 2**63 - 1
_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlevel = 3


def _short(value: Any) -> str:
    """A bounded ``repr`` for messages (however large or deep ``value`` is)."""
    try:
        return _REPR.repr(value)
    except ValueError:  # an integer beyond sys.get_int_max_str_digits()
        return f"<a {type(value).__name__} too long to show>"


def _check_recipe_header(data: Any, where: str) -> None:
    """The top level: an object of the documented fields, this format and version."""
    if not isinstance(data, dict):
        raise RecipeError("top level must be a JSON object", path=where)
    if data.get("format") != RECIPE_FORMAT:
        raise RecipeError(
            f"'format' must be {RECIPE_FORMAT!r}, got {_short(data.get('format'))}", path=where
        )
    version = data.get("version")
    if version != RECIPE_VERSION or not isinstance(version, int) or isinstance(version, bool):
        raise RecipeError(
            f"unsupported version {_short(version)} (this alice-gym reads version "
            f"{RECIPE_VERSION})",
            path=where,
        )
    unknown = [f for f in data if f not in _FIELDS]
    if unknown:
        raise RecipeError(
            f"unknown field(s) {', '.join(_short(f) for f in unknown[:5])}; valid: "
            f"{choices_text(_FIELDS)}",
            path=where,
        )
    missing = [f for f in _REQUIRED if f not in data]
    if missing:
        raise RecipeError(
            f"malformed recipe: missing field(s) {', '.join(map(repr, missing))}", path=where
        )


def _object_names(value: Any, name: str, where: str) -> tuple[str, ...]:
    """A non-empty list of distinct, non-empty object names."""
    if (
        not isinstance(value, list)
        or not value
        or not all(isinstance(o, str) and o.strip() for o in value)
    ):
        raise RecipeError(f"{name!r} must be a non-empty list of object names", path=where)
    for o in value:  # the names a demonstration may have
        if o != o.strip() or "," in o or not o.isprintable() or len(o) > MAX_NAME_LENGTH:
            raise RecipeError(
                f"{name!r}: object names must be printable strings of at most {MAX_NAME_LENGTH} "
                f"characters, without commas or surrounding spaces, got {_short(o)}", path=where)
    if len(set(value)) != len(value):
        raise RecipeError(f"{name!r} names an object twice: {_short(value)}", path=where)
    return tuple(value)


def _per_object(value: Any, objects: tuple[str, ...], name: str, where: str) -> list[Any]:
    """The values of a ``{object: value}`` mapping that names exactly ``objects``."""
    if not isinstance(value, dict):
        raise RecipeError(f"malformed recipe: {name} must be an object {{name: ...}}", path=where)
    if set(value) != set(objects):
        missing = [o for o in objects if o not in value]
        extra = [o for o in value if o not in objects]
        what = "; ".join(
            part for part in (
                f"missing {choices_text(missing)}" if missing else "",
                f"unknown {choices_text(str(o)[:40] for o in extra[:5])}" if extra else "",
            ) if part
        )  # fmt: skip
        raise RecipeError(
            f"malformed recipe: {name}: {what}; expected exactly the objects "
            f"{choices_text(objects)}",
            path=where,
        )
    return [value[o] for o in objects]


def _numbers(value: Any, size: int, name: str, where: str) -> list[float]:
    """A list of ``size`` finite JSON numbers."""
    if (
        not isinstance(value, list)
        or len(value) != size
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        shape = "[x, y, theta]" if size == 3 else f"{size} numbers"
        raise RecipeError(f"{name} must be {shape}, got {_short(value)}", path=where)
    try:
        out = [float(v) for v in value]
    except OverflowError:
        out = [math.inf]
    if not all(math.isfinite(v) for v in out):
        raise RecipeError(f"{name} must be finite numbers, got {_short(value)}", path=where)
    return out


def _poses_of(value: Any, objects: tuple[str, ...], name: str, where: str) -> NDArray[np.float64]:
    """``(N, 3)`` poses from ``{object: [x, y, theta]}``."""
    poses = _per_object(value, objects, name, where)
    out = np.array(
        [_numbers(p, 3, f"{name}.{o}", where) for o, p in zip(objects, poses)], dtype=np.float64
    ).reshape(len(objects), 3)
    for o, pose in zip(objects, out):
        _check_pose_range(pose, f"{name}.{o}", where)
    return out


def _check_pose_range(poses: NDArray[np.float64], name: str, where: str) -> None:
    """Poses within the documented ranges (:func:`alice_gym.core.numeric.pose_range_problem`)."""
    problem = pose_range_problem(poses)
    if problem is not None:
        raise RecipeError(f"{name}: {problem}", path=where)


def _subgoal(raw: Any, k: int, objects: tuple[str, ...], where: str) -> tuple[Any, ...]:
    """One sub-goal: ``(frame, targets, achieved, paths, residuals)``."""
    name = f"subgoals[{k}]"
    if not isinstance(raw, dict):
        raise RecipeError(f"malformed recipe: {name} must be an object", path=where)
    if set(raw) != set(_SUBGOAL_FIELDS):
        missing = [f for f in _SUBGOAL_FIELDS if f not in raw]
        extra = [str(f)[:40] for f in raw if f not in _SUBGOAL_FIELDS]
        what = "; ".join(
            part for part in (
                f"missing field(s) {choices_text(missing)}" if missing else "",
                f"unknown field(s) {choices_text(extra[:5])}" if extra else "",
            ) if part
        )  # fmt: skip
        raise RecipeError(
            f"malformed recipe: {name}: {what}; expected exactly {choices_text(_SUBGOAL_FIELDS)}",
            path=where,
        )
    frame = raw["frame"]
    if isinstance(frame, bool) or not isinstance(frame, int) or not 0 <= frame <= _MAX_FRAME:
        raise RecipeError(
            f"{name}.frame must be a non-negative integer (a demonstration frame index), "
            f"got {_short(frame)}",
            path=where,
        )
    targets = _poses_of(raw["targets"], objects, f"{name}.targets", where)
    achieved = _poses_of(raw["achieved"], objects, f"{name}.achieved", where)
    residuals = _per_object(raw["residuals"], objects, f"{name}.residuals", where)
    res = [_numbers([r], 1, f"{name}.residuals.{o}", where)[0] for o, r in zip(objects, residuals)]
    for o, r in zip(objects, res):
        if r < 0:
            raise RecipeError(f"{name}.residuals.{o} must be >= 0 (a metric value), got {r!r}",
                              path=where)  # fmt: skip
    paths = []
    for o, p in zip(objects, _per_object(raw["paths"], objects, f"{name}.paths", where)):
        if not isinstance(p, list) or not p:
            raise RecipeError(
                f"{name}.paths.{o} must be a non-empty list of [x, y, theta]", path=where
            )
        points = [_numbers(w, 3, f"{name}.paths.{o}[{j}]", where) for j, w in enumerate(p)]
        path = np.array(points, dtype=np.float64).reshape(-1, 3)
        _check_pose_range(path, f"{name}.paths.{o}", where)
        paths.append(path)
    return frame, targets, achieved, tuple(paths), res


def _close_poses(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    """Whether two poses agree within :data:`PATH_TOLERANCE` (angles modulo 2 pi)."""
    scale = PATH_TOLERANCE * (1.0 + max(abs(float(a[0])), abs(float(a[1])), 1.0))
    turn = abs(math.remainder(float(a[2]) - float(b[2]), 2 * math.pi))
    return bool(abs(float(a[0]) - float(b[0])) <= scale and abs(float(a[1]) - float(b[1])) <= scale
                and turn <= PATH_TOLERANCE * (1.0 + abs(float(a[2]))))  # fmt: skip


def _check_path_ends(
    paths: tuple[tuple[NDArray[np.float64], ...], ...],
    start: NDArray[np.float64],
    achieved: NDArray[np.float64],
    objects: tuple[str, ...],
    where: str,
) -> None:
    """Each path runs from the previous achieved pose (or the start) to the achieved pose."""
    for k, row in enumerate(paths):
        prev = start if k == 0 else achieved[k - 1]
        for i, path in enumerate(row):
            name = f"subgoals[{k}].paths.{objects[i]}"
            before = "start" if k == 0 else f"subgoals[{k - 1}].achieved"
            if not _close_poses(path[0], prev[i]):
                raise RecipeError(f"{name} does not begin at {before}.{objects[i]}", path=where)
            if not _close_poses(path[-1], achieved[k, i]):
                raise RecipeError(
                    f"{name} does not end at subgoals[{k}].achieved.{objects[i]}", path=where
                )
