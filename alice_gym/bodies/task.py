"""The task: a demonstration, a metric spec and a granularity as sub-goals, reward and success.

:class:`TaskEnv`, the first layer of :class:`~alice_gym.bodies.env.JabberwockyEnv`,
turns a demonstration, a metric spec and a granularity into a sequence of
sub-goals for one embodiment.  At each step the reward is
the negative weighted effect metric of the current sub-goal,

    reward = - sum_i [ e_pos,i + w_angle * e_angle,i ],

where ``e_pos,i`` (metres) and ``e_angle,i`` (radians, in [0, pi]) are object
``i``'s distances from the metric's minimiser (zero for an aspect its metric
does not use) and ``w_angle`` defaults to ``position_tolerance /
angle_tolerance`` metres per radian, so that the two tolerances weigh the same
(1 cm ~ 5 degrees by default).

Goal-conditioned observations follow Gymnasium-Robotics: ``achieved_goal`` is
the imitator's current object (or robot) poses and ``desired_goal`` the current
sub-goal's metric targets, both encoded per object as ``(x, y, cos theta, sin
theta)`` so that :meth:`compute_reward` is a function of the two alone and SB3's
``HerReplayBuffer`` can relabel goals.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from alice_gym.core import scenarios
from alice_gym.core.angles import wrap_angle
from alice_gym.core.demonstration import Demonstration
from alice_gym.core.errors import ConfigurationError, InputError, choices_text
from alice_gym.core.inference import infer_metrics
from alice_gym.core.metrics import MetricSpec
from alice_gym.core.numeric import fmt
from alice_gym.core.solver import ideal_targets
from alice_gym.core.types import Scenario, Subgoals
from alice_gym.core.workspace import (
    SCREEN_AMBIGUOUS,
    SCREEN_INVALID,
    Workspace,
    configuration_ok,
    configuration_screen,
)

__all__ = [
    "TaskEnv",
    "encode_poses",
    "decode_poses",
    "total_reward",
    "resolve_scenario",
    "infer_scenario_metrics",
    "displacement_spec",
    "matches_angles",
    "XY_LOW",
    "XY_HIGH",
]

#: Batches of at most this many goals: :meth:`JabberwockyEnv.compute_reward` row by row.
_ROW_BY_ROW = 16
#: Uniform tries of :meth:`TaskEnv.sample_start`, screened in batches of this many
#: (doubling, up to 16 times as many, as the tries fail).
_START_TRIES = 10_000
_START_BATCH = 32
#: Tries of each of :meth:`TaskEnv._fallback_start`'s two strategies.
_FALLBACK_TRIES = 200
#: Draws per block of :meth:`TaskEnv._sequential_start`, and the half-width (m, m, rad)
#: of its first draw about an anchor pose.
_BLOCK_TRIES = 100
_JITTER = np.array([0.01, 0.01, 0.05])
#: Bounds of encoded x, y coordinates (m): generous, beyond the table, since a
#: block may be pushed off it (the episode then ends).
XY_LOW, XY_HIGH = -1.0, 1.5


def encode_poses(poses: NDArray[np.floating[Any]]) -> NDArray[np.float32]:
    """``(..., N, 3)`` poses -> ``(..., 4N)`` float32 ``(x, y, cos theta, sin theta)`` per object."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 2 and p.shape[0] <= 16:  # one configuration: plain Python is faster
        out: list[float] = []
        lo, hi, cos, sin = XY_LOW, XY_HIGH, math.cos, math.sin
        for x, y, t in p.tolist():
            out += (lo if x < lo else hi if x > hi else x, lo if y < lo else hi if y > hi else y,
                    cos(t), sin(t))
        return np.array(out, dtype=np.float32)
    enc = np.empty(p.shape[:-1] + (4,), dtype=np.float32)
    np.clip(p[..., :2], XY_LOW, XY_HIGH, out=enc[..., :2], casting="same_kind")
    enc[..., 2] = np.cos(p[..., 2])
    enc[..., 3] = np.sin(p[..., 2])
    return enc.reshape(p.shape[:-2] + (-1,))


def decode_poses(encoded: NDArray[np.floating[Any]], n: int) -> NDArray[np.float64]:
    """Inverse of :func:`encode_poses`: ``(..., 4N)`` -> ``(..., N, 3)`` float64."""
    e = np.asarray(encoded, dtype=np.float64).reshape(np.shape(encoded)[:-1] + (n, 4))
    out = np.empty(e.shape[:-1] + (3,), dtype=np.float64)
    out[..., :2] = e[..., :2]
    out[..., 2] = np.arctan2(e[..., 3], e[..., 2])
    return out


