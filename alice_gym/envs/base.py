"""The shared Gymnasium environment over one target embodiment.

:class:`JabberwockyEnv` turns a demonstration, a metric spec and a granularity
into a sequence of sub-goals for one embodiment.  At each step the reward is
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
from collections.abc import Callable
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from alice_gym.angles import wrap_angle
from alice_gym.embodiments.base import (
    Embodiment,
    check_range,
    finite_array,
    snapshot_array,
    snapshot_int,
    snapshot_keys,
)
from alice_gym.envs.command_control import CommandLayer, make_command_layer
from alice_gym.errors import ConfigurationError, InputError, choices_text
from alice_gym.metrics import MetricSpec, parse_metrics
from alice_gym.numeric import pose_range_problem
from alice_gym.solver import ideal_targets, solve_order
from alice_gym.subgoals import GRANULARITIES, extract_subgoals
from alice_gym.taxonomy import classify
from alice_gym.types import Scenario, Subgoals, check_poses_array
from alice_gym.workspace import Workspace, configuration_problems

__all__ = ["JabberwockyEnv", "encode_poses", "decode_poses", "GRANULARITIES"]

START_MODES = ("scenario", "random")
#: Keys :meth:`JabberwockyEnv.reset` accepts in ``options``.
RESET_OPTIONS = ("imitator_start",)
#: Documented ranges of the constructor's numbers (see the environments' Arguments).
MAX_POSITION_TOLERANCE = 1.0  # m: (0, 1]
MAX_ANGLE_WEIGHT = 1e3  # m/rad: [0, 1000]
MAX_EPISODE_STEPS = 10**9  # [1, 10^9]
MAX_START_MARGIN = 0.1  # m: [0, 0.1]
#: Batches of at most this many goals: :meth:`JabberwockyEnv.compute_reward` row by row.
_ROW_BY_ROW = 16
#: Bounds of encoded x, y coordinates (m): generous, beyond the table, since a
#: block may be pushed off it (the episode then ends).
_XY_LOW, _XY_HIGH = -1.0, 1.5


def encode_poses(poses: NDArray[np.floating[Any]]) -> NDArray[np.float32]:
    """``(..., N, 3)`` poses -> ``(..., 4N)`` float32 ``(x, y, cos theta, sin theta)`` per object."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 2 and p.shape[0] <= 16:  # one configuration: plain Python is faster
        out: list[float] = []
        lo, hi, cos, sin = _XY_LOW, _XY_HIGH, math.cos, math.sin
        for x, y, t in p.tolist():
            out += (lo if x < lo else hi if x > hi else x, lo if y < lo else hi if y > hi else y,
                    cos(t), sin(t))
        return np.array(out, dtype=np.float32)
    enc = np.empty(p.shape[:-1] + (4,), dtype=np.float32)
    np.clip(p[..., :2], _XY_LOW, _XY_HIGH, out=enc[..., :2], casting="same_kind")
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


def _total_reward(pos_err: list[float], ang_err: list[float], angle_weight: float) -> float:
    """Minus the summed effect metric: one expression shared by step and compute_reward."""
    total = 0.0
    for p, a in zip(pos_err, ang_err):
        total += p + angle_weight * a
    return -total


def _resolve_scenario(scenario: Any) -> tuple[str, Any, NDArray[np.float64], Workspace, tuple[str, ...], str]:
    from alice_gym import scenarios
    from alice_gym.demonstration import Demonstration

    if isinstance(scenario, Scenario) or (isinstance(scenario, str) and scenarios.is_spec(scenario)):
        sc = scenario if isinstance(scenario, Scenario) else scenarios.load(scenario)
        return (sc.name, sc.demonstration, np.asarray(sc.imitator_start, dtype=np.float64),
                sc.workspace, tuple(sc.metrics), sc.granularity)
    if isinstance(scenario, (str, Path)) and (not str(scenario).strip() or Path(scenario).is_dir()):
        raise ConfigurationError(
            f"{scenario!r:.80} is neither a bundled scenario ({choices_text(scenarios.names())}) "
            "nor a demonstration file", argument="scenario")
    if isinstance(scenario, (str, Path)) and Path(scenario).exists():
        demo = Demonstration.load(scenario)
        return (Path(scenario).stem, demo, demo.poses[0].copy(), demo.workspace, (), "fine")
    raise ConfigurationError(
        f"{scenario!r} is neither a bundled scenario ({choices_text(scenarios.names())}) "
        "nor an existing demonstration file",
        argument="scenario",
    )


