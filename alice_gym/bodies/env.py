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
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from alice_gym.bodies.commands import CommandLayer
from alice_gym.bodies.embodiment import (
    Embodiment,
    check_range,
    finite_array,
    snapshot_array,
    snapshot_int,
    snapshot_keys,
)
from alice_gym.bodies.render import (
    DEFAULT_PIXEL_SIZE,
    PixelObserver,
    TopDownRenderer,
    check_obs_mode,
    check_pixel_size,
    observation_space,
)
from alice_gym.bodies.variants import (
    VARIANT_ASPECTS,
    check_variant,
    jitter_bounds,
    variant_start_mode,
)
from alice_gym.core.angles import wrap_angle
from alice_gym.core.errors import ConfigurationError, InputError, choices_text
from alice_gym.core.metrics import MetricSpec, parse_metrics
from alice_gym.core.numeric import pose_range_problem
from alice_gym.core.score import episode_score
from alice_gym.core.solver import ideal_targets, solve_order
from alice_gym.core.subgoals import GRANULARITIES, extract_subgoals
from alice_gym.core.taxonomy import classify
from alice_gym.core.types import Scenario, Subgoals, check_poses_array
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


#: what :func:`_resolve_scenario` returns: ``(name, demonstration, imitator start, workspace,
#: default spec, granularity)``
_Resolved = tuple[str, Any, NDArray[np.float64], Workspace, str | None, str]

#: scenarios whose default metric stays the environment's own (the report's runs, section 10)
REPORT_RUNS = ("report-run1", "report-run2")


def _resolve_scenario(scenario: Any) -> _Resolved:
    """``(name, demonstration, imitator start, workspace, default spec, granularity)``.

    The default spec is a task family's ``intended_metrics`` (what its demonstrator
    means), None for the report's runs and demonstration files: the environment's
    ``default_metrics`` then apply, as before the families existed.
    """
    from alice_gym.core import scenarios
    from alice_gym.core.demonstration import Demonstration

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


def _infer_scenario_metrics(scenario: Any, granularity: str) -> Any:
    """``metrics="infer"``: :func:`alice_gym.core.inference.infer_metrics` on the scenario's
    demonstrations (issue 17); a :class:`ConfigurationError` (argument ``metrics``) when
    it holds fewer than two or they cannot be compared."""
    from alice_gym.core import scenarios
    from alice_gym.core.inference import infer_metrics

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


def _matches_angles(embodiment: Any) -> bool:
    """Whether ``embodiment`` accepts metrics with an angular aspect (see ``_check_aspects``)."""
    check = getattr(embodiment, "check_metrics_aspects", None)
    try:
        if check is not None:
            check(True)
    except ConfigurationError:
        return False
    return "orientation" in embodiment.aspects


def _count_range(info: Any) -> tuple[int, int] | None:
    """``(low, high)`` block counts a family allows, from :func:`alice_gym.core.scenarios.family_info`.

    Accepts an ``n_objects`` attribute or key holding a ``(low, high)`` pair, a
    ``range`` or a sequence of counts; None when ``info`` gives none.
    """
    value = info.get("n_objects") if isinstance(info, dict) else getattr(info, "n_objects", None)
    if value is None:
        return None
    if isinstance(value, (int, np.integer)):
        return int(value), int(value)
    counts = [int(v) for v in (value if not isinstance(value, range) else (value[0], value[-1]))]
    return (min(counts), max(counts)) if counts else None


