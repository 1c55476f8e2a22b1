"""The evaluation protocol: one definition behind every reported figure.

::

    import alice_gym
    report = alice_gym.evaluate("analytic", "Jabberwocky-Robots-v0", scenario="report-run1",
                                episodes=20, seed=0, control="commands")
    report.success_rate, report.success_interval, report.score
    report.write_json("eval.json"); print(report.to_markdown())

The agent is any of

==========================  ===================================================
a generating mechanism      an object with ``name`` and ``propose(env,
                            situation)`` (:class:`~alice_gym.alice.generators.
                            GeneratingMechanism`), or a spec that
                            :func:`alice_gym.alice.generators.from_spec` accepts:
                            ``"analytic"``, ``"random_search"``,
                            ``"sb3:MODEL.zip"``, ...
an SB3 model                anything with ``predict(obs, deterministic=...)``
                            returning ``(action, state)``
a callable policy           ``policy(obs) -> action``
==========================  ===================================================

**Episodes.**  Episode ``i`` starts with ``reset(seed=seed + i)``, so the
starts (random with ``imitator_start="random"`` or a ``Test*`` variant) are
the same for every agent evaluated with the same seed.

* A policy or model acts in the environment's own episode, step by step,
  until it terminates or truncates; the sub-goals achieved are
  ``info["subgoal"]`` at the end (the environment passes its sub-goals in
  order), success is ``info["is_success"]``.
* A generating mechanism is run through the episode as the ALICE loop runs it
  (:func:`alice_gym.alice.loop.run`), without a library: for each sub-goal in
  turn, its metric targets are computed from the imitator's poses at its start
  and made current (``env.begin_subgoal``); a sub-goal achieved where it
  starts counts without an action; otherwise the mechanism proposes one
  sequence, which is executed with ``env.step``; the sub-goal counts as
  achieved when its summed metric is within tolerance at the end of the
  sequence.  A fault ends the episode.  Success is every sub-goal achieved.
  The mechanism sees a random generator seeded with ``seed + i``.

**Figures** (:class:`EvaluationReport`): the success rate with a 95% Wilson
score interval (:func:`wilson_interval`); the mean and median final metric
(the summed effect metric of the sub-goal current at the episode's end, the
last one for a mechanism); the fraction of sub-goals achieved (pooled over
episodes); the score (:func:`alice_gym.core.score.episode_score`, averaged over
episodes; the same number as the pooled fraction when every episode has the
same number of sub-goals); environment steps (actions executed) and
``sim_steps`` (low-level control steps, ``info["sim_steps"]``), plus the steps
a mechanism spent in its own rollouts while proposing (``proposal_env_steps``,
``proposal_sim_steps``: search effort, not executed).
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from alice_gym.alice import generators
from alice_gym.alice.generators import GeneratingMechanism, Situation, from_spec
from alice_gym.bodies.registration import ENV_IDS, PLATFORM_ENV_IDS, PLATFORMS
from alice_gym.core.errors import AliceGymError, ConfigurationError, choices_text
from alice_gym.core.io import atomic_write_text, check_output_path
from alice_gym.core.score import SCORE_VERSION, episode_score
from alice_gym.core.solver import target_function
from alice_gym.core.types import Scenario
from alice_gym.core.validate import check_range

__all__ = ["evaluate", "evaluate_env", "wilson_interval", "EvaluationReport", "EpisodeResult",
           "markdown_table", "resolve_env_id", "make_evaluation_env", "AGENT_KINDS", "EVALUATION_FORMAT",
           "EVALUATION_VERSION", "MAX_EPISODES", "MAX_SEED"]

#: ``format`` and ``version`` of :meth:`EvaluationReport.to_dict`'s JSON.
EVALUATION_FORMAT = "alice-gym/evaluation"
EVALUATION_VERSION = 1
#: What an agent is taken for (``EvaluationReport.agent_kind``).
AGENT_KINDS = ("mechanism", "model", "policy")
#: Most episodes of one evaluation.
MAX_EPISODES = 10**6
#: Largest first seed (episode ``i`` is seeded ``seed + i``; stored as an unsigned 64-bit int).
MAX_SEED = 2**32 - 1
#: Confidence of :attr:`EvaluationReport.success_interval`.
CONFIDENCE = 0.95


# ------------------------------------------------------------------ statistics


def wilson_interval(successes: int, trials: int, confidence: float = CONFIDENCE
                    ) -> tuple[float, float]:
    """The Wilson score interval of a success rate ``successes / trials``.

    With ``p = successes / trials``, ``n = trials`` and ``z`` the standard
    normal quantile of ``(1 + confidence) / 2`` (1.95996 for 95%)::

        centre = (p + z^2 / (2n)) / (1 + z^2 / n)
        half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / (4 n^2))
        [centre - half, centre + half]

    Unlike the normal (Wald) interval it stays inside [0, 1] and does not
    collapse to a point at 0/n or n/n (0 of 10 gives [0, 0.278]); its lower
    end is exactly 0 at 0/n and its upper end exactly 1 at n/n.

    Raises:
        ConfigurationError: ``trials`` not an integer >= 1, ``successes`` not an
            integer in ``0..trials``, ``confidence`` not in (0, 1).
    """
    n = check_range(trials, "trials", 1, math.inf, integer=True)
    k = check_range(successes, "successes", 0, n, integer=True)
    if (isinstance(confidence, bool) or not isinstance(confidence, (int, float))
            or not 0.0 < float(confidence) < 1.0):
        raise ConfigurationError(f"must be a number in (0, 1), got {confidence!r}",
                                 argument="confidence")
    z = statistics.NormalDist().inv_cdf(0.5 + 0.5 * float(confidence))
    p = k / n
    z2n = z * z / n
    centre = (p + z2n / 2.0) / (1.0 + z2n)
    half = z / (1.0 + z2n) * math.sqrt(p * (1.0 - p) / n + z2n / (4.0 * n))
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi




# --------------------------------------------------------------------- results


@dataclass(frozen=True)
class EpisodeResult:
    """One evaluated episode.

    Attributes:
        seed: the episode's ``reset`` seed.
        success: every sub-goal achieved.
        subgoals_achieved: sub-goals achieved, ``0..n_subgoals``.
        n_subgoals: the episode's sub-goals.
        score: :func:`alice_gym.core.score.episode_score` of the two.
        final_metric: the summed effect metric at the end (see the module docs).
        env_steps: actions executed with ``env.step``.
        sim_steps: low-level control steps they took (``info["sim_steps"]``).
        proposal_env_steps: a mechanism's own rollout steps while proposing.
        proposal_sim_steps: their low-level control steps.
        objects_within_tolerance: objects within both tolerances of the
            current targets at the end.
        fault: ``info["fault"]`` if the episode ended on one, else None.
    """

    seed: int
    success: bool
    subgoals_achieved: int
    n_subgoals: int
    score: float
    final_metric: float
    env_steps: int
    sim_steps: int
    proposal_env_steps: int = 0
    proposal_sim_steps: int = 0
    objects_within_tolerance: int = 0
    fault: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The episode as a JSON-ready dict (a non-finite metric as None)."""
        return {
            "seed": self.seed, "success": self.success,
            "subgoals_achieved": self.subgoals_achieved, "n_subgoals": self.n_subgoals,
            "score": self.score, "final_metric": _finite_or_none(self.final_metric),
            "env_steps": self.env_steps, "sim_steps": self.sim_steps,
            "proposal_env_steps": self.proposal_env_steps,
            "proposal_sim_steps": self.proposal_sim_steps,
            "objects_within_tolerance": self.objects_within_tolerance, "fault": self.fault,
        }  # fmt: skip


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class EvaluationReport:
    """The result of :func:`evaluate`: the episodes and the protocol's figures.

    Attributes:
        agent: the agent's name (a mechanism's spec or name, a model's or
            callable's type or function name).
        agent_kind: one of :data:`AGENT_KINDS`.
        env_id: the environment id.
        env_kwargs: the environment's constructor arguments (JSON-ready).
        scenario: the scenario's name.
        variant: the variant asked for, or None.
        seed: the first episode's seed.
        deterministic: whether a model acted on its mean action.
        episodes: one :class:`EpisodeResult` per episode, in order.
        wall_time: seconds the evaluation took (the only figure that varies
            between identical runs).
        confidence: the level of the success rate's Wilson interval.
        metrics: the spec the environment imitated, as a spec string (for
            ``metrics="infer"`` the inferred spec, not the word).
    """

    agent: str
    agent_kind: str
    env_id: str
    env_kwargs: dict[str, Any]
    scenario: str | None
    variant: str | None
    seed: int
    deterministic: bool
    episodes: tuple[EpisodeResult, ...]
    wall_time: float = 0.0
    confidence: float = field(default=CONFIDENCE)
    #: the metric spec the environment imitated (with ``metrics="infer"``: the inferred one)
    metrics: str = ""

    def __post_init__(self) -> None:
        if not self.episodes:
            raise ConfigurationError("an evaluation needs at least one episode",
                                     argument="episodes")
        if self.agent_kind not in AGENT_KINDS:
            raise ConfigurationError(f"unknown agent kind {self.agent_kind!r}; valid: "
                                     f"{choices_text(AGENT_KINDS)}", argument="agent_kind")

    @property
    def n_episodes(self) -> int:
        """The number of episodes."""
        return len(self.episodes)

    @property
    def successes(self) -> int:
        """Episodes that succeeded."""
        return sum(e.success for e in self.episodes)

    @property
    def success_rate(self) -> float:
        """Fraction of episodes that succeeded."""
        return self.successes / self.n_episodes

    @property
    def success_interval(self) -> tuple[float, float]:
        """The Wilson score interval of the success rate (:func:`wilson_interval`)."""
        return wilson_interval(self.successes, self.n_episodes, self.confidence)

    def _finals(self) -> list[float]:
        return [e.final_metric for e in self.episodes if math.isfinite(e.final_metric)]

    @property
    def mean_final_metric(self) -> float:
        """Mean final metric over the episodes where it is finite (NaN if none is)."""
        finals = self._finals()
        return float(np.mean(finals)) if finals else math.nan

    @property
    def median_final_metric(self) -> float:
        """Median final metric over the episodes where it is finite (NaN if none is)."""
        finals = self._finals()
        return float(np.median(finals)) if finals else math.nan

    @property
    def subgoal_fraction(self) -> float:
        """Sub-goals achieved over sub-goals, pooled over every episode."""
        return (sum(e.subgoals_achieved for e in self.episodes)
                / sum(e.n_subgoals for e in self.episodes))

    @property
    def score(self) -> float:
        """The mean episode score (:func:`alice_gym.core.score.episode_score`), in [0, 1]."""
        return float(np.mean([e.score for e in self.episodes]))

    @property
    def score_std(self) -> float:
        """The standard deviation of the episode scores (population, ``ddof=0``)."""
        return float(np.std([e.score for e in self.episodes]))

    @property
    def env_steps(self) -> int:
        """Actions executed, summed over episodes."""
        return sum(e.env_steps for e in self.episodes)

    @property
    def sim_steps(self) -> int:
        """Low-level control steps of the executed actions, summed over episodes."""
        return sum(e.sim_steps for e in self.episodes)

    @property
    def proposal_env_steps(self) -> int:
        """A mechanism's own rollout steps while proposing, summed over episodes."""
        return sum(e.proposal_env_steps for e in self.episodes)

    @property
    def proposal_sim_steps(self) -> int:
        """Their low-level control steps, summed over episodes."""
        return sum(e.proposal_sim_steps for e in self.episodes)

    @property
    def mean_episode_length(self) -> float:
        """Mean actions executed per episode."""
        return self.env_steps / self.n_episodes

    @property
    def mean_objects_within_tolerance(self) -> float:
        """Mean number of objects within tolerance at the episodes' ends."""
        return float(np.mean([e.objects_within_tolerance for e in self.episodes]))

    def summary(self) -> dict[str, Any]:
        """The figures alone, JSON-ready (non-finite numbers as None)."""
        lo, hi = self.success_interval
        return {
            "success_rate": self.success_rate, "successes": self.successes,
            "success_interval": [lo, hi], "confidence": self.confidence,
            "mean_final_metric": _finite_or_none(self.mean_final_metric),
            "median_final_metric": _finite_or_none(self.median_final_metric),
            "subgoal_fraction": self.subgoal_fraction,
            "score": self.score, "score_std": self.score_std, "score_version": SCORE_VERSION,
            "env_steps": self.env_steps, "sim_steps": self.sim_steps,
            "proposal_env_steps": self.proposal_env_steps,
            "proposal_sim_steps": self.proposal_sim_steps,
            "mean_episode_length": self.mean_episode_length,
            "mean_objects_within_tolerance": self.mean_objects_within_tolerance,
        }  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        """The whole report as a JSON-ready dict, with ``format`` and ``version``."""
        return {
            "format": EVALUATION_FORMAT, "version": EVALUATION_VERSION,
            "agent": self.agent, "agent_kind": self.agent_kind, "env_id": self.env_id,
            "env_kwargs": self.env_kwargs, "scenario": self.scenario, "variant": self.variant,
            "metrics": self.metrics,
            "episodes": self.n_episodes, "seed": self.seed, "deterministic": self.deterministic,
            **self.summary(),
            "wall_time": round(self.wall_time, 3),
            "per_episode": [e.to_dict() for e in self.episodes],
        }  # fmt: skip

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON text (strict: no NaN or infinity)."""
        return json.dumps(self.to_dict(), indent=1, sort_keys=True, allow_nan=False) + "\n"

    def write_json(self, path: str | PathLike[str]) -> None:
        """Write :meth:`to_json` to ``path`` atomically (checked first, argument ``path``)."""
        target = check_output_path(path, argument="path", kind="file")
        atomic_write_text(target, self.to_json())

    def to_markdown(self) -> str:
        """A Markdown table of this report (one row; see :func:`markdown_table`)."""
        return markdown_table([self])


#: The columns of :func:`markdown_table`.
MARKDOWN_COLUMNS = ("agent", "environment", "scenario", "variant", "episodes",
                    "success rate [95% CI]", "score", "final metric mean / median",
                    "sub-goals achieved", "env steps", "sim steps")


def _cell(value: Any) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ")


def _num(x: float, digits: int = 4) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.{digits}g}"


def markdown_table(reports: Sequence[EvaluationReport]) -> str:
    """A GitHub-flavoured Markdown table, one row per report (columns :data:`MARKDOWN_COLUMNS`).

    Raises:
        ConfigurationError: ``reports`` is empty or holds something else than reports.
    """
    reports = list(reports)
    if not reports or not all(isinstance(r, EvaluationReport) for r in reports):
        raise ConfigurationError("must be a non-empty sequence of EvaluationReport",
                                 argument="reports")
    lines = ["| " + " | ".join(MARKDOWN_COLUMNS) + " |",
             "|" + "|".join("---" for _ in MARKDOWN_COLUMNS) + "|"]
    for r in reports:
        lo, hi = r.success_interval
        cells = [r.agent, r.env_id, r.scenario or "", r.variant or "", r.n_episodes,
                 f"{r.success_rate:.3f} [{lo:.3f}, {hi:.3f}]", f"{r.score:.3f}",
                 f"{_num(r.mean_final_metric)} / {_num(r.median_final_metric)}",
                 f"{r.subgoal_fraction:.3f}", r.env_steps, r.sim_steps]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------- agents


class _Agent:
    """A resolved agent: its kind, its name and the object that acts."""

    def __init__(self, kind: str, name: str, obj: Any) -> None:
        self.kind = kind
        self.name = name
        self.obj = obj


def _mechanism_names() -> list[str]:
    return generators.available_names()


def _resolve_agent(agent: Any) -> _Agent:
    """What ``agent`` is (see the module docs); a spec string is built here.

    Raises:
        ConfigurationError: an unknown mechanism spec (naming ``agent`` and
            listing the valid names) or an object that is none of the three.
    """
    if isinstance(agent, _Agent):
        return agent
    if isinstance(agent, str):
        if not agent.strip():
            raise ConfigurationError("is empty; give a generating mechanism "
                                     f"({choices_text(_mechanism_names())}[:PATH])",
                                     argument="agent")
        name = agent.partition(":")[0]
        if name not in _mechanism_names():
            raise ConfigurationError(
                f"unknown generating mechanism {name!r}; expected "
                f"{choices_text(_mechanism_names())} (sb3 as sb3:MODEL.zip), an SB3 model or a "
                "callable policy", argument="agent")
        try:
            mechanism = from_spec(agent)
        except ConfigurationError as exc:
            if exc.argument != "generator" or exc.path is not None:
                raise
            raise ConfigurationError(exc.reason, argument="agent") from exc
        return _Agent("mechanism", agent, mechanism)
    if isinstance(agent, GeneratingMechanism):
        return _Agent("mechanism", str(agent.name), agent)
    if callable(getattr(agent, "predict", None)):
        return _Agent("model", type(agent).__name__, agent)
    if callable(agent):
        return _Agent("policy", str(getattr(agent, "__name__", type(agent).__name__)), agent)
    raise ConfigurationError(
        f"must be a generating mechanism (an object with name and propose(env, situation), or "
        f"a spec: {choices_text(_mechanism_names())}[:PATH]), an SB3 model (with predict) or a "
        f"callable policy obs -> action; got {type(agent).__name__}", argument="agent")


class _CountingEnv:
    """A transparent proxy of the environment that counts the ``step`` calls through it."""

    def __init__(self, env: Any) -> None:
        self._env = env
        self.env_steps = 0
        self.sim_steps = 0

    def step(self, action: Any) -> Any:
        """``env.step``, counted."""
        out = self._env.step(action)
        self.env_steps += 1
        self.sim_steps += int(out[4].get("sim_steps", 1))
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self._env, name)


def _within_tolerance(env: Any, info: dict[str, Any]) -> int:
    """Objects within both tolerances in ``info``'s errors."""
    p_tol, a_tol = env.position_tolerance, env.angle_tolerance
    return sum(p <= p_tol and a <= a_tol for p, a in zip(info["position_errors"].values(),
                                                         info["angle_errors"].values()))


