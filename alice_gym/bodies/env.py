"""The shared Gymnasium environment over one target embodiment.

:class:`JabberwockyEnv` is the base of every platform's environment class
(``bodies/<name>/env.py``); the shared keyword arguments arrive as one
:class:`EnvOptions`.  The reward, goals and sub-goals are the task's
(:mod:`alice_gym.bodies.task`), the variants' per-episode draws are
:mod:`alice_gym.bodies.variant_env`'s and the snapshots :mod:`alice_gym.bodies.state`'s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from numpy.typing import NDArray

from alice_gym.bodies.commands import CommandLayer
from alice_gym.bodies.embodiment import Embodiment
from alice_gym.bodies.render import (
    DEFAULT_PIXEL_SIZE,
    PixelObserver,
    TopDownRenderer,
    check_obs_mode,
    check_pixel_size,
    observation_space,
)
from alice_gym.bodies.state import StateEnv
from alice_gym.bodies.task import (
    XY_HIGH,
    XY_LOW,
    Resolved,
    decode_poses,
    displacement_spec,
    encode_poses,
    infer_scenario_metrics,
    matches_angles,
    resolve_scenario,
    total_reward,
)
from alice_gym.bodies.variant_env import count_scenario
from alice_gym.bodies.variants import VARIANT_ASPECTS, check_variant, variant_start_mode
from alice_gym.core.errors import ConfigurationError, InputError, choices_text
from alice_gym.core.metrics import MetricSpec, parse_metrics
from alice_gym.core.score import episode_score
from alice_gym.core.solver import solve, solve_order
from alice_gym.core.subgoals import GRANULARITIES, extract_subgoals
from alice_gym.core.taxonomy import classify
from alice_gym.core.types import Scenario, Subgoals, check_poses_array
from alice_gym.core.validate import check_range, resolve_options
from alice_gym.core.workspace import Workspace, configuration_problems

__all__ = ["JabberwockyEnv", "EnvOptions", "encode_poses", "decode_poses", "GRANULARITIES"]

START_MODES = ("scenario", "random")
#: Keys :meth:`JabberwockyEnv.reset` accepts in ``options``.
RESET_OPTIONS = ("imitator_start",)
#: Documented ranges of the constructor's numbers (see the environments' Arguments).
MAX_POSITION_TOLERANCE = 1.0  # m: (0, 1]
MAX_ANGLE_WEIGHT = 1e3  # m/rad: [0, 1000]
MAX_EPISODE_STEPS = 10**9  # [1, 10^9]
MAX_START_MARGIN = 0.1  # m: [0, 0.1]


@dataclass(frozen=True)
class EnvOptions:
    """The keyword arguments every environment takes, with their defaults (the platforms'
    class docstrings document them under Arguments).

    Each is checked where the environment uses it, so the errors name the argument
    as before; :meth:`of` rejects a keyword that is none of these.
    """

    scenario: str | Path | Scenario = "report-run1"
    metrics: str | MetricSpec | None = None
    granularity: str | None = None
    imitator_start: str | NDArray[np.floating[Any]] | None = None
    position_tolerance: float = 0.01
    angle_tolerance: float = math.radians(5.0)
    max_episode_steps: int | None = None
    render_mode: str | None = None
    angle_weight: float | None = None
    obs_mode: str = "state"
    pixel_size: int | tuple[int, int] = DEFAULT_PIXEL_SIZE
    variant: str | None = None

    @classmethod
    def of(cls, owner: str, **kwargs: Any) -> EnvOptions:
        """The options from keyword arguments; ``owner`` (the class being built) names the
        constructor in the error.

        Raises:
            TypeError: a keyword that is not a field, worded as Python words it for a
                constructor (``RobotsEnv.__init__() got an unexpected keyword argument 'x'``).
        """
        return resolve_options(f"{owner}.__init__", cls, None, kwargs)

    def init_kwargs(self, order: tuple[str, ...], **own: Any) -> dict[str, Any]:
        """The constructor's keyword arguments: these options and the platform's ``own``,
        in ``order`` (the same objects, not copies)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(own)
        return {name: values[name] for name in order}