def total_reward(pos_err: list[float], ang_err: list[float], angle_weight: float) -> float:
    """Minus the summed effect metric: one expression shared by step and compute_reward."""
    total = 0.0
    for p, a in zip(pos_err, ang_err):
        total += p + angle_weight * a
    return -total


#: what :func:`resolve_scenario` returns: ``(name, demonstration, imitator start, workspace,
#: default spec, granularity)``
Resolved = tuple[str, Any, NDArray[np.float64], Workspace, str | None, str]

#: scenarios whose default metric stays the environment's own (the report's runs, section 10)
REPORT_RUNS = ("report-run1", "report-run2")


def resolve_scenario(scenario: Any) -> Resolved:
    """``(name, demonstration, imitator start, workspace, default spec, granularity)``.

    The default spec is a task family's ``intended_metrics`` (what its demonstrator
    means), None for the report's runs and demonstration files: the environment's
    ``default_metrics`` then apply, as before the families existed.
    """

    if isinstance(scenario, Scenario) or (isinstance(scenario, str) and scenarios.is_spec(scenario)):
        sc = scenario if isinstance(scenario, Scenario) else scenarios.load(scenario)
        family = getattr(sc, "family", None) or sc.name
        intended = getattr(sc, "intended_metrics", "") or None
        return (sc.name, sc.demonstration, np.asarray(sc.imitator_start, dtype=np.float64),
                sc.workspace, None if family in REPORT_RUNS else intended, sc.granularity)
    if isinstance(scenario, (str, Path)) and (not str(scenario).strip() or Path(scenario).is_dir()):
        raise ConfigurationError(
            f"{scenario!r:.80} is neither a bundled scenario ({choices_text(scenarios.names())}) "
            "nor a demonstration file", argument="scenario")
    if isinstance(scenario, (str, Path)) and Path(scenario).exists():
        demo = Demonstration.load(scenario)
        return (Path(scenario).stem, demo, demo.poses[0].copy(), demo.workspace, None, "fine")
    raise ConfigurationError(
        f"{scenario!r} is neither a bundled scenario ({choices_text(scenarios.names())}) "
        "nor an existing demonstration file",
        argument="scenario",
    )


def infer_scenario_metrics(scenario: Any, granularity: str) -> Any:
    """``metrics="infer"``: :func:`alice_gym.core.inference.infer_metrics` on the scenario's
    demonstrations; a :class:`ConfigurationError` (argument ``metrics``) when
    it holds fewer than two or they cannot be compared."""

    sc = scenarios.load(scenario) if isinstance(scenario, str) and scenarios.is_spec(scenario) \
        else scenario
    demos = tuple(getattr(sc, "demonstrations", ()) or ())
    if len(demos) < 2:
        raise ConfigurationError(
            f"'infer' needs a scenario with several demonstrations of the task (e.g. "
            f"'line-up:demonstrations=3'); {getattr(sc, 'name', scenario)!r:.60} has "
            f"{max(1, len(demos))}", argument="metrics")
    try:
        return infer_metrics(demos, granularity)
    except InputError as exc:
        raise ConfigurationError(f"'infer': {exc.reason}", argument="metrics") from exc


def displacement_spec(spec: MetricSpec, objects: tuple[str, ...]) -> str:
    """``spec`` with its angular terms left out, per object (``none`` where nothing is left):
    the spec an embodiment that cannot match orientation imitates (the report's robots, 10.2)."""
    parts = []
    for name, m in zip(objects, spec.per_object):
        terms = "+".join(t.to_string() for t in m.displacement_terms) or "none"
        parts.append(f"{name}={terms}")
    return ",".join(parts)


def matches_angles(embodiment: Any) -> bool:
    """Whether ``embodiment`` accepts metrics with an angular aspect (see ``_check_aspects``)."""
    check = getattr(embodiment, "check_metrics_aspects", None)
    try:
        if check is not None:
            check(True)
    except ConfigurationError:
        return False
    return "orientation" in embodiment.aspects