def _policy_episode(agent: _Agent, env: Any, seed: int, deterministic: bool) -> EpisodeResult:
    """One of the environment's own episodes, the model or callable acting step by step."""
    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    act: Callable[[Any], Any]
    if agent.kind == "model":
        def act(o: Any) -> Any:
            return agent.obj.predict(o, deterministic=deterministic)[0]
    else:
        act = agent.obj
    steps = sim = 0
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(act(obs))
        steps += 1
        sim += int(info.get("sim_steps", 1))
        done = bool(terminated or truncated)
    k, n = int(info["subgoal"]), int(info["n_subgoals"])
    return EpisodeResult(
        seed=seed, success=bool(info["is_success"]), subgoals_achieved=k, n_subgoals=n,
        score=episode_score(k, n), final_metric=float(sum(info["metric_values"].values())),
        env_steps=steps, sim_steps=sim, objects_within_tolerance=_within_tolerance(u, info),
        fault=info.get("fault"))  # fmt: skip


def _mechanism_episode(agent: _Agent, env: Any, seed: int, target_fns: list[Any]
                       ) -> EpisodeResult:
    """One episode of the mechanism as the ALICE loop runs it (without a library)."""
    u = env.unwrapped
    mech = agent.obj
    u.reset(seed=seed)
    rng = np.random.default_rng(seed)
    emb = u.embodiment
    cost_of = u.metric_spec.cost_function(u.angle_weight, u.position_tolerance,
                                          u.angle_tolerance)
    max_steps = int(getattr(u, "default_sequence_length", 40))
    counted = _CountingEnv(u)
    n = len(target_fns)
    achieved = steps = sim = search_env = search_sim = 0
    faulted, fault = False, None
    value = math.nan
    for k in range(n):
        poses0 = emb.object_poses().copy()
        targets = target_fns[k](poses0)
        if faulted:  # the episode ended: the rest score as if nothing moved
            value = cost_of(poses0, targets)[0]
            continue
        u.begin_subgoal(k, targets, poses0)
        value, ok = cost_of(poses0, targets)
        if ok:  # achieved where it starts: nothing to do
            achieved += 1
            continue
        situation = Situation(observation=u.observe(), snapshot=u.get_state(), subgoal=k,
                              targets=targets, rng=rng, max_steps=max_steps)
        seq = np.asarray(mech.propose(counted, situation))
        u.set_state(situation.snapshot)
        search_env += situation.env_steps
        search_sim += situation.sim_steps
        for a in seq:
            info = u.step(a)[4]
            steps += 1
            sim += int(info.get("sim_steps", 1))
            if "fault" in info:
                faulted, fault = True, str(info["fault"])
                break
        value, ok = cost_of(u.safe_poses(), targets)
        achieved += bool(ok) and not faulted
    return EpisodeResult(
        seed=seed, success=achieved == n and not faulted, subgoals_achieved=achieved,
        n_subgoals=n, score=episode_score(achieved, n), final_metric=float(value),
        env_steps=steps, sim_steps=sim, proposal_env_steps=search_env + counted.env_steps,
        proposal_sim_steps=search_sim + counted.sim_steps,
        objects_within_tolerance=_within_tolerance(u, u._info()), fault=fault)  # fmt: skip