def _count_scenario(scenario: Any, *, required: bool) -> Any:
    """TestCount: ``scenario``'s task family at another block count, or None where it has none.

    The count is the scenario's plus one, or minus one at the family's
    maximum, drawn with the same family parameters (:func:`alice_gym.core.scenarios.load`
    with ``n_objects``); so a TestCount environment has one block count and
    fixed spaces.

    Raises:
        ConfigurationError: ``required`` (TestCount itself) and the scenario is
            not from a family that allows another count.
    """
    from alice_gym.core import scenarios

    sc = scenario
    if isinstance(scenario, str) and scenarios.is_spec(scenario):
        sc = scenarios.load(scenario)
    family = getattr(sc, "family", None) if isinstance(sc, Scenario) else None
    info_fn = getattr(scenarios, "family_info", None)
    span = _count_range(info_fn(family)) if family is not None and info_fn is not None else None
    n = len(sc.demonstration.objects) if isinstance(sc, Scenario) else None  # type: ignore[attr-defined]
    count = None
    if span is not None and n is not None:
        count = n + 1 if n + 1 <= span[1] else n - 1
        if not span[0] <= count <= span[1]:
            count = None
    if count is None:
        if not required:
            return None
        where = (f"scenario {getattr(sc, 'name', scenario)!r:.60} ({n} blocks)" if n is not None
                 else f"{scenario!r:.60}")
        allowed = (f"allows {span[0]}..{span[1]}" if span is not None and span[1] > span[0]
                   else "has a fixed count")
        raise ConfigurationError(
            f"variant='TestCount' needs a task family that allows another number of blocks; "
            f"{where} {allowed}", argument="variant")
    params = dict(getattr(sc, "params", None) or {})
    params.pop("n_objects", None)
    loader: Any = scenarios.load  # families: load(family, seed=..., n_objects=...)
    return loader(str(family), n_objects=count, **params)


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
        names = {f.name for f in fields(cls)}
        for key in kwargs:
            if key not in names:
                raise TypeError(f"{owner}.__init__() got an unexpected keyword argument {key!r}")
        return cls(**kwargs)

    def init_kwargs(self, order: tuple[str, ...], **own: Any) -> dict[str, Any]:
        """The constructor's keyword arguments: these options and the platform's ``own``,
        in ``order`` (the same objects, not copies)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(own)
        return {name: values[name] for name in order}


class JabberwockyEnv(gym.Env[dict[str, NDArray[np.float32]], NDArray[np.float32]]):
    """Base class; see :class:`~alice_gym.bodies.manipulator.env.ManipulatorEnv` and
    :class:`~alice_gym.bodies.robots.env.RobotsEnv` for the tabled documentation."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "human"], "render_fps": 25}
    observation_space: spaces.Dict  # type: ignore[assignment]
    action_space: spaces.Box  # type: ignore[assignment]
    embodiment: Any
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
        resolved = _resolve_scenario(o.scenario)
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

    # ---------------------------------------------------------- construction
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

    def _count_variant(self, scenario: Any, variant: str | None, resolved: _Resolved
                       ) -> tuple[Any, _Resolved]:
        """``(source, resolved)``: at TestCount, the family at another block count where it
        has one, else ``scenario`` itself and its resolution unchanged."""
        if "count" in self.variant_aspects:  # TestCount: the family at another block count
            counted = _count_scenario(scenario, required=variant == "TestCount")
            if counted is not None:
                return counted, _resolve_scenario(counted)
        return scenario, resolved

    def _setup_demonstration(self, resolved: _Resolved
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
            self.inferred_metrics = _infer_scenario_metrics(source, self.granularity)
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
                not _matches_angles(self.embodiment):  # keep the displacement terms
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
        (:func:`alice_gym.core.solver.ideal_targets`) with the imitator's "before"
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

    # ---------------------------------------------------------------- gym API
    def sample_start(self) -> NDArray[np.float64]:
        """``(N, 3)`` a random start from ``self.np_random``: collision-free, and feasible.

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

    # ------------------------------------------------------------- variants
    def _jitter_start(self, base: NDArray[np.float64]) -> NDArray[np.float64]:
        """TestJitter: ``base`` with each coordinate perturbed uniformly by at most
        :data:`~alice_gym.bodies.variants.JITTER_FRACTION` of its range, from ``self.np_random``.

        The result is collision-free, and feasible (see :meth:`sample_start`)
        whenever ``base`` itself is and ``require_feasible_start`` is set.
        """
        n = self.n_objects
        bounds = np.array(jitter_bounds(self.workspace.width, self.workspace.height))
        need_feasible = self.require_feasible_start and self._feasible(base)
        rng = self.np_random
        for _ in range(10_000):
            poses = base + rng.uniform(-1.0, 1.0, (n, 3)) * bounds
            poses[:, 2] = wrap_angle(poses[:, 2])
            if configuration_problems(poses, self.footprints, self.objects, self.workspace):
                continue
            if not need_feasible or self._feasible(poses):
                return poses
        raise ConfigurationError(
            "could not perturb the start into a collision-free, feasible one in 10,000 tries",
            argument="variant")

    def _draw_properties(self, footprint: bool, dynamics: bool) -> dict[str, NDArray[np.float64]]:
        """Hook: physical properties drawn from ``self.np_random`` for TestFootprint
        (``footprint``) and TestDynamics (``dynamics``), as the embodiment's
        ``physical_properties`` gives them; the platforms' environments define it."""
        raise ConfigurationError(f"{type(self).__name__} has no footprint or dynamics variants",
                                 argument="variant")

    def _draw_variant(self, base: NDArray[np.float64] | None) -> None:
        """Draw and apply this episode's physical properties (TestFootprint, TestDynamics).

        With a fixed ``base`` start, footprints are redrawn (up to 1,000
        times) until ``base`` is collision-free with them, and feasible when it
        is feasible with the demonstration's footprints.
        """
        footprint = "footprint" in self.variant_aspects
        dynamics = "dynamics" in self.variant_aspects
        if not (footprint or dynamics):
            return
        need_feasible = False
        if footprint and base is not None:
            self.footprints = self._demo_footprints.copy()
            need_feasible = self.require_feasible_start and self._feasible(base)
        for _ in range(1000):
            props = self._draw_properties(footprint, dynamics)
            self.footprints = np.asarray(props.get("footprints", self._demo_footprints),
                                         dtype=np.float64).copy()
            if not footprint or base is None or not (
                    configuration_problems(base, self.footprints, self.objects, self.workspace)
                    or (need_feasible and not self._feasible(base))):
                self._apply_properties(props)
                return
        raise ConfigurationError("could not draw block footprints that keep the start "
                                 "collision-free and feasible in 1,000 tries", argument="variant")

    def _apply_properties(self, props: dict[str, NDArray[np.float64]]) -> None:
        """Give the embodiment ``props`` (checked there) and keep them as this episode's."""
        self.embodiment.set_physical_properties(props)
        self._properties = {k: np.array(v, dtype=np.float64) for k, v in props.items()}
        self.footprints = np.asarray(self._properties.get("footprints", self._demo_footprints),
                                     dtype=np.float64).copy()

    @property
    def variant_properties(self) -> dict[str, NDArray[np.float64]]:
        """This episode's physical properties of the embodiment (new arrays; the
        embodiment's ``physical_properties`` keys): the defaults unless the
        variant draws footprints or dynamics."""
        return {k: v.copy() for k, v in self._properties.items()}

    @property
    def default_properties(self) -> dict[str, NDArray[np.float64]]:
        """The embodiment's default physical properties (new arrays), which
        TestFootprint and TestDynamics scale."""
        return {k: v.copy() for k, v in self._default_properties.items()}

    @property
    def episode_start(self) -> NDArray[np.float64]:
        """``(N, 3)`` this episode's imitator start (after any variant draw)."""
        return self._start.copy()

    @property
    def scenario_start(self) -> NDArray[np.float64]:
        """``(N, 3)`` the start the Demo variant uses (the scenario's, or the given array)."""
        return np.array(self._fixed_start, dtype=np.float64)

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
        info["score"] = episode_score(self._k, self._n_subgoals)  # a fault ends the episode
        return obs, _total_reward(*errors, self.angle_weight), not truncated, truncated, info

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

    # ---------------------------------------------------------------- state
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

    def observe(self) -> dict[str, NDArray[np.float32]]:
        """The current observation, without stepping (e.g. after :meth:`set_state`)."""
        return self._observation(self.safe_poses())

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
        from alice_gym.core.solver import solve

        return solve(self.subgoals, self.metric_spec, self._start, self.workspace, on_blocked=on_blocked,
                     footprints=self.footprints, order=order)