class JabberwockyEnv(gym.Env[dict[str, NDArray[np.float32]], NDArray[np.float32]]):
    """Base class; see :class:`~alice_gym.envs.manipulator.ManipulatorEnv` and
    :class:`~alice_gym.envs.robots.RobotsEnv` for the tabled documentation."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "human"], "render_fps": 25}
    observation_space: spaces.Dict  # type: ignore[assignment]
    action_space: spaces.Box  # type: ignore[assignment]
    embodiment: Any
    _init_kwargs: dict[str, Any]
    #: per sub-goal step allowance used for the default ``max_episode_steps``
    steps_per_subgoal: int = 200
    #: per sub-goal command allowance at ``control="commands"`` (see :meth:`_commands_per_subgoal`)
    commands_per_subgoal: int = 4
    default_metrics: str = "relative_displacement"

    def __init__(
        self,
        scenario: str | Path | Scenario = "report-run1",
        metrics: str | MetricSpec | None = None,
        granularity: str | None = None,
        imitator_start: str | NDArray[np.floating[Any]] = "scenario",
        position_tolerance: float = 0.01,
        angle_tolerance: float = math.radians(5.0),
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        *,
        embodiment_factory: Callable[[tuple[str, ...], NDArray[np.float64], Workspace], Embodiment],
        angle_weight: float | None = None,
        start_margin: float = 0.02,
        commands: bool = False,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigurationError(
                f"unknown render_mode {render_mode!r}; valid: "
                f"{choices_text(self.metadata['render_modes'])} or None",
                argument="render_mode",
            )
        self.render_mode = render_mode
        self.position_tolerance = check_range(position_tolerance, "position_tolerance", 0.0,
                                              MAX_POSITION_TOLERANCE, unit="m", low_open=True)
        self.angle_tolerance = check_range(angle_tolerance, "angle_tolerance", 0.0, math.pi,
                                           unit="rad", low_open=True)
        self.angle_weight = (
            check_range(angle_weight, "angle_weight", 0.0, MAX_ANGLE_WEIGHT,
                        unit="metres per radian")
            if angle_weight is not None else self.position_tolerance / self.angle_tolerance
        )

        name, demo, start, workspace, _specs, default_granularity = _resolve_scenario(scenario)
        self.scenario_name = name
        self.demonstration = demo
        self.workspace = workspace
        self.objects: tuple[str, ...] = tuple(demo.objects)
        self.footprints = np.asarray(demo.footprints, dtype=np.float64)
        n = len(self.objects)
        self.n_objects = n

        if granularity is None:
            granularity = default_granularity
        if granularity not in GRANULARITIES:
            raise ConfigurationError(
                f"unknown granularity {granularity!r}; valid: {choices_text(GRANULARITIES)}",
                argument="granularity",
            )
        self.granularity = granularity
        self.subgoals: Subgoals = extract_subgoals(demo, granularity=granularity)
        self._n_subgoals = len(self.subgoals)
        self.metric_spec: MetricSpec = parse_metrics(metrics if metrics is not None else self.default_metrics,
                                              self.objects)
        self.correspondence_class = classify(self.metric_spec, granularity)
        self._order = solve_order(self.metric_spec)

        if isinstance(imitator_start, str):
            if imitator_start not in START_MODES:
                raise ConfigurationError(
                    f"unknown imitator_start {imitator_start!r}; valid: {choices_text(START_MODES)} "
                    "or an (N, 3) array",
                    argument="imitator_start",
                )
            self.start_mode = imitator_start
            self._fixed_start = start
        else:
            self.start_mode = "fixed"
            self._fixed_start = check_poses_array(imitator_start, n, ndim=2, argument="imitator_start")
            problems = configuration_problems(self._fixed_start, self.footprints, self.objects, workspace)
            if problems:
                raise ConfigurationError("; ".join(problems), argument="imitator_start")
        self.start_margin = check_range(start_margin, "start_margin", 0.0, MAX_START_MARGIN,
                                        unit="m")
        #: random starts must admit an unobstructed imitation (see _sample_start)
        self.require_feasible_start = True

        self._commands = bool(commands)
        if max_episode_steps is None:
            max_episode_steps = self.default_sequence_length * max(1, self._n_subgoals)
        self.max_episode_steps = check_range(max_episode_steps, "max_episode_steps", 1,
                                             MAX_EPISODE_STEPS, integer=True)

        self.embodiment = embodiment_factory(self.objects, self.footprints, workspace)
        self._check_aspects()

        #: the command layer at ``control="commands"`` (one command per step), else None
        self.command_layer: CommandLayer | None = None
        if self._commands:
            self.command_layer = make_command_layer(self.embodiment)
            low, high = self.command_layer.low, self.command_layer.high
        else:
            low = np.asarray(self.embodiment.action_low, dtype=np.float32)
            high = np.asarray(self.embodiment.action_high, dtype=np.float32)
        self.action_space = spaces.Box(low=low, high=high, dtype=np.float32)
        goal_low = np.tile(np.array([_XY_LOW, _XY_LOW, -1.0, -1.0], dtype=np.float32), n)
        goal_high = np.tile(np.array([_XY_HIGH, _XY_HIGH, 1.0, 1.0], dtype=np.float32), n)
        p_low, p_high = self.embodiment.proprioception_bounds
        # observation = proprioception, object poses, the model's effect at the
        # current sub-goal (dx, dy, cos dtheta, sin dtheta per object), progress k/K
        obs_low = np.concatenate([np.asarray(p_low, dtype=np.float32), goal_low,
                                  np.tile(np.array([-1.0, -1.0, -1.0, -1.0], np.float32), n),
                                  np.zeros(1, np.float32)])
        obs_high = np.concatenate([np.asarray(p_high, dtype=np.float32), goal_high,
                                   np.tile(np.array([1.0, 1.0, 1.0, 1.0], np.float32), n),
                                   np.ones(1, np.float32)])
        self._obs_low, self._obs_high = obs_low, obs_high
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(obs_low, obs_high, dtype=np.float32),
                "achieved_goal": spaces.Box(goal_low, goal_high, dtype=np.float32),
                "desired_goal": spaces.Box(goal_low, goal_high, dtype=np.float32),
            }
        )
        self._err_fn = self.metric_spec.error_function()
        self._action_shape = self.action_space.shape
        self._action_low = self.action_space.low
        self._action_high = self.action_space.high
        self._n_prop = len(p_low)
        self._obs_size = len(obs_low)
        model = self.subgoals.poses
        previous = np.concatenate([model[:1], model[:-1]])
        dtheta = model[..., 2] - previous[..., 2]
        self._effects = np.stack(
            [model[..., 0] - previous[..., 0], model[..., 1] - previous[..., 1],
             np.cos(dtheta), np.sin(dtheta)], axis=-1
        ).reshape(len(model), -1)
        self._last_errors: tuple[list[float], list[float]] = ([0.0] * n, [0.0] * n)
        self._aspects = list(zip(*(m.tolist() for m in self.metric_spec.aspect_masks())))
        self._desired = np.zeros(4 * n, dtype=np.float32)
        self._desired_list = self._desired.tolist()
        self._k = 0
        self._steps = 0
        self._targets = np.zeros((n, 3))
        self._chain = np.zeros((self._n_subgoals, n, 3))
        self._subgoal_start = np.zeros((n, 3))
        self._start = np.zeros((n, 3))
        self._fault: str | None = None
        self._human_figure: Any = None
        #: one record per achieved sub-goal this episode: ``k``, ``step``,
        #: ``poses``, ``targets`` and per-object metric ``values``
        self.achievements: list[dict[str, Any]] = []

    # ------------------------------------------------------------------ hooks
    @property
    def default_sequence_length(self) -> int:
        """Steps allowed per sub-goal by default: :attr:`steps_per_subgoal` low-level
        actions, or :meth:`_commands_per_subgoal` commands at ``control="commands"``.

        The default of ``max_episode_steps`` (times the number of sub-goals) and
        of the ALICE loop's longest sequence per sub-goal, sized per platform
        and control level so that the analytic mechanism finishes every
        sub-goal.
        """
        return self._commands_per_subgoal() if self._commands else int(self.steps_per_subgoal)

    def _commands_per_subgoal(self) -> int:
        """Commands allowed per sub-goal (hook; default :attr:`commands_per_subgoal`)."""
        return int(self.commands_per_subgoal)

    def _check_aspects(self) -> None:
        """Reject metrics that use an aspect the embodiment cannot match."""
        check = getattr(self.embodiment, "check_metrics_aspects", None)
        if check is not None:
            check(self.metric_spec.uses_angle)
        if self.metric_spec.uses_angle and "orientation" not in self.embodiment.aspects:
            raise ConfigurationError(
                f"the {self.embodiment.name} platform cannot match orientation; use displacement "
                "metrics only",
                argument="metrics",
            )

    def _fault_ends_as_truncation(self, reason: str) -> bool:
        """Physics instabilities truncate; a block or robot off the table terminates."""
        off_table = ("off the table", "fell", "outside", "through the edge")
        return not any(word in reason for word in off_table)

    # ------------------------------------------------------------ pickling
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

    # ------------------------------------------------------------- sub-goals
    def _model_pair(self, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.subgoals.model_pair(k)

    def _target_chain(self, start: NDArray[np.float64]) -> NDArray[np.float64]:
        """Metric targets ``(K, N, 3)`` of every sub-goal, chained from ``start``.

        Sub-goal ``k``'s targets are the unobstructed solver's
        (:func:`alice_gym.solver.ideal_targets`) with the imitator's "before"
        configuration taken as sub-goal ``k-1``'s targets (the start for
        ``k = 0``): the desired goals are the recipe an unobstructed imitator
        would follow.  Anchoring each sub-goal on the previous *targets* rather
        than on wherever the imitator stood when the previous sub-goal counted
        as achieved keeps errors within tolerance from accumulating along the
        sequence.
        """
        chain = np.empty((self._n_subgoals, self.n_objects, 3))
        previous = np.asarray(start, dtype=np.float64)
        for k in range(self._n_subgoals):
            before, after = self._model_pair(k)
            previous = ideal_targets(self.metric_spec, before, after, previous)
            chain[k] = previous
        return chain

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

        The same formulas as :meth:`alice_gym.metrics.MetricSpec.batch_values`:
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

    # ---------------------------------------------------------------- gym API
    def _sample_start(self) -> NDArray[np.float64]:
        """A random start from ``self.np_random``: collision-free, and feasible.

        Feasible means that the unobstructed targets of every sub-goal chained
        from it (:meth:`_target_chain`) keep all footprints on the table and
        apart, so that the imitation can succeed; set
        ``require_feasible_start = False`` to accept any collision-free start.
        """
        n = self.n_objects
        m = self.start_margin
        rng = self.np_random
        for _ in range(10_000):
            poses = np.column_stack([
                rng.uniform(m, self.workspace.width - m, n),
                rng.uniform(m, self.workspace.height - m, n),
                rng.uniform(-math.pi, math.pi, n),
            ])
            poses[:, 2] = wrap_angle(poses[:, 2])
            if configuration_problems(poses, self.footprints + 2 * m, self.objects, self.workspace):
                continue
            if not self.require_feasible_start or self._feasible(poses):
                return poses
        raise ConfigurationError(
            "could not sample a collision-free, feasible start in 10,000 tries "
            "(set require_feasible_start = False to drop feasibility)",
            argument="imitator_start",
        )

    def _feasible(self, start: NDArray[np.float64]) -> bool:
        """Do the chained targets from ``start`` stay on the table and apart at every sub-goal?"""
        chain = self._target_chain(start)
        return not any(
            configuration_problems(chain[k], self.footprints, self.objects, self.workspace)
            for k in range(self._n_subgoals)
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
        """Start a new episode: place the imitator, make sub-goal 0 current.

        ``options`` may hold ``imitator_start``, an ``(N, 3)`` start for this
        episode.

        Raises:
            ConfigurationError: ``options`` is not None or a dict of the known
                keys, or the start overlaps or leaves the table.
            DemonstrationError: the start is not finite ``(N, 3)`` poses in range.
        """
        super().reset(seed=seed)
        options = {} if options is None else options
        if not isinstance(options, dict) or set(options) - set(RESET_OPTIONS):
            unknown = (sorted(map(str, set(options) - set(RESET_OPTIONS)))
                       if isinstance(options, dict) else type(options).__name__)
            raise ConfigurationError(
                f"must be None or a dict with keys {choices_text(RESET_OPTIONS)}, got {unknown}",
                argument="options",
            )
        if "imitator_start" in options:
            start = check_poses_array(options["imitator_start"], self.n_objects, ndim=2,
                                      argument="options['imitator_start']")
            problems = configuration_problems(start, self.footprints, self.objects, self.workspace)
            if problems:
                raise ConfigurationError("; ".join(problems), argument="options['imitator_start']")
        elif self.start_mode == "random":
            start = self._sample_start()
        else:
            start = self._fixed_start.copy()
        self._start = start.copy()
        self.embodiment.reset(start)
        self._k = 0
        self._steps = 0
        self._fault = None
        self.achievements = []
        poses = self.embodiment.object_poses()
        self._subgoal_start = poses.copy()
        self._chain = self._target_chain(poses)
        self._set_targets(self._chain[0])
        self._advance(poses)
        return self._observation(poses), self._info()

    def step(
        self, action: NDArray[np.floating[Any]]
    ) -> tuple[dict[str, NDArray[np.float32]], SupportsFloat, bool, bool, dict[str, Any]]:
        """Apply one action; reward is minus the current sub-goal's effect metric.

        "Current" is after this step's bookkeeping: when the step achieves a
        sub-goal, the returned ``desired_goal`` is already the next one's and
        the reward is measured against it (so that ``reward ==
        compute_reward(achieved_goal, desired_goal, info)`` holds, as HER needs).

        Finite values outside the action Box are clipped to it.  An action
        with a NaN or infinite entry is not applied: the episode ends
        (``truncated``) with ``info["fault"]`` starting ``"non-finite action"``
        and ``info["invalid_action"] = True``.  ``info["sim_steps"]`` counts the
        low-level control steps the action took: 1 at the low level, the
        command's length at ``control="commands"`` (0 for a no-op command or a
        non-finite action).

        Raises:
            InputError: an action of another shape than ``action_space.shape``,
                or not real-valued (strings, objects, booleans, complex numbers).
        """
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):  # ragged nested sequences
            raise InputError(f"must be a real-valued array of shape {self._action_shape}, got "
                             f"a ragged {type(action).__name__}", argument="action") from None
        if a.shape != self._action_shape or a.dtype.kind not in "fiu":
            raise self._action_error(action, a)
        self._steps += 1
        if not np.isfinite(a).all():  # NaN or +-inf anywhere: the episode ends, nothing moves
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            return self._end_with_fault(f"non-finite action: entries {bad} are NaN or infinite",
                                        self._safe_poses(), invalid=True, sim_steps=0)
        if a.dtype != np.float32:
            a = a.astype(np.float64)  # clip before narrowing: 1e300 is finite, clipped to the Box
        a = np.clip(a, self._action_low, self._action_high).astype(np.float32, copy=False)
        sim_steps = 1
        fault: str | None = None
        try:
            if self.command_layer is not None:  # one command through the body's controller
                sim_steps, fault = self.command_layer.execute(a)
            else:
                self.embodiment.step(a)
                fault = self.embodiment.fault()
        except Exception as exc:  # physics blew up: never raise out of step
            fault = f"unstable: {type(exc).__name__}: {exc}"
        if fault is not None:
            return self._end_with_fault(fault, self._safe_poses(), invalid=False,
                                        sim_steps=sim_steps)
        poses = self.embodiment.object_poses()
        achieved = encode_poses(poses)
        self._advance(poses, achieved)
        terminated = self._k >= self._n_subgoals
        truncated = (not terminated) and self._steps >= self.max_episode_steps
        obs = self._observation(poses, achieved)
        info = self._info()
        info["invalid_action"] = False
        info["sim_steps"] = sim_steps
        return obs, _total_reward(*self._last_errors, self.angle_weight), terminated, truncated, info

    def _action_error(self, action: Any, a: NDArray[Any]) -> InputError:
        """The error for an action of the wrong shape or type (names the expected shape)."""
        shape = self._action_shape
        got = (f"shape {a.shape}" if a.shape != shape
               else f"{type(action).__name__} of dtype {a.dtype}")
        return InputError(f"must be a real-valued array of shape {shape} (the action_space, "
                          f"{self.action_space}), got {got}", argument="action")

    def _end_with_fault(self, fault: str, poses: NDArray[np.float64], *, invalid: bool,
                        sim_steps: int) -> tuple[dict[str, NDArray[np.float32]], float, bool,
                                                 bool, dict[str, Any]]:
        """End the episode on ``fault``: a step result with ``info["fault"]`` (see class docs)."""
        self._fault = fault
        truncated = self._fault_ends_as_truncation(fault)
        achieved = encode_poses(poses)
        errors = self._goal_errors(achieved)
        self._last_errors = errors
        obs = self._observation(poses, achieved)
        info = self._info(errors)
        info["fault"] = fault
        info["invalid_action"] = invalid
        info["sim_steps"] = sim_steps
        return obs, _total_reward(*errors, self.angle_weight), not truncated, truncated, info

    def _safe_poses(self) -> NDArray[np.float64]:
        """Current poses, or the sub-goal's start poses where they are not finite."""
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
        :meth:`alice_gym.metrics.MetricSpec.batch_values`.)  A batch of at most
        :data:`_ROW_BY_ROW` goals is computed row by row with :meth:`step`'s own
        formula, so that it equals the step's reward bit for bit (SB3's
        ``check_env`` compares them exactly); a larger batch (HER's) is
        vectorised, equal to within a few ulps (numpy's and math's ``atan2``
        and remainder may differ in the last bit).
        """
        if np.ndim(achieved_goal) == 1 and np.ndim(desired_goal) == 1:
            errors = self._single_goal_errors(np.asarray(achieved_goal, np.float32).tolist(),
                                              np.asarray(desired_goal, np.float32).tolist())
            return _total_reward(*errors, self.angle_weight)
        if (np.ndim(achieved_goal) == 2 and np.shape(achieved_goal) == np.shape(desired_goal)
                and len(achieved_goal) <= _ROW_BY_ROW):
            rows = zip(np.asarray(achieved_goal, np.float32).tolist(),
                       np.asarray(desired_goal, np.float32).tolist())
            return np.array([_total_reward(*self._single_goal_errors(a, d), self.angle_weight)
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

    def _observation(self, poses: NDArray[np.float64], achieved: NDArray[np.float32] | None = None
                     ) -> dict[str, NDArray[np.float32]]:
        k = min(self._k, self._n_subgoals - 1)
        buf = np.empty(self._obs_size, dtype=np.float32)
        p = self._n_prop
        n4 = 4 * self.n_objects
        if achieved is None:
            achieved = encode_poses(poses)
        buf[:p] = self.embodiment.proprioception()  # clipped to its bounds by the body
        buf[p : p + n4] = achieved  # clipped by encode_poses
        buf[p + n4 : p + 2 * n4] = self._effects[k]
        buf[-1] = self._k / self._n_subgoals
        if not np.isfinite(buf).all():  # only after a fault
            np.nan_to_num(buf, copy=False)
            np.clip(buf, self._obs_low, self._obs_high, out=buf)
        return {"observation": buf, "achieved_goal": achieved, "desired_goal": self._desired.copy()}

    def _info(self, errors: tuple[list[float], list[float]] | None = None) -> dict[str, Any]:
        pos_err, ang_err = self._last_errors if errors is None else errors
        w = self.angle_weight
        names = self.objects
        return {
            "subgoal": self._k,
            "n_subgoals": self._n_subgoals,
            "metric_values": {o: p + w * a for o, p, a in zip(names, pos_err, ang_err)},
            "position_errors": dict(zip(names, pos_err)),
            "angle_errors": dict(zip(names, ang_err)),
            "is_success": bool(self._k >= self._n_subgoals),
            "correspondence_class": int(self.correspondence_class),
        }

    # ---------------------------------------------------------------- state
    def get_state(self) -> dict[str, Any]:
        """A snapshot of the simulation and the episode's bookkeeping (see :meth:`set_state`).

        After a physics fault that left NaN or infinite values in the body's
        state, the snapshot holds them and :meth:`set_state` rejects it.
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
        }

    _STATE_KEYS = ("embodiment", "k", "steps", "targets", "chain", "subgoal_start", "start",
                   "fault", "achievements")
    _ACHIEVEMENT_KEYS = ("k", "step", "poses", "targets", "values")

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a snapshot from :meth:`get_state` exactly.

        Every field is checked before anything is changed, so a bad snapshot
        raises :class:`~alice_gym.errors.InputError` and leaves the environment
        as it was (the embodiment validates its own part first too).  The
        episode's fault is the snapshot's: restoring a snapshot taken before a
        physics fault clears the fault.

        Raises:
            InputError: ``state`` is not a dict with every key of
                :meth:`get_state`; a pose array has another shape or a NaN or
                infinite entry; ``k`` or ``steps`` is not an integer in range;
                ``fault`` is not None or a string; ``achievements`` is not a list
                of records.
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
        self.embodiment.set_state(state["embodiment"])
        self._k, self._steps, self._chain = k, steps, chain
        self._set_targets(targets)
        self._subgoal_start, self._start, self._fault = subgoal_start, start, fault
        self.achievements = achievements
        self._last_errors = self._goal_errors(encode_poses(self._safe_poses()))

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
                coordinate and angle ranges (:mod:`alice_gym.numeric`).
        """
        n, k_count = self.n_objects, self._n_subgoals
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= k_count:
            raise InputError(f"sub-goal index {k!r} out of range 0..{k_count}", argument="k")
        t = finite_array(targets, (n, 3), "targets")
        poses = self._safe_poses()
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

    def observe(self) -> dict[str, NDArray[np.float32]]:
        """The current observation, without stepping (e.g. after :meth:`set_state`)."""
        return self._observation(self._safe_poses())

    # -------------------------------------------------------------- render
    def render(self) -> NDArray[np.uint8] | None:
        """``rgb_array``: an RGB frame; ``human``: show it in a matplotlib window."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to the constructor")
            return None
        frame = self.embodiment.render()
        if self.render_mode == "rgb_array":
            return frame
        import matplotlib.pyplot as plt

        if self._human_figure is None:
            self._human_figure = plt.figure(f"alice-gym {self.scenario_name}")
            self._human_image = self._human_figure.gca().imshow(frame)
            self._human_figure.gca().set_axis_off()
        else:
            self._human_image.set_data(frame)
        self._human_figure.canvas.draw_idle()
        plt.pause(1.0 / self.metadata["render_fps"])
        return None

    def close(self) -> None:
        """Free renderers and windows."""
        self.embodiment.close()
        if self._human_figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._human_figure)
            self._human_figure = None

    # ---------------------------------------------------------- analytic
    def solve_recipe(self, on_blocked: str = "stop", order: str = "dependency") -> Any:
        """The analytic solver's recipe from the episode's start configuration
        (``on_blocked`` and ``order`` as in :func:`alice_gym.solver.solve`)."""
        from alice_gym.solver import solve

        return solve(self.subgoals, self.metric_spec, self._start, self.workspace, on_blocked=on_blocked,
                     footprints=self.footprints, order=order)