def _shape_text(value: Any) -> str:
    """``value``'s shape for a message (``ragged`` for ragged nested sequences)."""
    try:
        return f"shape {np.shape(value)}"
    except ValueError:
        return f"a ragged {type(value).__name__}"


class JabberwockyEnv(StateEnv):
    """Base class; see :class:`~alice_gym.bodies.manipulator.env.ManipulatorEnv` and
    :class:`~alice_gym.bodies.robots.env.RobotsEnv` for the tabled documentation.

    Built in named steps (``_setup_*``, each checking its own arguments) on three layers:
    the task (:class:`~alice_gym.bodies.task.TaskEnv`), the variants
    (:class:`~alice_gym.bodies.variant_env.VariantEnv`) and the snapshots
    (:class:`~alice_gym.bodies.state.StateEnv`); this class adds construction, the
    Gymnasium loop (``reset``, ``step``), observations and rendering.  A platform's class
    names its ``embodiment_class``, ``controls``, ``command_layer_class`` and ``renderer_class``.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "human"], "render_fps": 25}
    observation_space: spaces.Dict  # type: ignore[assignment]
    action_space: spaces.Box  # type: ignore[assignment]
    embodiment: Any
    #: the body's :class:`~alice_gym.bodies.embodiment.Embodiment` subclass
    embodiment_class: type[Embodiment]
    #: the control levels ``control=`` accepts, the default low-level mode first
    controls: tuple[str, ...]
    #: the constructor's keyword arguments (pickling rebuilds the environment from them)
    _init_kwargs: dict[str, Any]
    #: the body's command layer at ``control="commands"`` (:mod:`alice_gym.bodies.commands`)
    command_layer_class: Callable[[Any], CommandLayer]
    #: the body's top-down renderer for pixel observations (:mod:`alice_gym.bodies.render`)
    renderer_class: Callable[[Any, tuple[int, int]], TopDownRenderer]
    #: per sub-goal step allowance used for the default ``max_episode_steps``
    steps_per_subgoal: int = 200
    #: per sub-goal command allowance at ``control="commands"`` (see :meth:`_commands_per_subgoal`)
    commands_per_subgoal: int = 4
    default_metrics: str = "relative_displacement"

    # ------------------------------------------------------ construction
    def __init__(
        self,
        options: EnvOptions,
        *,
        embodiment_factory: Callable[[tuple[str, ...], NDArray[np.float64], Workspace], Embodiment],
        start_margin: float = 0.02,
        commands: bool = False,
    ) -> None:
        """Build the environment from the shared ``options``; the platform's class gives the
        ``embodiment_factory`` and whether it acts through its command layer (``commands``)."""
        o = options
        # Each step checks its own arguments, in this order, and sets its attributes.
        self._setup_rendering(o.obs_mode, o.pixel_size, o.render_mode)
        self._setup_tolerances(o.position_tolerance, o.angle_tolerance, o.angle_weight)
        resolved = resolve_scenario(o.scenario)
        variant = check_variant(o.variant)
        imitator_start = self._setup_variant(variant, o.imitator_start)  # a conflict raises
        source, resolved = self._count_variant(o.scenario, variant, resolved)
        start, intended, default_granularity = self._setup_demonstration(resolved)
        self._setup_subgoals(o.granularity, default_granularity)
        self._setup_metrics(o.metrics, intended, source)
        self._setup_start(variant, imitator_start, start, start_margin)
        self._setup_episode_length(commands, o.max_episode_steps)
        self._setup_embodiment(embodiment_factory)
        self._setup_properties(variant)
        self._setup_action_space()
        n_prop = self._setup_observation_space()
        self._setup_step_caches(n_prop)
        self._setup_episode_state()

    def _setup_rendering(self, obs_mode: str, pixel_size: int | tuple[int, int],
                         render_mode: str | None) -> None:
        """The observation mode, pixel size and render mode."""
        #: ``"state"``, ``"pixels"`` or ``"state+pixels"`` (:mod:`alice_gym.bodies.render`)
        self.obs_mode = check_obs_mode(obs_mode)
        #: ``(height, width)`` of the pixel observation
        self.pixel_size = check_pixel_size(pixel_size)
        self._pixels: PixelObserver | None = None
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigurationError(
                f"unknown render_mode {render_mode!r}; valid: "
                f"{choices_text(self.metadata['render_modes'])} or None",
                argument="render_mode",
            )
        self.render_mode = render_mode

    def _setup_tolerances(self, position_tolerance: float, angle_tolerance: float,
                          angle_weight: float | None) -> None:
        """The sub-goal tolerances and the reward's angle weight (metres per radian)."""
        self.position_tolerance = check_range(position_tolerance, "position_tolerance", 0.0,
                                              MAX_POSITION_TOLERANCE, unit="m", low_open=True)
        self.angle_tolerance = check_range(angle_tolerance, "angle_tolerance", 0.0, math.pi,
                                           unit="rad", low_open=True)
        self.angle_weight = (
            check_range(angle_weight, "angle_weight", 0.0, MAX_ANGLE_WEIGHT,
                        unit="metres per radian")
            if angle_weight is not None else self.position_tolerance / self.angle_tolerance
        )

    def _setup_variant(self, variant: str | None,
                       imitator_start: str | NDArray[np.floating[Any]] | None
                       ) -> str | NDArray[np.floating[Any]] | None:
        """The (checked) variant's aspects; returns the imitator start it implies."""
        #: what the variant changes per episode (:data:`alice_gym.bodies.variants.VARIANT_ASPECTS`)
        self.variant_aspects: frozenset[str] = VARIANT_ASPECTS[variant or "Demo"]
        return variant_start_mode(variant, imitator_start)

    def _count_variant(self, scenario: Any, variant: str | None, resolved: Resolved
                       ) -> tuple[Any, Resolved]:
        """``(source, resolved)``: at TestCount, the family at another block count where it
        has one, else ``scenario`` itself and its resolution unchanged."""
        if "count" in self.variant_aspects:  # TestCount: the family at another block count
            counted = count_scenario(scenario, required=variant == "TestCount")
            if counted is not None:
                return counted, resolve_scenario(counted)
        return scenario, resolved

    def _setup_demonstration(self, resolved: Resolved
                             ) -> tuple[NDArray[np.float64], str | None, str]:
        """The scenario's demonstration and objects; returns its imitator start, intended
        spec and default granularity."""
        name, demo, start, workspace, intended, default_granularity = resolved
        self.scenario_name = name
        self.demonstration = demo
        self.workspace = workspace
        self.objects: tuple[str, ...] = tuple(demo.objects)
        self.footprints = np.asarray(demo.footprints, dtype=np.float64)
        self.n_objects = len(self.objects)
        return start, intended, default_granularity

    def _setup_subgoals(self, granularity: str | None, default_granularity: str) -> None:
        """The granularity and the demonstration's sub-goals at it."""
        if granularity is None:
            granularity = default_granularity
        if granularity not in GRANULARITIES:
            raise ConfigurationError(
                f"unknown granularity {granularity!r}; valid: {choices_text(GRANULARITIES)}",
                argument="granularity",
            )
        self.granularity = granularity
        self.subgoals: Subgoals = extract_subgoals(self.demonstration, granularity=granularity)
        self._n_subgoals = len(self.subgoals)

    def _setup_metrics(self, metrics: str | MetricSpec | None, intended: str | None,
                       source: Any) -> None:
        """The metric spec (given, inferred from ``source``'s demonstrations, the scenario's
        intended one or :attr:`default_metrics`), its correspondence class and order."""
        #: metrics="infer": the alice_gym.core.inference.MetricInference behind metric_spec, else None
        self.inferred_metrics: Any = None
        if isinstance(metrics, str) and metrics.strip() == "infer":
            self.inferred_metrics = infer_scenario_metrics(source, self.granularity)
            metrics = self.inferred_metrics.spec
        #: the spec came from the scenario (inferred, or a family's intended one): on a body
        #: that cannot match orientation only its displacement terms are kept (_setup_embodiment)
        self._spec_from_scenario = metrics is None and intended is not None or \
            self.inferred_metrics is not None
        if metrics is None:
            metrics = intended if intended is not None else self.default_metrics
        self.metric_spec: MetricSpec = parse_metrics(metrics, self.objects)
        self.correspondence_class = classify(self.metric_spec, self.granularity)
        self._order = solve_order(self.metric_spec)

    def _setup_start(self, variant: str | None,
                     imitator_start: str | NDArray[np.floating[Any]] | None,
                     start: NDArray[np.float64], start_margin: float) -> None:
        """The start mode and fixed start, the random starts' margin and the variant's name."""
        jitter = variant == "TestJitter"  # the scenario's start, perturbed per episode
        if jitter:
            imitator_start = "scenario"
        if isinstance(imitator_start, str):
            if imitator_start not in START_MODES:
                raise ConfigurationError(
                    f"unknown imitator_start {imitator_start!r}; valid: {choices_text(START_MODES)} "
                    "or an (N, 3) array",
                    argument="imitator_start",
                )
            #: ``"scenario"``, ``"random"``, ``"fixed"`` (an array) or ``"jitter"`` (TestJitter)
            self.start_mode = "jitter" if jitter else imitator_start
            self._fixed_start = start
        else:
            self.start_mode = "fixed"
            self._fixed_start = check_poses_array(imitator_start, self.n_objects, ndim=2,
                                                  argument="imitator_start")
            problems = configuration_problems(self._fixed_start, self.footprints, self.objects,
                                              self.workspace)
            if problems:
                raise ConfigurationError("; ".join(problems), argument="imitator_start")
        self.start_margin = check_range(start_margin, "start_margin", 0.0, MAX_START_MARGIN,
                                        unit="m")
        #: random starts must admit an unobstructed imitation (see sample_start)
        self.require_feasible_start = True
        #: the variant's name: ``variant`` itself, else ``"Demo"`` or ``"TestStart"`` for the
        #: scenario's or random starts (None for a given start array)
        self.variant: str | None = variant if variant is not None else (
            {"scenario": "Demo", "random": "TestStart"}.get(self.start_mode))

    def _setup_episode_length(self, commands: bool, max_episode_steps: int | None) -> None:
        """The control level and the episode's step limit (default per sub-goal)."""
        self._commands = bool(commands)
        if max_episode_steps is None:
            max_episode_steps = self.default_sequence_length * max(1, self._n_subgoals)
        self.max_episode_steps = check_range(max_episode_steps, "max_episode_steps", 1,
                                             MAX_EPISODE_STEPS, integer=True)

    def _setup_embodiment(self, embodiment_factory: Callable[
            [tuple[str, ...], NDArray[np.float64], Workspace], Embodiment]) -> None:
        """The embodiment, with the scenario's spec reduced to what it can match."""
        self.embodiment = embodiment_factory(self.objects, self.footprints, self.workspace)
        if self._spec_from_scenario and self.metric_spec.uses_angle and \
                not matches_angles(self.embodiment):  # keep the displacement terms
            self.metric_spec = parse_metrics(displacement_spec(self.metric_spec, self.objects),
                                             self.objects)
            self.correspondence_class = classify(self.metric_spec, self.granularity)
            self._order = solve_order(self.metric_spec)
        self._check_aspects()

    def _setup_properties(self, variant: str | None) -> None:
        """The embodiment's default physical properties, which the variant may need."""
        props = getattr(self.embodiment, "physical_properties", None)
        #: the embodiment's default physical properties (TestFootprint and TestDynamics draw
        #: around them) and this episode's; empty for a body without them
        self._default_properties: dict[str, NDArray[np.float64]] = {} if props is None else props()
        self._properties = {k: v.copy() for k, v in self._default_properties.items()}
        self._demo_footprints = self.footprints.copy()
        if self.variant_aspects & {"footprint", "dynamics"} and not self._default_properties:
            raise ConfigurationError(
                f"variant={variant!r} needs an embodiment with physical properties; the "
                f"{self.embodiment.name} platform has none", argument="variant")

    def _setup_action_space(self) -> None:
        """The command layer (at ``control="commands"``) and the action space."""
        #: the command layer at ``control="commands"`` (one command per step), else None
        self.command_layer: CommandLayer | None = None
        if self._commands:
            self.command_layer = self.command_layer_class(self.embodiment)
            low, high = self.command_layer.low, self.command_layer.high
        else:
            low = np.asarray(self.embodiment.action_low, dtype=np.float32)
            high = np.asarray(self.embodiment.action_high, dtype=np.float32)
        self.action_space = spaces.Box(low=low, high=high, dtype=np.float32)

    def _setup_observation_space(self) -> int:
        """The observation space (and the pixel observer); returns the proprioception size."""
        n = self.n_objects
        goal_low = np.tile(np.array([XY_LOW, XY_LOW, -1.0, -1.0], dtype=np.float32), n)
        goal_high = np.tile(np.array([XY_HIGH, XY_HIGH, 1.0, 1.0], dtype=np.float32), n)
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
        self.observation_space = observation_space(spaces.Dict(
            {
                "observation": spaces.Box(obs_low, obs_high, dtype=np.float32),
                "achieved_goal": spaces.Box(goal_low, goal_high, dtype=np.float32),
                "desired_goal": spaces.Box(goal_low, goal_high, dtype=np.float32),
            }
        ), self.obs_mode, self.pixel_size)
        if self.obs_mode != "state":  # the renderer itself is made at the first observation
            self._pixels = PixelObserver(self.embodiment, self.obs_mode, self.pixel_size,
                                         self.renderer_class)
        return len(p_low)

    def _setup_step_caches(self, n_prop: int) -> None:
        """What step and the observations look up: the error function, the action bounds,
        the observation's sizes and the model's effect per sub-goal."""
        n = self.n_objects
        self._err_fn = self.metric_spec.error_function()
        self._action_shape = self.action_space.shape
        self._action_low = self.action_space.low
        self._action_high = self.action_space.high
        self._n_prop = n_prop
        self._obs_size = len(self._obs_low)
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

    def _setup_episode_state(self) -> None:
        """The episode's state before the first reset."""
        n = self.n_objects
        self._k = 0
        self._steps = 0
        self._targets = np.zeros((n, 3))
        self._chain = np.zeros((self._n_subgoals, n, 3))
        self._subgoal_start = np.zeros((n, 3))
        self._start = np.zeros((n, 3))
        self._fault: str | None = None
        #: no episode yet: :meth:`step` raises until :meth:`reset` (or :meth:`set_state`)
        self._needs_reset = True
        self._human_figure: Any = None
        #: one record per achieved sub-goal this episode: ``k``, ``step``,
        #: ``poses``, ``targets`` and per-object metric ``values``
        self.achievements: list[dict[str, Any]] = []

    # ------------------------------------------------------------- hooks
    @property
    def default_sequence_length(self) -> int:
        """Steps allowed per sub-goal by default: :attr:`steps_per_subgoal` low-level
        actions, or :meth:`_commands_per_subgoal` commands at ``control="commands"``.

        The default of ``max_episode_steps`` (times the number of sub-goals) and
        of the ALICE loop's longest sequence per sub-goal, sized per platform
        and control level so that the analytic mechanism finishes every
        sub-goal.
        """
        return self._commands_per_subgoal() if self._commands else self._steps_per_subgoal()

    def _steps_per_subgoal(self) -> int:
        """Low-level actions allowed per sub-goal (hook; default :attr:`steps_per_subgoal`)."""
        return int(self.steps_per_subgoal)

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

    # ----------------------------------------------------------- gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
        """Start a new episode: place the imitator, make sub-goal 0 current.

        ``options`` may hold ``imitator_start``, an ``(N, 3)`` start for this
        episode (it replaces the variant's start; footprints and dynamics are
        still drawn).  The variant's draws (:mod:`alice_gym.bodies.variants`)
        come from ``np_random``, which ``seed`` seeds: footprints, dynamics,
        then the start.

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
        given = None
        if "imitator_start" in options:
            given = check_poses_array(options["imitator_start"], self.n_objects, ndim=2,
                                      argument="options['imitator_start']")
        if self.variant_aspects & {"footprint", "dynamics"}:  # drawn before the start
            self._draw_variant(given if given is not None
                               else None if self.start_mode == "random" else self._fixed_start)
        if given is not None:
            start = given
            problems = configuration_problems(start, self.footprints, self.objects, self.workspace)
            if problems:
                raise ConfigurationError("; ".join(problems), argument="options['imitator_start']")
        elif self.start_mode == "random":
            start = self.sample_start()
        elif self.start_mode == "jitter":
            start = self._jitter_start(self._fixed_start)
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
        self._needs_reset = False
        return self._observation(poses), self._info()

    def set_state(self, state: dict[str, Any]) -> None:
        """:meth:`StateEnv.set_state <alice_gym.bodies.state.StateEnv.set_state>`; a restored
        snapshot is an episode, so :meth:`step` may follow without :meth:`reset`."""
        super().set_state(state)
        self._needs_reset = False

    def compute_reward(
        self, achieved_goal: NDArray[np.floating[Any]], desired_goal: NDArray[np.floating[Any]],
        info: Any,
    ) -> NDArray[np.float64] | float:
        """:meth:`TaskEnv.compute_reward <alice_gym.bodies.task.TaskEnv.compute_reward>`,
        for goals of one shape ``(..., 4N)``.

        Raises:
            InputError: ``achieved_goal`` and ``desired_goal`` of different shapes, or a
                last axis other than ``4 * n_objects`` (the message names both shapes).
        """
        width = 4 * self.n_objects
        try:
            shapes = (np.shape(achieved_goal), np.shape(desired_goal))
        except ValueError:  # ragged nested sequences
            shapes = ((-1,), (-2,))
        if shapes[0] != shapes[1] or not shapes[0] or shapes[0][-1] != width:
            raise InputError(f"must be two goals of one shape (..., {width}) "
                             f"({self.n_objects} objects, 4 numbers each), got "
                             f"{_shape_text(achieved_goal)} and {_shape_text(desired_goal)}",
                             argument="achieved_goal, desired_goal")
        return super().compute_reward(achieved_goal, desired_goal, info)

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
            gymnasium.error.ResetNeeded: before the first :meth:`reset` (or
                :meth:`set_state`), as Gymnasium's order-enforcing wrapper does.
            InputError: an action of another shape than ``action_space.shape``,
                or not real-valued (strings, objects, booleans, complex numbers).
        """
        if self._needs_reset:
            raise ResetNeeded(f"{type(self).__name__}.step() before reset(): call reset() to "
                              "start an episode (or set_state() to restore one)")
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
                                        self.safe_poses(), invalid=True, sim_steps=0)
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
            return self._end_with_fault(fault, self.safe_poses(), invalid=False,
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
        if terminated or truncated:  # the episode's score (alice_gym.core.score), at every end
            info["score"] = episode_score(self._k, self._n_subgoals)
        return obs, total_reward(*self._last_errors, self.angle_weight), terminated, truncated, info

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
        info["score"] = episode_score(self._k, self._n_subgoals)  # a fault ends the episode
        return obs, total_reward(*errors, self.angle_weight), not truncated, truncated, info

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
        obs = {"observation": buf, "achieved_goal": achieved, "desired_goal": self._desired.copy()}
        return obs if self._pixels is None else self._pixels.assemble(obs, poses)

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

    def observe(self) -> dict[str, NDArray[np.float32]]:
        """The current observation, without stepping (e.g. after :meth:`set_state`)."""
        return self._observation(self.safe_poses())

    # ------------------------------------------------------------ render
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
        pixels = getattr(self, "_pixels", None)
        if pixels is not None:
            pixels.close()
        if self._human_figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._human_figure)
            self._human_figure = None

    # ---------------------------------------------------------- analytic
    def solve_recipe(self, on_blocked: str = "stop", order: str = "dependency") -> Any:
        """The analytic solver's recipe from the episode's start configuration
        (``on_blocked`` and ``order`` as in :func:`alice_gym.core.solver.solve`)."""
        return solve(self.subgoals, self.metric_spec, self._start, self.workspace, on_blocked=on_blocked,
                     footprints=self.footprints, order=order)