# ------------------------------------------------------------------- evaluation


def _jsonable(value: Any) -> Any:
    """Constructor arguments as JSON values (arrays as lists, a Scenario as its name)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Scenario):
        return value.name
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def _check_env(env: Any) -> Any:
    u = getattr(env, "unwrapped", env)
    for attr in ("subgoals", "metric_spec", "embodiment", "begin_subgoal", "get_state"):
        if not hasattr(u, attr):
            raise ConfigurationError(f"must be an alice-gym environment (a JabberwockyEnv), got "
                                     f"{type(u).__name__}", argument="env")
    return u


def evaluate_env(agent: Any, env: Any, *, episodes: int = 10, seed: int = 0,
                 deterministic: bool = True, variant: str | None = None,
                 on_episode_end: Callable[[Any, EpisodeResult], None] | None = None,
                 progress: bool = False) -> EvaluationReport:
    """:func:`evaluate` on an environment already made (e.g. one a policy is bound to).

    Args:
        agent: see :func:`evaluate`.
        env: an alice-gym environment (wrapped or not); it is reset, not closed.
        episodes: at least 1, at most :data:`MAX_EPISODES`.
        seed: episode ``i`` is reset with ``seed + i``; ``0..MAX_SEED``.
        deterministic: a model's mean action (default) or a sample (torch,
            when loaded, is seeded with ``seed`` first so that sampling repeats).
        variant: recorded in the report (the environment was made with it).
        on_episode_end: called as ``on_episode_end(env, result)`` after each
            episode, before the next reset (e.g. to inspect the episode's start).
        progress: show a tqdm progress bar.

    Raises:
        ConfigurationError: a bad argument (named), or a mechanism that cannot
            act on ``env`` (its ``check(env)`` fails).
    """
    episodes = check_range(episodes, "episodes", 1, MAX_EPISODES, integer=True)
    seed = check_range(seed, "seed", 0, MAX_SEED, integer=True)
    resolved = _resolve_agent(agent)
    u = _check_env(env)
    if resolved.kind == "mechanism":
        check = getattr(resolved.obj, "check", None)  # a learned mechanism: do its spaces fit?
        if check is not None:
            try:
                check(u)
            except ConfigurationError as exc:
                raise ConfigurationError(exc.reason, argument="agent") from exc
    elif not deterministic and "torch" in sys.modules:
        sys.modules["torch"].manual_seed(seed)

    target_fns = [target_function(u.metric_spec, *u.subgoals.model_pair(k))
                  for k in range(len(u.subgoals))] if resolved.kind == "mechanism" else []
    bar = None
    if progress:

        bar = tqdm(total=episodes, desc=f"evaluate {resolved.name}", unit="episode")
    t0 = time.perf_counter()
    results = []
    for i in range(episodes):
        if resolved.kind == "mechanism":
            result = _mechanism_episode(resolved, env, seed + i, target_fns)
        else:
            result = _policy_episode(resolved, env, seed + i, deterministic)
        results.append(result)
        if on_episode_end is not None:
            on_episode_end(env, result)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    spec = getattr(env, "spec", None)
    env_id = spec.id if spec is not None else type(u).__name__
    kwargs = dict(spec.kwargs) if spec is not None else dict(getattr(u, "_init_kwargs", {}))
    kwargs = {k: v for k, v in kwargs.items() if k != "embodiment_factory"}
    return EvaluationReport(
        agent=resolved.name, agent_kind=resolved.kind, env_id=env_id,
        env_kwargs=_jsonable(kwargs), scenario=getattr(u, "scenario_name", None),
        variant=variant, seed=seed, deterministic=bool(deterministic),
        episodes=tuple(results), wall_time=time.perf_counter() - t0,
        metrics=u.metric_spec.to_string())  # fmt: skip


def resolve_env_id(env_id: str) -> str:
    """A registered environment id, or a platform name (``robots``, ``manipulator``) as its id.

    Raises:
        ConfigurationError: neither (the message lists the alice-gym ids and platforms).
    """

    by_platform = {p: PLATFORM_ENV_IDS[p] for p in PLATFORMS}
    if isinstance(env_id, str) and env_id in by_platform:
        return by_platform[env_id]
    if isinstance(env_id, str) and env_id in gym.registry:
        return env_id
    raise ConfigurationError(f"unknown environment {env_id!r}; valid: "
                             f"{choices_text([*ENV_IDS, *by_platform])}", argument="env_id")


def make_evaluation_env(env_id: str, *, scenario: Any = None, variant: str | None = None,
                        **env_kwargs: Any) -> Any:
    """``gym.make(env_id, **env_kwargs)`` with ``scenario`` and ``variant`` passed only when
    given; a constructor's TypeError (an unknown keyword) becomes a ConfigurationError."""

    kwargs = dict(env_kwargs)
    if scenario is not None:
        kwargs["scenario"] = scenario
    if variant is not None:
        kwargs["variant"] = variant
    try:
        return gym.make(resolve_env_id(env_id), **kwargs)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, AliceGymError):
            raise
        argument = "variant" if variant is not None and "variant" in str(exc) else "env_kwargs"
        raise ConfigurationError(" ".join(str(exc).split()), argument=argument) from exc