class TaskEnv(gym.Env[dict[str, NDArray[np.float32]], NDArray[np.float32]]):
    """The task layer: sub-goals and their chained targets, the reward, success and the start.

    What it reads is set by :class:`~alice_gym.bodies.env.JabberwockyEnv`'s
    construction steps (the demonstration, the metric spec, the tolerances, the
    embodiment) and by its ``reset`` (the episode's sub-goal, targets and start).
    """

    embodiment: Any
    objects: tuple[str, ...]
    n_objects: int
    footprints: NDArray[np.float64]
    workspace: Workspace
    subgoals: Subgoals
    metric_spec: MetricSpec
    position_tolerance: float
    angle_tolerance: float
    angle_weight: float
    max_episode_steps: int
    start_margin: float
    require_feasible_start: bool
    achievements: list[dict[str, Any]]
    _n_subgoals: int
    _k: int
    _steps: int
    _targets: NDArray[np.float64]
    _chain: NDArray[np.float64]
    _subgoal_start: NDArray[np.float64]
    _desired: NDArray[np.float32]
    _desired_list: list[float]
    _last_errors: tuple[list[float], list[float]]
    _aspects: list[tuple[bool, bool, bool]]
    _err_fn: Any

    def _model_pair(self, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.subgoals.model_pair(k)

    def _target_chain(self, start: NDArray[np.float64]) -> NDArray[np.float64]:
        """Metric targets ``(K, N, 3)`` of every sub-goal, chained from ``start``.

        Sub-goal ``k``'s targets are the unobstructed solver's
        (:func:`alice_gym.core.solver.ideal_targets`) with the imitator's "before"
        configuration taken as sub-goal ``k-1``'s targets (the start for
        ``k = 0``): the desired goals are the recipe an unobstructed imitator
        would follow.  Anchoring each sub-goal on the previous *targets* rather
        than on wherever the imitator stood when the previous sub-goal counted
        as achieved keeps errors within tolerance from accumulating along the
        sequence.
        """
        chain = np.empty((self._n_subgoals, self.n_objects, 3))
        for k, targets in enumerate(self._chained_targets(start)):
            chain[k] = targets
        return chain

    def _chained_targets(self, start: NDArray[np.float64]) -> Iterator[NDArray[np.float64]]:
        """Each sub-goal's targets of :meth:`_target_chain` in turn, computed as they are
        asked for (so that a caller can stop at the first it rejects)."""
        previous = np.asarray(start, dtype=np.float64)
        for k in range(self._n_subgoals):
            before, after = self._model_pair(k)
            previous = ideal_targets(self.metric_spec, before, after, previous)
            yield previous

    def _achieved(self, pos_err: list[float], ang_err: list[float]) -> bool:
        return bool(max(pos_err) <= self.position_tolerance
                    and max(ang_err) <= self.angle_tolerance
                    and self._settled())

    def _settled(self) -> bool:
        """Whether the embodiment is in a state where a sub-goal may count (hook)."""
        return True

    def _goal_errors(self, achieved: NDArray[np.float32]) -> tuple[list[float], list[float]]:
        """Errors of the encoded achieved goal against the current desired goal.

        Computed on the float32 goals exactly as :meth:`compute_reward` does for
        one goal (:meth:`_single_goal_errors`), so that one evaluation per step
        serves the sub-goal test, ``info`` and a reward that equals
        ``compute_reward(achieved_goal, desired_goal, info)`` bit for bit.
        """
        return self._single_goal_errors(achieved.tolist(), self._desired_list)

    def _single_goal_errors(self, achieved: list[float], desired: list[float]
                            ) -> tuple[list[float], list[float]]:
        """Plain-Python errors of one encoded goal pair (fast for a handful of objects).

        The same formulas as :meth:`alice_gym.core.metrics.MetricSpec.batch_values`:
        position error ``hypot(dx, dy)``, angle error ``|wrap(dtheta)|`` (the min
        over a half turn for symmetric blocks), zero for unused aspects.
        """
        pos: list[float] = []
        ang: list[float] = []
        atan2, hypot, pi, two_pi = math.atan2, math.hypot, math.pi, 2.0 * math.pi
        for i, (use_pos, use_ang, sym) in enumerate(self._aspects):
            j = 4 * i
            pos.append(hypot(achieved[j] - desired[j], achieved[j + 1] - desired[j + 1])
                       if use_pos else 0.0)
            if use_ang:
                d = atan2(achieved[j + 3], achieved[j + 2]) - atan2(desired[j + 3], desired[j + 2])
                e = abs((d + pi) % two_pi - pi)
                ang.append(min(e, pi - e) if sym else e)
            else:
                ang.append(0.0)
        return pos, ang

    def _advance(self, poses: NDArray[np.float64], achieved: NDArray[np.float32] | None = None,
                 errors: tuple[list[float], list[float]] | None = None) -> int:
        """Move past every sub-goal already achieved; returns how many were passed.

        Leaves the errors against the (new) current sub-goal in ``self._last_errors``.
        """
        if achieved is None:
            achieved = encode_poses(poses)
        if errors is None:
            errors = self._goal_errors(achieved)
        passed = 0
        while self._k < self._n_subgoals and self._achieved(*errors):
            self.achievements.append({
                "k": self._k,
                "step": self._steps,
                "poses": poses.copy(),
                "targets": self._targets.copy(),
                "values": np.array(errors[0]) + self.angle_weight * np.array(errors[1]),
            })
            passed += 1
            self._k += 1
            if self._k < self._n_subgoals:
                self._subgoal_start = poses.copy()
                self._set_targets(self._chain[self._k])
                errors = self._goal_errors(achieved)
        self._last_errors = errors
        return passed

    def _set_targets(self, targets: NDArray[np.float64]) -> None:
        self._targets = targets
        self._desired = encode_poses(targets)
        self._desired_list = self._desired.tolist()

    @property
    def subgoal_index(self) -> int:
        """Index of the current sub-goal (``len(subgoals)`` once all are achieved)."""
        return self._k

    @property
    def target_chain(self) -> NDArray[np.float64]:
        """``(K, N, 3)`` every sub-goal's metric targets this episode (see :meth:`_target_chain`)."""
        return self._chain.copy()

    @property
    def targets(self) -> NDArray[np.float64]:
        """``(N, 3)`` the current sub-goal's metric targets."""
        return self._targets.copy()

    def sample_start(self) -> NDArray[np.float64]:
        """``(N, 3)`` a random start from ``self.np_random``: collision-free, and feasible.

        Feasible means that the unobstructed targets of every sub-goal chained
        from it (:meth:`_target_chain`) keep all footprints on the table and
        apart, so that the imitation can succeed; set
        ``require_feasible_start = False`` to accept any collision-free start.

        Up to 10,000 uniform draws of all the poses (each object ``start_margin``
        from the table's edges and from the others) are tried in order, screened in
        vectorised batches (:func:`~alice_gym.core.workspace.configuration_screen`,
        then :func:`~alice_gym.core.workspace.configuration_ok` and the feasibility
        test in order): the start and the random numbers used are exactly those of
        trying them one by one with ``configuration_problems``.  Only
        when none qualifies (crowded tables, where the loop used to raise)
        :meth:`_fallback_start` tries other placements, from the same generator.
        """
        m = self.start_margin
        if self.workspace.width - 2 * m < 0 or self.workspace.height - 2 * m < 0:
            self.np_random.uniform(m, self.workspace.width - m, self.n_objects)  # raises
        tried = 0
        while tried < _START_TRIES:
            size = min(_START_BATCH << min(tried // _START_BATCH, 4), _START_TRIES - tried)
            start = self._sample_batch(size)
            if start is not None:
                return start
            tried += size
        return self._fallback_start()

    def _uniform_batch(self, size: int) -> NDArray[np.float64]:
        """``(size, N, 3)`` the uniform starts of ``size`` tries, as ``rng.uniform`` per
        coordinate draws them (``low + (high - low) * u`` on the same doubles)."""
        n, m = self.n_objects, self.start_margin
        u = self.np_random.random((size, 3, n))
        w, h = self.workspace.width - m, self.workspace.height - m
        poses = np.empty((size, n, 3))
        poses[:, :, 0] = m + (w - m) * u[:, 0]
        poses[:, :, 1] = m + (h - m) * u[:, 1]
        poses[:, :, 2] = wrap_angle(-math.pi + (math.pi - -math.pi) * u[:, 2])
        return poses

    def _sample_batch(self, size: int) -> NDArray[np.float64] | None:
        """The first of ``size`` uniform tries that qualifies (see :meth:`sample_start`),
        with the generator left just after it, or None with all ``size`` tries used."""
        rng = self.np_random
        state = rng.bit_generator.state
        poses = self._uniform_batch(size)
        inflated = self.footprints + 2 * self.start_margin
        code, _, _ = configuration_screen(poses, inflated, self.workspace)
        for t in np.flatnonzero(code != SCREEN_INVALID):
            candidate = np.ascontiguousarray(poses[t])
            if code[t] == SCREEN_AMBIGUOUS and not configuration_ok(candidate, inflated,
                                                                     self.workspace):
                continue
            if not self.require_feasible_start or self._feasible(candidate):
                rng.bit_generator.state = state
                rng.random(3 * self.n_objects * (int(t) + 1))
                return candidate
        return None

    def _fallback_start(self) -> NDArray[np.float64]:
        """A start for a table too crowded for joint uniform draws (see :meth:`sample_start`).

        Tries, from ``self.np_random``, up to ``_FALLBACK_TRIES`` times each, in turn:
        :meth:`_moved_copy` (the demonstrator's start moved, turned and spread, which
        suits start-relative targets such as line-up's row) and
        :meth:`_sequential_start` (uniform, block by block, which suits many blocks
        with targets of their own, such as move-one's); a start qualifies as in
        :meth:`sample_start` (collision-free with ``start_margin``, and feasible).

        Raises:
            ConfigurationError: no such start found (one line: scenario, count, why).
        """
        inflated = self.footprints + 2 * self.start_margin
        for t in range(2 * _FALLBACK_TRIES):
            poses = self._sequential_start() if t % 2 else self._moved_copy()
            if poses is not None and configuration_ok(poses, inflated, self.workspace) and (
                    not self.require_feasible_start or self._feasible(poses)):
                return poses
        name = getattr(self, "scenario_name", None) or type(self).__name__
        raise ConfigurationError(
            f"{name!r} with {self.n_objects} objects: no collision-free, feasible start in "
            f"{_START_TRIES:,} uniform draws, {_FALLBACK_TRIES:,} block-by-block placements "
            f"and {_FALLBACK_TRIES:,} moved copies of the demonstrator's start (the blocks, "
            f"{fmt(2 * self.start_margin)} m apart, and their targets do not fit on the table; "
            "set require_feasible_start = False to drop feasibility)",
            argument="imitator_start",
        )

    def _sequential_start(self, anchor: NDArray[np.float64] | None = None
                          ) -> NDArray[np.float64] | None:
        """Poses placed block by block, each redrawn up to ``_BLOCK_TRIES`` times until
        clear of the table's margin and of the blocks placed before it; None when a
        block finds no place.  Uniform on the table, or, given ``anchor`` poses, drawn
        about the block's anchor pose within a box growing from ``_JITTER`` to twenty times it.
        """
        rng, n, m = self.np_random, self.n_objects, self.start_margin
        inflated = self.footprints + 2 * m
        low = np.array([m, m, -math.pi])
        high = np.array([self.workspace.width - m, self.workspace.height - m, math.pi])
        poses = np.empty((n, 3))
        for i in range(n):
            for attempt in range(_BLOCK_TRIES):
                if anchor is None:
                    poses[i] = rng.uniform(low, high)
                else:
                    reach = _JITTER * (1.0 + 19.0 * attempt / _BLOCK_TRIES)
                    poses[i] = anchor[i] + rng.uniform(-reach, reach)
                poses[i, 2] = wrap_angle(poses[i, 2])
                if configuration_ok(poses[:i + 1], inflated[:i + 1], self.workspace):
                    break
            else:
                return None
        return poses

    def _moved_copy(self) -> NDArray[np.float64] | None:
        """The demonstrator's start turned about its centre by a random angle and moved to
        a random place where it fits on the table, with the demonstration's later poses
        too when they can (a moved copy of the demonstration fits as a whole), then
        spread block by block until it is clear (:meth:`_sequential_start` about it)."""
        rng, m = self.np_random, self.start_margin
        base = np.asarray(self._model_pair(0)[0], dtype=np.float64)
        later = np.concatenate([self._model_pair(k)[1][:, :2] for k in range(self._n_subgoals)])
        angle = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(angle), math.sin(angle)
        rot = np.array([[c, s], [-s, c]])
        centre = base[:, :2].mean(axis=0)
        xy = (base[:, :2] - centre) @ rot
        top = np.array([self.workspace.width, self.workspace.height])
        lo, hi = m - xy.min(axis=0), top - m - xy.max(axis=0)
        pad = np.tile(0.5 * self.footprints.max(axis=1), self._n_subgoals)[:, None]
        moved = (later - centre) @ rot
        lo_all = np.maximum(lo, (pad - moved).max(axis=0))
        hi_all = np.minimum(hi, (top - pad - moved).min(axis=0))
        if np.all(lo_all <= hi_all):
            lo, hi = lo_all, hi_all
        shift = rng.uniform(np.minimum(lo, hi), np.maximum(lo, hi))
        return self._sequential_start(np.column_stack([xy + shift, base[:, 2] + angle]))

    def _feasible(self, start: NDArray[np.float64]) -> bool:
        """Do the chained targets from ``start`` stay on the table and apart at every sub-goal?

        The targets are those of :meth:`_target_chain`, computed one sub-goal at a
        time so that the first off-table or overlapping one ends the test.
        """
        return all(configuration_ok(targets, self.footprints, self.workspace)
                   for targets in self._chained_targets(start))

    def safe_poses(self) -> NDArray[np.float64]:
        """``(N, 3)`` current object poses, or the sub-goal's start poses where they are not finite.

        Safe to call after a fault (a diverged simulator): the result is always finite.
        """
        try:
            poses = np.asarray(self.embodiment.object_poses(), dtype=np.float64)
        except Exception:
            return self._subgoal_start.copy()
        bad = ~np.isfinite(poses)
        if bad.any():
            poses = np.where(bad, self._subgoal_start, poses)
        return poses

    def compute_reward(
        self, achieved_goal: NDArray[np.floating[Any]], desired_goal: NDArray[np.floating[Any]],
        info: Any,
    ) -> NDArray[np.float64] | float:
        """Vectorised reward: minus the summed effect metric of goals ``(..., 4N)``.

        Equals the reward :meth:`step` returns for the same achieved and desired
        goals; a batch of ``B`` goals gives shape ``(B,)``.  (The same errors as
        :meth:`alice_gym.core.metrics.MetricSpec.batch_values`.)  A batch of at most
        :data:`_ROW_BY_ROW` goals is computed row by row with :meth:`step`'s own
        formula, so that it equals the step's reward bit for bit (SB3's
        ``check_env`` compares them exactly); a larger batch (HER's) is
        vectorised, equal to within a few ulps (numpy's and math's ``atan2``
        and remainder may differ in the last bit).
        """
        if np.ndim(achieved_goal) == 1 and np.ndim(desired_goal) == 1:
            errors = self._single_goal_errors(np.asarray(achieved_goal, np.float32).tolist(),
                                              np.asarray(desired_goal, np.float32).tolist())
            return total_reward(*errors, self.angle_weight)
        if (np.ndim(achieved_goal) == 2 and np.shape(achieved_goal) == np.shape(desired_goal)
                and len(achieved_goal) <= _ROW_BY_ROW):
            rows = zip(np.asarray(achieved_goal, np.float32).tolist(),
                       np.asarray(desired_goal, np.float32).tolist())
            return np.array([total_reward(*self._single_goal_errors(a, d), self.angle_weight)
                             for a, d in rows], dtype=np.float64)
        achieved = decode_poses(achieved_goal, self.n_objects)
        desired = decode_poses(desired_goal, self.n_objects)
        pos, ang = self._err_fn(achieved, desired)
        total = np.sum(pos + self.angle_weight * ang, axis=-1)
        return np.asarray(-total, dtype=np.float64)

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any
                           ) -> bool | NDArray[np.bool_]:
        """Gymnasium-Robotics API: the goals match within tolerance on the last sub-goal.

        Per row for a batch of goals; like :meth:`step`, a match counts only
        while the body is at rest (``_settled``) and on the last sub-goal.
        """
        a = decode_poses(achieved_goal, self.n_objects)
        d = decode_poses(desired_goal, self.n_objects)
        pos_err, ang_err = self._err_fn(a, d)
        ok = ((pos_err <= self.position_tolerance).all(axis=-1)
              & (ang_err <= self.angle_tolerance).all(axis=-1))
        last = self._k >= self._n_subgoals - 1 and self._settled()
        ok = ok & last
        return bool(ok) if np.ndim(ok) == 0 else np.asarray(ok)

    def compute_truncated(self, achieved_goal: Any, desired_goal: Any, info: Any) -> bool:
        """True at the time limit (Gymnasium-Robotics API)."""
        return self._steps >= self.max_episode_steps