def evaluate(agent: Any, env_id: str, *, episodes: int = 10, seed: int = 0,
             deterministic: bool = True, progress: bool = False,
             **env_kwargs: Any) -> EvaluationReport:
    """Evaluate ``agent`` on ``episodes`` episodes of ``env_id``: the project's one protocol.

    Args:
        agent: a generating mechanism or its spec (``"analytic"``,
            ``"random_search"``, ``"sb3:MODEL.zip"``, any
            :func:`alice_gym.alice.generators.from_spec` name), an SB3 model
            (``predict``), or a callable policy ``obs -> action`` (see the
            module docs for how each is run through an episode).
        env_id: a registered id (``"Jabberwocky-Robots-v0"``) or a platform
            name (``"robots"``, ``"manipulator"``).
        scenario: the environment's ``scenario`` (default: the environment's).
        variant: the environment's ``variant`` (passed only when given).
        episodes: at least 1, at most :data:`MAX_EPISODES`.
        seed: episode ``i`` is reset with ``seed + i``; ``0..MAX_SEED``.
        deterministic: a model's mean action (default) or a sample.
        progress: show a tqdm progress bar.
        **env_kwargs: further constructor arguments (``control``, ``metrics``,
            ``granularity``, ``imitator_start``, ...); ``scenario`` and ``variant``
            are the two above.

    Returns:
        The :class:`EvaluationReport` (``write_json``, ``to_markdown``).

    Raises:
        ConfigurationError: a bad argument, named, with the valid choices where
            there is a fixed set (checked before the environment is made).
    """
    scenario = env_kwargs.pop("scenario", None)
    variant: str | None = env_kwargs.pop("variant", None)
    episodes = check_range(episodes, "episodes", 1, MAX_EPISODES, integer=True)
    seed = check_range(seed, "seed", 0, MAX_SEED, integer=True)
    resolved = _resolve_agent(agent)
    env = make_evaluation_env(env_id, scenario=scenario, variant=variant, **env_kwargs)
    try:
        return evaluate_env(resolved, env, episodes=episodes, seed=seed,
                            deterministic=deterministic, variant=variant, progress=progress)
    finally:
        env.close()
