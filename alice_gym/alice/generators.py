"""Generating mechanisms of the ALICE framework (report section 5.3).

A generating mechanism is *any* algorithm that, given the imitator's current
situation, proposes a valid action sequence.  All of them implement one
protocol, :class:`GeneratingMechanism`, so that the loop
(:func:`alice_gym.alice.loop.run`) cannot tell them apart:

``propose(env, situation) -> (L, A) float32 actions``

where ``situation`` (:class:`Situation`) carries the observation, a restorable
simulation snapshot (``env.get_state()``), the current sub-goal, its metric
targets, a random generator and the longest sequence allowed.  A mechanism may
roll out in the environment (e.g. random search) but must restore
``env.set_state(situation.snapshot)`` before returning.

Built in:

==================  ============================================================
``analytic``        the platform's scripted controller for this sub-goal only:
                    the analytic solver's recipe from the current poses to the
                    sub-goal's targets, executed from the snapshot and recorded
``random``          uniformly random valid actions of a random length (the
                    report's weakest case)
``random_search``   search by rollouts from the snapshot, scored by the
                    sub-goal's summed metric: the cross-entropy method over
                    piecewise-constant action sequences (the best prefix of the
                    best rollout is proposed); at command level one command at
                    a time by a local model fitted from probe rollouts
                    (Gauss-Newton steps, each verified by a rollout)
==================  ============================================================

More are added with :func:`register`; a factory receives the keyword arguments
given to :func:`get` (e.g. ``path=``).  A package above this one registers its
mechanisms through the entry-point group ``alice_gym.generators``
(:data:`ENTRY_POINT_GROUP`): an entry named ``NAME`` points at a function that
calls :func:`register`, loaded the first time :func:`get` is asked for ``NAME``
(``agents`` declares ``sb3 = "agents:register_sb3"``).
"""

from __future__ import annotations

import importlib
import importlib.util
import itertools
import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import replace as _replace
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from alice_gym.alice.protocol import ImitationEnv, ImitatorBody
from alice_gym.core.angles import angle_diff, wrap_angle
from alice_gym.core.errors import ConfigurationError, WorkspaceError, choices_text
from alice_gym.core.motion import BLOCKED_POLICIES
from alice_gym.core.rearrange import rearrange
from alice_gym.core.solver import SOLVE_ORDERS, solve
from alice_gym.core.validate import check_fraction, positive_int, resolve_options

__all__ = [
    "GeneratingMechanism",
    "MechanismPolicy",
    "Situation",
    "AnalyticMechanism",
    "RandomMechanism",
    "RandomSearchMechanism",
    "SearchOptions",
    "rollout_poses",
    "sequence_costs",
    "get",
    "register",
    "names",
    "available_names",
    "ENTRY_POINT_GROUP",
]


@dataclass
class Situation:
    """What a generating mechanism is told about the imitator's current situation.

    Attributes:
        observation: the environment's current observation (``env.observe()``).
        snapshot: ``env.get_state()`` at the start of the sub-goal; restore it
            with ``env.set_state`` after any internal rollout.
        subgoal: the current sub-goal ``k``.
        targets: ``(N, 3)`` the sub-goal's metric targets (the poses that
            minimise its metric, from the imitator's poses at its start).
        rng: the random generator to draw from (seeded by the loop).
        max_steps: the longest sequence the mechanism may propose (``>= 1``).
        env_steps: environment steps (actions) taken by internal rollouts
            that bypass ``env.step`` (:func:`rollout_poses` counts here); the
            loop adds them to its step count.
        sim_steps: low-level control steps those rollouts took (equal to
            ``env_steps`` at the low level; a command takes many).
        warm_start: on a library hit, the entry's best stored ``(L, A)``
            sequence (evaluated from this snapshot), as a starting point:
            ``random_search`` searches around it, ``random`` perturbs it, and a
            mechanism that cannot use it ignores it.  None on a miss.
    """

    observation: Any
    snapshot: dict[str, Any]
    subgoal: int
    targets: NDArray[np.float64]
    rng: np.random.Generator
    max_steps: int
    env_steps: int = 0
    sim_steps: int = 0
    warm_start: NDArray[np.float32] | None = None

    def __post_init__(self) -> None:
        positive_int(self.max_steps, "max_steps")
        if not isinstance(self.rng, np.random.Generator):
            raise ConfigurationError("must be a numpy.random.Generator", argument="rng")
        self.targets = np.asarray(self.targets, dtype=np.float64)
        if self.warm_start is not None:
            warm = np.asarray(self.warm_start, dtype=np.float32)
            if warm.ndim != 2 or warm.shape[0] < 1 or not np.isfinite(warm).all():
                raise ConfigurationError(
                    f"must be a finite (L, A) array with L >= 1, got shape {warm.shape}",
                    argument="warm_start",
                )
            self.warm_start = warm[: self.max_steps]


@runtime_checkable
class GeneratingMechanism(Protocol):
    """The protocol of every generating mechanism (report 5.3).

    Attributes:
        name: short name, recorded as the provenance of the sequences it finds.
    """

    name: str

    def propose(self, env: ImitationEnv, situation: Situation) -> NDArray[np.float32]:
        """An ``(L, A)`` float32 action sequence, ``1 <= L <= situation.max_steps``.

        Every action lies in ``env.action_space``; the environment is left in
        ``situation.snapshot``'s state.  ``situation.warm_start`` (a stored
        sequence on a library hit, else None) may seed the proposal.
        """
        ...


# --------------------------------------------------------------- helpers


def _bounds(env: ImitationEnv) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    space = env.action_space
    return np.asarray(space.low, dtype=np.float32), np.asarray(space.high, dtype=np.float32)


def _as_sequence(env: ImitationEnv, actions: Any) -> NDArray[np.float32]:
    """Clip to the action space and return a C-contiguous ``(L, A)`` float32 array."""
    low, high = _bounds(env)
    arr = np.asarray(actions, dtype=np.float32).reshape(-1, low.shape[0])
    return np.ascontiguousarray(np.clip(arr, low, high), dtype=np.float32)


def clip_sequence(env: ImitationEnv, actions: Any) -> NDArray[np.float32]:
    """``actions`` clipped to ``env``'s action space as a C-contiguous ``(L, A)`` float32 array
    (as ``env.step`` clips each action): the form :func:`rollout_poses` takes with
    ``clipped=True``."""
    return _as_sequence(env, actions)


def rollout_poses(
    env: ImitationEnv, situation: Situation, actions: NDArray[np.floating[Any]], *, restore: bool = True,
    clipped: bool = False,
) -> tuple[NDArray[np.float64], bool]:
    """Roll ``actions`` out from the snapshot, fast: the embodiment's physics only.

    The actions are clipped to the action space as ``env.step`` clips them, so
    the physics is exactly what executing them with ``env.step`` from the
    snapshot gives (the environment's bookkeeping is not updated, which
    ``restore`` makes moot).  ``clipped=True`` says ``actions`` is already a
    C-contiguous ``(L, A)`` float32 array inside the action space (what
    :func:`clip_sequence` returns), which skips that step.

    Returns:
        ``(poses (L, N, 3), fault)``: the object poses after each action, and
        whether the embodiment reported a fault at the end.  Counts the steps
        in ``situation.env_steps`` (and the low-level control steps in
        ``situation.sim_steps``).  At command level (``env.command_layer``)
        each action is executed as one command.
    """
    seq = actions if clipped else _as_sequence(env, actions)
    env.set_state(situation.snapshot)
    emb = env.embodiment
    layer = env.command_layer
    shape = (seq.shape[0], *np.shape(situation.targets))
    fault = False
    sim = int(seq.shape[0])
    try:  # (Embodiment.rollout returns a new array)
        if layer is not None:  # command level: each action is one command
            poses, sim, fault = layer.rollout(seq)
            out = np.asarray(poses, dtype=np.float64).reshape(shape)
        else:
            out = np.asarray(emb.rollout(seq), dtype=np.float64).reshape(shape)
        fault = fault or emb.fault() is not None or not bool(np.isfinite(out).all())
    except Exception:  # physics blew up: a hopeless candidate, never an error
        out = np.empty(shape, dtype=np.float64)
        fault = True
    situation.env_steps += int(seq.shape[0])
    situation.sim_steps += sim
    if restore:
        env.set_state(situation.snapshot)
    return out, fault


def sequence_costs(env: ImitationEnv, situation: Situation, poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """The sub-goal's summed metric after each step: ``(L,)`` from ``(L, N, 3)`` poses."""
    values = env.metric_spec.batch_values(
        np.nan_to_num(poses, nan=1e3), situation.targets, angle_weight=env.angle_weight
    )
    return np.asarray(np.sum(values, axis=-1), dtype=np.float64)


# ------------------------------------------------------------ mechanisms


class RandomMechanism:
    """Uniformly random valid actions of a uniformly random length (report 5.3's weakest case).

    With a warm start (a stored sequence on a library hit), the proposal is
    that sequence perturbed instead: Gaussian noise on every action, clipped
    to the action space, with a standard deviation of the action range times
    ``perturb_std`` times a log-uniform factor in ``[0.01, 1]`` (so that,
    kept only when better, the perturbations refine as well as explore).

    Args:
        min_length: the shortest sequence (default 1); the longest is the
            situation's ``max_steps``.
        perturb_std: the largest noise of a warm start's perturbation, as a
            fraction of the action range.
    """

    name = "random"

    def __init__(self, min_length: int = 1, perturb_std: float = 0.1) -> None:
        if isinstance(min_length, bool) or not isinstance(min_length, int) or min_length < 1:
            raise ConfigurationError(
                f"must be an integer >= 1, got {min_length!r}", argument="min_length"
            )
        check_fraction(perturb_std, "perturb_std")
        self.min_length = min_length
        self.perturb_std = float(perturb_std)

    def propose(self, env: ImitationEnv, situation: Situation) -> NDArray[np.float32]:
        """Draw ``L ~ U{min_length..max_steps}`` actions uniformly from the action space,
        or perturb ``situation.warm_start``."""
        low, high = _bounds(env)
        warm = situation.warm_start
        if warm is not None:  # a step of random scale: large and fine corrections alike
            scale = self.perturb_std * 10.0 ** situation.rng.uniform(-2.0, 0.0)
            noise = situation.rng.normal(0.0, scale, size=warm.shape) * (high - low)
            return _as_sequence(env, warm + noise)
        lo = min(self.min_length, situation.max_steps)
        length = int(situation.rng.integers(lo, situation.max_steps + 1))
        actions = situation.rng.uniform(low, high, size=(length, low.shape[0]))
        return _as_sequence(env, actions)


@dataclass(frozen=True)
class SearchOptions:
    """The settings of :class:`RandomSearchMechanism`, checked on construction.

    Attributes:
        knots: constant pieces per sequence (``>= 1``).
        population: candidates per iteration (``>= 1``).
        iterations: CEM iterations (``>= 1``).
        elites: candidates the Gaussian is refitted to (``1..population``).
        init_std: initial standard deviation as a fraction of the action range.
        min_std: floor of the standard deviation (same units).
        smoothing: weight of the previous mean and std when refitting (``0..1``).
        warm_std: initial standard deviation around a warm start (same units).
        command_std: initial standard deviation of a cold command-level search
            (same units; smaller than ``init_std``, since a command's reach is
            far larger than a typical sub-goal's effect).
        retries: at command level with ``newton_steps=0``, how often a CEM stage
            that improves nothing is repeated with half the spread before the
            search stops (``0..10``).
        probe: at command level, the finite-difference step of the local model's
            probes, as a fraction of the action range (``(0, 1]``).
        newton_steps: at command level, the Gauss-Newton steps (each verified by
            one rollout) per category and command (``0..100``); ``0`` searches
            every command by the CEM instead (``population`` x ``iterations``
            rollouts per try: the algorithm before the local model, minutes per
            episode on the manipulator).

    At the low level only ``knots`` to ``warm_std`` apply; at command level
    ``probe`` and ``newton_steps``, or with ``newton_steps=0`` ``population``,
    ``iterations``, ``elites``, ``min_std``, ``smoothing``, ``warm_std``,
    ``command_std`` and ``retries``.
    """

    knots: int = 4
    population: int = 24
    iterations: int = 3
    elites: int = 4
    init_std: float = 0.5
    min_std: float = 0.05
    smoothing: float = 0.1
    warm_std: float = 0.1
    command_std: float = 0.1
    retries: int = 2
    probe: float = 0.1
    newton_steps: int = 4

    def __post_init__(self) -> None:
        for arg, value in (("knots", self.knots), ("population", self.population),
                           ("iterations", self.iterations), ("elites", self.elites)):  # fmt: skip
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigurationError(f"must be an integer >= 1, got {value!r}", argument=arg)
        if self.elites > self.population:
            raise ConfigurationError(
                f"must be <= population ({self.population}), got {self.elites}", argument="elites"
            )
        for arg, fvalue, hi in (("init_std", self.init_std, math.inf),
                                ("min_std", self.min_std, math.inf),
                                ("smoothing", self.smoothing, 1.0),
                                ("warm_std", self.warm_std, math.inf),
                                ("command_std", self.command_std, math.inf)):
            check_fraction(fvalue, arg, hi)
            object.__setattr__(self, arg, float(fvalue))
        check_fraction(self.probe, "probe", 1.0)
        if not self.probe > 0:
            raise ConfigurationError(f"must be > 0, got {self.probe!r}", argument="probe")
        object.__setattr__(self, "probe", float(self.probe))
        steps = self.newton_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or not 0 <= steps <= 100:
            raise ConfigurationError(f"must be an integer in 0..100, got {steps!r}",
                                     argument="newton_steps")
        retries = self.retries
        if isinstance(retries, bool) or not isinstance(retries, int) or not 0 <= retries <= 10:
            raise ConfigurationError(f"must be an integer in 0..10, got {retries!r}",
                                     argument="retries")




class RandomSearchMechanism:
    """Search by rollouts: the cross-entropy method over action sequences at the low level,
    a verified local model of each command at command level.

    Low level: the cross-entropy method over piecewise-constant action sequences.
    A candidate is ``knots`` actions, each held for ``ceil(max_steps / knots)``
    steps.  Each iteration draws ``population`` candidates from a Gaussian
    (clipped to the action space), rolls each out from the snapshot
    (:func:`rollout_poses`) and refits the Gaussian to the ``elites`` lowest
    costs; a candidate's cost is the sub-goal's summed metric
    ``metric_spec.values(poses, targets).sum()`` at its best step, and the
    proposal is the best candidate truncated there.  With ``iterations=1``
    this is random shooting.

    Warm start: given ``situation.warm_start`` (a stored sequence on a library
    hit), the search is over *offsets* added to that sequence instead (same
    knots, mean zero, initial spread ``warm_std``), and the warm sequence
    itself is the first candidate, so the proposal is never worse than it
    from this snapshot.

    Command level (``env.command_layer``): one command at a time, each from the
    state the commands chosen so far reach (:meth:`_propose_commands`), until the
    sub-goal is within tolerance, no command improves it, or ``max_steps``
    commands.  A command is found by a local model of its effect
    (:meth:`_model_stage`, :class:`_CommandModel`) that sees only the action
    space (bounds, :meth:`~alice_gym.bodies.commands.CommandLayer.groups`,
    :meth:`~alice_gym.bodies.commands.CommandLayer.categorical`), the poses that
    rollouts give and the metric (``metric_spec``'s aspects, the targets, the
    tolerances and angle weight):

    1. each category (a combination of the categorical dimensions' values) is
       probed once, from the range's centre (the no-op) with every continuous
       dimension stepped by ``probe``; the objects it moves rank it (the summed
       metric of those outside the tolerances);
    2. for the best category, the Jacobian of each action group's objects' poses
       with respect to its continuous dimensions is completed by finite
       differences (one more probe per dimension, all groups at once; a
       Jacobian fitted at an earlier command is reused first);
    3. up to ``newton_steps`` Gauss-Newton steps on the residuals (the poses'
       offsets from the targets in the metric's aspects, weighted as it weighs
       them; the bounds respected) are each verified by a rollout, the Jacobian
       updated by Broyden's rule and the step halved where it made things
       worse; a rollout within the tolerances ends the search;
    4. the best rollout is the command if it improves the sub-goal's summed
       metric by a tenth of the position tolerance and does not entangle another
       category whose objects are still off target (that category's probe from
       the new state must move the same objects by the same amounts, within the
       tolerances, as its first probe: a block set down on another fails this);
       else the next category is tried (an entangling command is taken only if
       no category has another).

    About five to ten rollouts per command, against the CEM's
    ``population`` x ``iterations`` + a few; ``newton_steps=0`` searches each
    command by the CEM instead (:meth:`_search_command`, the algorithm before the
    local model).  It never uses the analytic solver or a body's command
    semantics.  With a warm start, stage ``s`` starts from its ``s``-th command
    (verified first) and the warm sequence is proposed if it scores better.

    Args:
        options: the settings (:class:`SearchOptions`; default: its defaults).
        **overrides: any field of :class:`SearchOptions` (``knots``,
            ``population``, ``iterations``, ``elites``, ``init_std``, ``min_std``,
            ``smoothing``, ``warm_std``, ``command_std``, ``retries``, ``probe``,
            ``newton_steps``), replacing ``options``'.
    """

    name = "random_search"

    def __init__(self, *, options: SearchOptions | None = None, **overrides: Any) -> None:
        self.options = resolve_options("RandomSearchMechanism.__init__", SearchOptions, options,
                                       overrides)

    def _expand(self, params: NDArray[np.float64], length: int) -> NDArray[np.float64]:
        hold = math.ceil(length / params.shape[0])
        return np.repeat(params, hold, axis=0)[:length]

    def propose(self, env: ImitationEnv, situation: Situation) -> NDArray[np.float32]:
        """The best rollout's prefix up to its lowest-cost step (restores the snapshot).

        At the low level the whole sequence is searched at once; at command
        level (``env.command_layer``) one command at a time (see
        :meth:`_propose_commands`).
        """
        if env.command_layer is not None:
            return self._propose_commands(env, situation)
        lo, hi = (b.astype(np.float64) for b in _bounds(env))
        warm = situation.warm_start
        if warm is None:
            base = np.zeros((situation.max_steps, lo.shape[0]))
        else:
            base = np.asarray(warm, dtype=np.float64)
        best, _ = self._search(env, situation, base, cold=warm is None)
        env.set_state(situation.snapshot)
        return _as_sequence(env, best)

    def _search(self, env: ImitationEnv, situation: Situation, base: NDArray[np.float64], *, cold: bool
                ) -> tuple[NDArray[np.float64], float]:
        """CEM from ``situation.snapshot`` over sequences of ``len(base)`` actions:
        ``(best prefix, its cost)``.

        Cold: the Gaussian over knot actions starts at the action range's centre
        with ``init_std``; warm: it is over offsets added to ``base``, starts at
        zero with ``warm_std``, and ``base`` itself is the first candidate.
        """
        low, high = _bounds(env)
        lo, hi = low.astype(np.float64), high.astype(np.float64)
        span = hi - lo
        rng = situation.rng
        length = base.shape[0]
        shape = (min(self.options.knots, length), lo.shape[0])
        if cold:
            mean = np.broadcast_to((lo + hi) / 2, shape).copy()
            std = np.broadcast_to(self.options.init_std * span, shape).copy()
        else:
            mean = np.zeros(shape)
            std = np.broadcast_to(self.options.warm_std * span, shape).copy()
        best_cost = math.inf
        best = np.clip(np.zeros((1, lo.shape[0])), lo, hi)  # if every candidate faults: stay
        for it in range(self.options.iterations):
            cand = rng.normal(mean, std, size=(self.options.population, *shape))
            if cold:
                np.clip(cand, lo, hi, out=cand)
            elif it == 0:
                cand[0] = 0.0  # the warm start itself
            costs = np.empty(self.options.population)
            for j in range(self.options.population):
                seq = np.clip(base + self._expand(cand[j], length), lo, hi)
                poses, fault = rollout_poses(env, situation, seq, restore=False)
                c = sequence_costs(env, situation, poses)
                t = int(np.argmin(c))
                costs[j] = math.inf if fault else float(c[t])
                if costs[j] < best_cost:
                    best_cost = costs[j]
                    best = seq[: t + 1]
            elite = cand[np.argsort(costs, kind="stable")[: self.options.elites]]
            s = self.options.smoothing
            mean = s * mean + (1 - s) * elite.mean(axis=0)
            std = np.maximum(s * std + (1 - s) * elite.std(axis=0), self.options.min_std * span)
        return best, best_cost

    def _search_command(self, env: ImitationEnv, situation: Situation, base: NDArray[np.float64], *,
                        cold: bool, scale: float = 1.0) -> tuple[NDArray[np.float64], float]:
        """CEM over one command from ``situation.snapshot``, factored by the command
        layer's groups: ``(best command (1, A), its cost)``.

        Each group of action dimensions (one robot's way-point; the whole
        pick-and-place) is refitted to the elites of *its own objects'*
        metric, since one robot's command barely changes another's effect;
        the proposal combines every group's best and is checked by one more
        rollout.  A categorical dimension (the manipulator's block choice) is
        drawn from a distribution over its values, refitted to the elites'
        choices.  Cold: the Gaussian starts at the no-op (the range's centre)
        with ``command_std`` and the categories uniform, and the no-op is the
        first candidate; warm: at ``base`` with ``warm_std`` and most weight on
        its category, and ``base`` itself is the first candidate.  ``scale``
        multiplies either standard deviation.
        """
        low, high = _bounds(env)
        lo, hi = low.astype(np.float64), high.astype(np.float64)
        span = hi - lo
        layer = env.command_layer
        assert layer is not None  # (a command-level search only)
        groups = layer.groups()
        rng = situation.rng
        mean = ((lo + hi) / 2 if cold else np.asarray(base, dtype=np.float64)).copy()
        std = (self.options.command_std if cold else self.options.warm_std) * scale * span
        choices = [(d, np.asarray(v, dtype=np.float64)) for d, v in layer.categorical()]
        probs = []
        for d, values in choices:
            p = np.full(len(values), 1.0 / len(values))
            if not cold:
                p = 0.25 * p + 0.75 * (np.abs(values - base[d]) == np.abs(values - base[d]).min())
            probs.append(p / p.sum())
        best_cost, best = math.inf, np.clip(mean, lo, hi)[None]
        for it in range(self.options.iterations):
            cand = np.clip(rng.normal(mean, std, size=(self.options.population, lo.shape[0])), lo, hi)
            for (d, values), p in zip(choices, probs):
                cand[:, d] = values[rng.choice(len(values), size=self.options.population, p=p)]
            if it == 0:
                cand[0] = np.clip(mean, lo, hi)  # the no-op, or the warm start itself
            per_object = np.empty((self.options.population, len(situation.targets)))
            for j in range(self.options.population):
                poses, fault = rollout_poses(env, situation, cand[j : j + 1], restore=False)
                per_object[j] = math.inf if fault else np.sum(
                    env.metric_spec.batch_values(poses, situation.targets,
                                                 angle_weight=env.angle_weight), axis=0)
            combined = mean.copy()
            s = self.options.smoothing
            for dims, objects in groups:
                cost_g = per_object[:, objects].sum(axis=1)
                order = np.argsort(cost_g, kind="stable")
                combined[dims] = cand[order[0], dims]
                elite = cand[order[: self.options.elites]][:, dims]
                mean[dims] = s * mean[dims] + (1 - s) * elite.mean(axis=0)
                std[dims] = np.maximum(s * std[dims] + (1 - s) * elite.std(axis=0),
                                       self.options.min_std * span[dims])
            elites = cand[np.argsort(per_object.sum(axis=1), kind="stable")[: self.options.elites]]
            for i, (d, values) in enumerate(choices):
                counts = np.array([np.sum(elites[:, d] == v) for v in values], dtype=np.float64)
                floor = 0.05 / len(values)  # every category stays possible
                probs[i] = np.maximum(s * probs[i] + (1 - s) * counts / counts.sum(), floor)
                probs[i] /= probs[i].sum()
            totals = per_object.sum(axis=1)
            for option in (cand[int(np.argmin(totals))], combined):
                poses, fault = rollout_poses(env, situation, option[None], restore=False)
                c = math.inf if fault else float(sequence_costs(env, situation, poses)[-1])
                if c < best_cost:
                    best_cost, best = c, option[None].copy()
        return best, best_cost

    # ---------------------------------------------------- command level: the local model

    def _propose_commands(self, env: ImitationEnv, situation: Situation) -> NDArray[np.float32]:
        """Command level: one command at a time, each from where the previous left off.

        Each stage chooses one command from the state the commands chosen so far
        reach (:meth:`_model_stage`: a finite-difference model of the command's
        effect on the objects' poses, Newton steps on the metric's residuals, each
        verified by a rollout; with ``newton_steps=0`` the CEM stage of
        :meth:`_search_command` instead).  The search stops when the sub-goal is within
        tolerance, when a stage improves nothing (the CEM: even with its spread halved
        ``retries`` times), or after ``max_steps`` commands.  With a warm start, stage ``s``
        starts from its ``s``-th command, and the proposal is whichever of the warm
        sequence and the search's result scores better.
        """
        dim = _bounds(env)[0].shape[0]
        cost_of = env.metric_spec.cost_function(env.angle_weight, env.position_tolerance,
                                                env.angle_tolerance)
        warm = situation.warm_start
        chosen: list[NDArray[np.float64]] = []
        stage = _replace(situation)  # rollouts from each stage's own snapshot
        env.set_state(situation.snapshot)
        poses = np.asarray(env.embodiment.object_poses(), dtype=np.float64).copy()
        value, ok = cost_of(poses, situation.targets)
        model = _CommandModel(env, situation.targets, self.options.probe)
        scale = 1.0
        while len(chosen) < situation.max_steps and not ok:
            s = len(chosen)
            start = (None if warm is None or s >= len(warm)
                     else np.asarray(warm[s], dtype=np.float64))
            cold = start is None
            if self.options.newton_steps:
                found = self._model_stage(env, stage, model, poses, value, start)
                if found is None:  # the model improves nothing
                    break
            else:  # the CEM stage
                base = np.zeros(dim) if start is None else start
                step, cost = self._search_command(env, stage, base, scale=scale, cold=cold)
                if not cost < value - 1e-9:
                    if scale <= 0.5 ** self.options.retries:
                        break
                    scale *= 0.5  # nothing better within this spread: look closer
                    continue
                after, fault = rollout_poses(env, stage, step[:1], restore=False)
                if fault:
                    break
                found = (step[0], after[-1].copy(), env.get_state())
            scale = 1.0
            action, poses, state = found
            chosen.append(action)
            value, ok = cost_of(poses, situation.targets)
            stage.snapshot = state
            model.moved_on()
        situation.env_steps, situation.sim_steps = stage.env_steps, stage.sim_steps
        env.set_state(situation.snapshot)
        result = np.asarray(chosen) if chosen else np.zeros((1, dim))
        if warm is not None:
            after, fault = rollout_poses(env, situation, warm)
            warm_value = math.inf if fault else cost_of(after[-1], situation.targets)[0]
            if not chosen or warm_value <= value:
                result = np.asarray(warm, dtype=np.float64)
        return _as_sequence(env, result)

    def _model_stage(self, env: ImitationEnv, stage: Situation, model: _CommandModel,
                     poses: NDArray[np.float64], value: float, start: NDArray[np.float64] | None
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], dict[str, Any]] | None:
        """One command from ``stage.snapshot`` by the local model: ``(action, poses after it,
        state after it)``, or None if no category's model steps lower ``value``.

        The categories (each combination of the categorical dimensions' values) are
        ranked by how far off the objects they move are (:meth:`_CommandModel.ranked`:
        one probe rollout per category not probed yet).  For each in turn, its Jacobian
        is fitted by finite differences (or the one fitted at an earlier stage reused,
        and fitted again here if that improves nothing), and up to ``newton_steps``
        Gauss-Newton steps on the residuals from the no-op (or the warm start's
        command) are each verified by a rollout, the Jacobian updated by Broyden's rule
        and the step halved where it made things worse.  The first category whose best
        rollout lowers ``value`` gives the command; a rollout within the tolerances is
        taken at once.
        """
        cost_of = env.metric_spec.cost_function(env.angle_weight, env.position_tolerance,
                                                env.angle_tolerance)

        def trial(action: NDArray[np.float64]) -> tuple[Any, ...] | None:
            after, fault = rollout_poses(env, stage, action[None], restore=False)
            if fault:
                return None
            c, ok = cost_of(after[-1], stage.targets)
            return after[-1].copy(), float(c), bool(ok), env.get_state()

        warm = None if start is None else model.combo_of(start)
        gain = 0.1 * env.position_tolerance  # the least improvement a command must bring
        fallback = None
        for combo in model.ranked(env, stage, poses, first=warm):
            for refit in (False, True):
                if (refit and model.fresh(combo)) or not model.fit(env, stage, combo, poses,
                                                                    refit=refit):
                    break
                best: tuple[NDArray[np.float64], NDArray[np.float64], dict[str, Any]] | None = None
                best_cost = value - gain
                a, p, c = model.action(combo), poses, value
                if start is not None and combo == warm and not refit:
                    tried = trial(start)
                    if tried is not None:
                        a, p, c = start.copy(), tried[0], tried[1]
                        if tried[2] or c < best_cost:
                            best, best_cost = (a.copy(), p, tried[3]), c
                            if tried[2]:
                                return best
                shrink = 1.0
                for _ in range(self.options.newton_steps):
                    new = model.newton(combo, a, p, shrink)
                    if float(np.max(np.abs(new - a))) < 1e-6:
                        break
                    tried = trial(new)
                    if tried is None:
                        shrink *= 0.5
                        continue
                    model.update(combo, a, p, new, tried[0])
                    if tried[2] or tried[1] < best_cost:
                        best, best_cost = (new.copy(), tried[0], tried[3]), tried[1]
                        if tried[2]:
                            return best
                    if tried[1] < c:
                        a, p, c, shrink = new, tried[0], tried[1], 1.0
                    else:
                        shrink *= 0.5
                if best is not None:
                    if not model.blocks(env, stage, combo, best[1], best[2]):
                        return best
                    fallback = fallback or best  # it pins another category's objects
                    break
        return fallback


class _CommandModel:
    """The local model of one command's effect that :meth:`RandomSearchMechanism._model_stage`
    steps on: per category (a combination of the categorical dimensions' values) and per
    action group, the Jacobian of the group's objects' poses with respect to its continuous
    dimensions, by finite differences from the range's centre (the no-op) and updated by
    Broyden's rule from the rollouts that verify each step.

    Generic: it knows the action space's bounds, groups and categorical dimensions, and the
    metric's aspects (which objects' positions and angles count, the angle weight, which
    are half-turn symmetric); the residuals are the poses' offsets from the situation's
    targets in those aspects, weighted as the metric weighs them.
    """

    def __init__(self, env: ImitationEnv, targets: NDArray[np.float64], probe: float) -> None:
        layer = env.command_layer
        assert layer is not None  # (a command-level search only)
        low, high = _bounds(env)
        self.lo, self.hi = low.astype(np.float64), high.astype(np.float64)
        self.centre = (self.lo + self.hi) / 2
        self.delta = probe * (self.hi - self.lo)  # the finite-difference steps
        self.cats = [(int(d), np.asarray(v, dtype=np.float64)) for d, v in layer.categorical()]
        fixed = {d for d, _ in self.cats}
        dims = np.arange(self.lo.shape[0])
        self.groups = [(np.array([d for d in dims[sl] if d not in fixed], dtype=int),
                        np.asarray(objects, dtype=int)) for sl, objects in layer.groups()]
        self.width = max((len(d) for d, _ in self.groups), default=0)
        use_pos, use_ang, sym = env.metric_spec.aspect_masks()
        self.weights = np.column_stack([use_pos, use_pos, use_ang * float(env.angle_weight)]
                                       ).astype(np.float64)
        self.sym = sym
        self.targets = np.asarray(targets, dtype=np.float64)
        self.values = lambda p: env.metric_spec.batch_values(p, self.targets,
                                                             angle_weight=env.angle_weight)
        errors, tol = env.metric_spec.error_function(), (env.position_tolerance, env.angle_tolerance)

        def off_target(p: NDArray[np.float64]) -> NDArray[np.float64]:
            pos, ang = errors(p, self.targets)
            return np.where((pos > tol[0]) | (ang > tol[1]), self.values(p), 0.0)

        self.off_target = off_target
        self.moved_tol = np.array([0.1 * env.position_tolerance] * 2 + [0.1 * env.angle_tolerance])
        self.combos = list(itertools.product(*(tuple(v.tolist()) for _, v in self.cats)))
        self.moved: dict[tuple[float, ...], NDArray[np.bool_]] = {}
        self.first: dict[tuple[float, ...], tuple[int, NDArray[np.float64]]] = {}
        self.jac: dict[tuple[float, ...], tuple[int, list[NDArray[np.float64]]]] = {}
        self.effect: dict[tuple[float, ...], NDArray[np.float64]] = {}  # the first probe's
        self.tol = np.array([env.position_tolerance] * 2 + [env.angle_tolerance])
        self.stage = 0

    def moved_on(self) -> None:
        """A command was chosen: the models fitted so far are from an earlier state."""
        self.stage += 1

    def action(self, combo: tuple[float, ...]) -> NDArray[np.float64]:
        """The category's no-op: the range's centre with its categorical values."""
        a = self.centre.copy()
        for (d, _), v in zip(self.cats, combo):
            a[d] = v
        return a

    def combo_of(self, action: NDArray[np.float64]) -> tuple[float, ...]:
        """The category nearest ``action``'s categorical dimensions."""
        return tuple(float(v[int(np.argmin(np.abs(v - action[d])))]) for d, v in self.cats)

    def residuals(self, poses: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(N, 3)`` weighted offsets of ``poses`` from the targets (zero where unused)."""
        d = poses - self.targets
        ang = np.where(self.sym, np.remainder(d[:, 2] + np.pi / 2, np.pi) - np.pi / 2,
                       wrap_angle(d[:, 2]))
        return np.column_stack([d[:, 0], d[:, 1], ang]) * self.weights

    @staticmethod
    def _offset(after: NDArray[np.float64], before: NDArray[np.float64]) -> NDArray[np.float64]:
        d = after - before
        d[:, 2] = angle_diff(after[:, 2], before[:, 2])
        return d

    def _probe(self, env: ImitationEnv, stage: Situation, combo: tuple[float, ...], k: int,
               poses: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The poses' offsets after the ``k``-th probe (0: every continuous dimension of
        every group; ``k >= 1``: each group's ``k``-th), or None on a fault."""
        a = self.action(combo)
        for dims, _ in self.groups:
            pick = dims if k == 0 else dims[k : k + 1]
            a[pick] = np.clip(a[pick] + self.delta[pick], self.lo[pick], self.hi[pick])
        after, fault = rollout_poses(env, stage, a[None], restore=False)
        return None if fault else self._offset(after[-1], poses)

    def ranked(self, env: ImitationEnv, stage: Situation, poses: NDArray[np.float64],
               first: tuple[float, ...] | None = None) -> list[tuple[float, ...]]:
        """The categories worth trying, most promising first (``first`` ahead of all): one
        probe rollout per category not probed yet says which objects it moves, and a
        category ranks by the summed metric of the objects it moves that are outside the
        tolerances (none: not worth it)."""
        for combo in self.combos:
            if combo not in self.moved:
                off = self._probe(env, stage, combo, 0, poses) if self.width else None
                self.moved[combo] = (np.zeros(len(poses), dtype=bool) if off is None
                                     else np.any(np.abs(off) > self.moved_tol, axis=1))
                if off is not None:
                    self.first[combo] = (self.stage, off)
                    self.effect[combo] = off
        now = self.off_target(poses)
        gain = {c: float(now[self.moved[c]].sum()) for c in self.combos}
        order = sorted((c for c in self.combos if gain[c] > 0), key=lambda c: -gain[c])
        if first is not None and first in gain:
            order = [first, *(c for c in order if c != first)]
        return order

    def blocks(self, env: ImitationEnv, stage: Situation, combo: tuple[float, ...],
               poses: NDArray[np.float64], state: dict[str, Any]) -> bool:
        """Whether the command of category ``combo`` that leaves ``poses`` (in ``state``)
        entangles another category: one whose objects are still off target and whose probe
        from ``state`` moves other objects than its first probe did, or its own by more
        than the tolerances differently (e.g. a block set down on another).  Otherwise
        those probes are kept for the next stage."""
        now = self.off_target(poses)
        snapshot, probes = stage.snapshot, {}
        stage.snapshot = state
        try:
            for other in self.combos:
                moved = self.moved.get(other)
                if other == combo or moved is None or not (now[moved] > 0).any():
                    continue
                off = self._probe(env, stage, other, 0, poses)
                if off is None:
                    return True
                now_moved = np.any(np.abs(off) > self.moved_tol, axis=1)
                if (now_moved != moved).any() or (
                        np.abs(off[moved] - self.effect[other][moved]) > self.tol).any():
                    return True
                probes[other] = off
        finally:
            stage.snapshot = snapshot
        for other, off in probes.items():
            self.first[other] = (self.stage + 1, off)
        return False

    def fresh(self, combo: tuple[float, ...]) -> bool:
        """Whether the category's Jacobian was fitted at the current state."""
        return combo in self.jac and self.jac[combo][0] == self.stage

    def fit(self, env: ImitationEnv, stage: Situation, combo: tuple[float, ...],
            poses: NDArray[np.float64], *, refit: bool = False) -> bool:
        """Make sure the category has a Jacobian (``refit``: one of the current state),
        probing each continuous dimension once; False if a probe faulted."""
        if combo in self.jac and not (refit and not self.fresh(combo)):
            return True
        cached = self.first.get(combo)
        offsets = []
        for k in range(self.width):
            if k == 0 and cached is not None and cached[0] == self.stage:
                off: NDArray[np.float64] | None = cached[1]
            else:
                off = self._probe(env, stage, combo, k, poses)
            if off is None:
                return False
            offsets.append(off)
        jac = []
        for dims, objects in self.groups:
            m = len(dims)
            basis = np.eye(m) * self.delta[dims]  # columns: the probes' steps in these dims
            basis[:, 0] = self.delta[dims]
            effect = np.stack([offsets[k][objects].ravel() for k in range(m)], axis=1)
            jac.append(effect @ np.linalg.inv(basis) if m else effect)
        self.jac[combo] = (self.stage, jac)
        return True

    def newton(self, combo: tuple[float, ...], a: NDArray[np.float64], poses: NDArray[np.float64],
               shrink: float) -> NDArray[np.float64]:
        """The Gauss-Newton step from ``a`` (whose rollout gave ``poses``), ``shrink`` times
        its length, inside the bounds (dimensions the bounds clip are held there and the
        others solved again)."""
        r = self.residuals(poses)
        new = a.copy()
        for (dims, objects), jac in zip(self.groups, self.jac[combo][1]):
            if not len(dims):
                continue
            jw = jac * self.weights[objects].ravel()[:, None]
            rg = r[objects].ravel()
            lo, hi, x0 = self.lo[dims], self.hi[dims], a[dims]
            x = x0 + np.linalg.lstsq(jw, -rg, rcond=1e-6)[0]
            held = (x < lo) | (x > hi)
            x = np.clip(x, lo, hi)
            if held.any() and not held.all():
                free = ~held
                rest = rg + jw[:, held] @ (x[held] - x0[held])
                x[free] = np.clip(x0[free] + np.linalg.lstsq(jw[:, free], -rest, rcond=1e-6)[0],
                                  lo[free], hi[free])
            new[dims] = x0 + shrink * (x - x0)
        return new

    def update(self, combo: tuple[float, ...], a: NDArray[np.float64], poses: NDArray[np.float64],
               new: NDArray[np.float64], after: NDArray[np.float64]) -> None:
        """Broyden's rank-one update of each group's Jacobian from the step ``a -> new``."""
        moved = self._offset(after, poses)
        for (dims, objects), jac in zip(self.groups, self.jac[combo][1]):
            s = new[dims] - a[dims]
            ss = float(s @ s)
            if ss > 1e-12:
                y = moved[objects].ravel()
                jac += np.outer(y - jac @ s, s) / ss


class MechanismPolicy:
    """A generating mechanism as a step-by-step policy in the environment's own episode.

    At each new sub-goal it asks the mechanism for a sequence from the current
    state (at most ``env.default_sequence_length`` actions), restores the
    snapshot the proposal started from, and plays the sequence; a sequence that
    runs out before the environment moves on to the next sub-goal is proposed
    again from where it ended, up to ``attempts`` times per sub-goal.  Used by
    ``alice-gym imitate --controller NAME`` and by the datasets' episodes.
    """

    def __init__(self, env: ImitationEnv, mechanism: GeneratingMechanism, rng: np.random.Generator,
                 attempts: int = 3) -> None:
        self.env = env
        self.mechanism = mechanism
        self.rng = rng
        self.attempts = attempts
        self._k = -1
        self._tries = 0
        self._queue: list[NDArray[np.float32]] = []

    def next_action(self) -> NDArray[np.float32] | None:
        """The next action, or None once every sub-goal is done or the attempts ran out."""
        env = self.env
        k = env.subgoal_index
        if k >= len(env.subgoals):
            return None
        if k != self._k:
            self._k, self._tries, self._queue = k, 0, []
        if not self._queue:
            if self._tries >= self.attempts:
                return None
            self._tries += 1
            situation = Situation(observation=env.observe(), snapshot=env.get_state(), subgoal=k,
                                  targets=env.targets, rng=self.rng,
                                  max_steps=int(env.default_sequence_length))
            seq = np.asarray(self.mechanism.propose(env, situation), dtype=np.float32)
            env.set_state(situation.snapshot)
            self._queue = list(seq)
            if not self._queue:
                return None
        return self._queue.pop(0)


def _plan_rank(recipe: Any) -> tuple[int, float]:
    """How good a recipe is for :meth:`AnalyticMechanism._plan`: blocked moves, then the
    summed residual (lower is better)."""
    return int(recipe.info.get("blocked_moves", 0)), float(np.sum(recipe.residuals))


class AnalyticMechanism:
    """The platform's scripted controller, for the situation's sub-goal only.

    The analytic solver (:func:`alice_gym.core.solver.solve`) is run on the model's
    sub-goals ``k - 1`` and ``k`` (just ``0`` for ``k = 0``) from the
    imitator's current poses (with the demonstration's footprints, or the
    imitator's own ``embodiment.imitation_footprints`` where the current
    poses overlap by the former or its plan leaves a move blocked; one still
    action if neither is valid; :meth:`_plan`), the
    embodiment turns that recipe into commands, and its controller is executed
    with ``env.step`` from the snapshot until it finishes (or ``max_steps``
    actions); the actions are recorded and the snapshot restored.  At command
    level (``control="commands"``) the recipe becomes the command layer's own
    commands (:meth:`~alice_gym.bodies.commands.CommandLayer.recipe_actions`),
    one per step.

    From random starts the solver's recipe often leaves a move blocked (a block's target
    is occupied by a block that has not moved yet, or two blocks need each other's
    place), and the robots, which move together, may collide on the way.  Where the
    recipe is blocked or its execution ends outside the tolerances, the mechanism
    also executes :func:`alice_gym.core.rearrange.rearrange`'s plan to the situation's
    targets (one block at a time, parking a block where needed) and keeps whichever
    ends nearer the targets (:meth:`propose`).

    Args:
        on_blocked: the solver's blocked-move policy (``"stop"``, ``"clamp"``
            or ``"plan"``), or ``"auto"`` (the default): the embodiment's own
            :attr:`~alice_gym.bodies.embodiment.Embodiment.blocked_move_policy`
            (the manipulator lifts a block over the others, ``"clamp"``; the
            robots drive around them, ``"plan"``).  The report's ``"stop"``
            (section 9.3) leaves a move short whenever another block lies on
            its straight line, though both bodies can get past (the manipulator
            by lifting, the robots by driving around; :meth:`_plan` plans a
            blocked move again with the robots' own footprints).
        order: the solver's order (``"dependency"``, ``"objects"`` or ``"search"``,
            see :func:`alice_gym.core.solver.solve`).
    """

    name = "analytic"

    def __init__(self, on_blocked: str = "auto", order: str = "dependency") -> None:
        choices = ("auto", *BLOCKED_POLICIES)
        if on_blocked not in choices:
            raise ConfigurationError(
                f"unknown policy {on_blocked!r}; expected {choices_text(choices)}",
                argument="on_blocked",
            )
        if order not in SOLVE_ORDERS:
            raise ConfigurationError(
                f"unknown order {order!r}; expected {choices_text(SOLVE_ORDERS)}",
                argument="order",
            )
        self.on_blocked = on_blocked
        self.order = order

    def blocked_policy(self, embodiment: ImitatorBody) -> str:
        """The blocked-move policy the solver plans with for ``embodiment``: ``on_blocked``,
        or for ``"auto"`` the embodiment's own (``"stop"`` if it declares none)."""
        if self.on_blocked != "auto":
            return self.on_blocked
        return str(getattr(embodiment, "blocked_move_policy", "stop"))

    def _plan(self, env: ImitationEnv, local: Any) -> Any:
        """The solver's recipe for the sub-goals ``local`` from the imitator's poses now, or
        ``None`` if there is no valid plan.

        The demonstration's block footprints first (as ``env.solve_recipe``); the imitator's
        own (``embodiment.imitation_footprints``, e.g. the robots' 4 cm squares) where the
        current poses overlap by the former, or where the former's plan leaves a move
        blocked (a robot 4 cm wide fits by a table edge where the 8 x 5 cm block it stands
        for does not): then the recipe with fewer blocked moves, the smaller summed residual
        breaking ties.
        """
        emb = env.embodiment
        best = None
        for footprints in (env.footprints, getattr(emb, "imitation_footprints", None)):
            if footprints is None:
                continue
            try:
                recipe = solve(local, env.metric_spec, emb.object_poses(), env.workspace,
                               on_blocked=self.blocked_policy(emb), footprints=footprints,
                               order=self.order)  # fmt: skip
            except WorkspaceError:
                continue
            if best is None or _plan_rank(recipe) < _plan_rank(best):
                best = recipe
            if _plan_rank(best)[0] == 0:  # nothing blocked: no need to try further
                break
        return best

    def _rearranged(self, env: ImitationEnv, situation: Situation) -> Any:
        """The plan of :func:`alice_gym.core.rearrange.rearrange` to the situation's targets
        (one block at a time, parking a block where needed), or ``None``.  The blocks'
        footprints are the body's ``planning_footprints`` where it declares them (the
        robots' swept circles), else the demonstration's."""
        emb = env.embodiment
        footprints = getattr(emb, "planning_footprints", None)
        if footprints is None:
            footprints = env.footprints
        try:
            return rearrange(env.metric_spec, emb.object_poses(), situation.targets, footprints,
                             env.workspace, policy=self.blocked_policy(emb))
        except WorkspaceError:
            return None

    def _record(self, env: ImitationEnv, situation: Situation, recipe: Any
                ) -> tuple[list[NDArray[np.float32]], float, bool]:
        """Execute ``recipe`` with ``env.step`` from the snapshot and record the actions;
        returns them with the final ``(cost, within tolerance)`` of the situation's targets
        (the snapshot is restored)."""
        env.set_state(situation.snapshot)
        emb = env.embodiment
        low, high = _bounds(env)
        actions: list[NDArray[np.float32]] = []
        layer = env.command_layer
        if layer is not None:  # command level: the recipe as the body's own commands
            source = layer.recipe_actions(recipe)
            next_action: Callable[[], Any] = lambda: next(source, None)  # noqa: E731
        else:
            controller = emb.controller(emb.commands(recipe))
            next_action = lambda: controller.act(emb)  # noqa: E731
        cost_of = env.metric_spec.cost_function(env.angle_weight, env.position_tolerance,
                                                env.angle_tolerance)
        try:
            while len(actions) < situation.max_steps:
                a = next_action()
                if a is None:
                    break
                a = np.clip(np.asarray(a, dtype=np.float32), low, high)
                actions.append(a)
                _, _, _, _, info = env.step(a)
                if "fault" in info:
                    return actions, math.inf, False
            cost, ok = cost_of(np.asarray(env.safe_poses(), dtype=np.float64),
                               np.asarray(situation.targets, dtype=np.float64))
        finally:
            env.set_state(situation.snapshot)
        return actions, float(cost), bool(ok)

    def propose(self, env: ImitationEnv, situation: Situation) -> NDArray[np.float32]:
        """Record the scripted controller's actions for this sub-goal (restores the snapshot).

        The solver's recipe (:meth:`_plan`) is executed first; where it leaves a move blocked
        or ends outside the tolerances, the rearranging plan (:meth:`_rearranged`) is
        executed too, and the actions of whichever ends nearer the targets are returned.
        """
        env.set_state(situation.snapshot)
        k = int(situation.subgoal)
        sg = env.subgoals
        idx = [k] if k == 0 else [k - 1, k]
        local = _replace(sg, frames=sg.frames[idx], times=sg.times[idx], poses=sg.poses[idx])
        best: tuple[list[NDArray[np.float32]], float, bool] | None = None
        recipe = self._plan(env, local)
        if recipe is not None:
            best = self._record(env, situation, recipe)
        if best is None or not best[2] or _plan_rank(recipe)[0] > 0:
            fallback = self._rearranged(env, situation)
            if fallback is not None:
                tried = self._record(env, situation, fallback)
                if best is None or (tried[2], -tried[1]) > (best[2], -best[1]):
                    best = tried
        if best is None or not best[0]:  # no plan, or nothing to do: one still action
            low, high = _bounds(env)
            return _as_sequence(env, np.clip(np.zeros_like(low), low, high))
        return _as_sequence(env, np.stack(best[0]))


# -------------------------------------------------------------- registry

Factory = Callable[..., GeneratingMechanism]
_REGISTRY: dict[str, Factory] = {
    "analytic": AnalyticMechanism,
    "random": RandomMechanism,
    "random_search": RandomSearchMechanism,
}


def register(name: str, factory: Factory, *, replace: bool = False) -> None:
    """Make ``get(name, **kwargs)`` return ``factory(**kwargs)``.

    Args:
        name: a non-empty name, e.g. ``"sb3"``.
        factory: a callable taking keyword arguments (e.g. ``path=``) and
            returning a :class:`GeneratingMechanism`.
        replace: allow re-registering an existing name.
    """
    if not isinstance(name, str) or not name or not name.strip() == name:
        raise ConfigurationError(
            f"must be a non-empty name without surrounding spaces, got {name!r}", argument="name"
        )
    if not callable(factory):
        raise ConfigurationError(f"must be callable, got {factory!r:.60}", argument="factory")
    if name in _REGISTRY and not replace and _REGISTRY[name] is not factory:
        raise ConfigurationError(
            f"{name!r} is already registered (pass replace=True to override)", argument="name"
        )
    _REGISTRY[name] = factory


def names() -> list[str]:
    """The registered mechanism names, sorted."""
    return sorted(_REGISTRY)


#: The entry-point group through which packages above this one register mechanisms:
#: an entry ``NAME = "module:function"``, where ``function()`` calls :func:`register`.
ENTRY_POINT_GROUP = "alice_gym.generators"

#: Mechanisms that an upper layer registers: name -> the package that provides it
#: (named in the error when that package, or its entry point, is missing).
_PLUGINS = {"sb3": "agents"}


def available_names() -> list[str]:
    """Every mechanism name :func:`get` may build, sorted: the registered ones and those an
    installed package declares in :data:`ENTRY_POINT_GROUP` (or that ``agents`` provides)."""
    declared = {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)}
    return sorted(set(_REGISTRY) | declared | set(_PLUGINS))


def _is_cwd(entry: str) -> bool:
    """Whether the ``sys.path`` entry ``entry`` is the working directory (``""``, ``"."``...)."""
    try:
        return not entry or os.path.samefile(entry, os.getcwd())
    except OSError:
        return False


def _import_top_level(package: str) -> None:
    """Import the top-level ``package`` of a plugin from where it is installed, never from
    the working directory.

    ``agents`` (this distribution's own, :data:`_PLUGINS`) is the folder next to
    ``alice_gym``; another package is searched on ``sys.path`` without the working
    directory (which ``python -m``/``-c`` put first).

    Raises:
        ConfigurationError: ``package`` is already imported from another place (a
            folder of that name shadowing the installed one).
        ImportError: ``package`` is not installed.
    """
    own = package in _PLUGINS.values()
    home = Path(__file__).resolve().parent.parent.parent / package
    module = sys.modules.get(package)
    if module is not None:
        origin = Path(getattr(module, "__file__", None) or "?").resolve().parent
        if own and origin != home:
            raise ConfigurationError(
                f"the {package!r} package was imported from {str(origin)!r}, which shadows the "
                f"installed one at {str(home)!r}; run from another folder", argument="generator")
        return
    if own and (home / "__init__.py").is_file():
        spec = importlib.util.spec_from_file_location(
            package, home / "__init__.py", submodule_search_locations=[str(home)])
        if spec is None or spec.loader is None:
            raise ImportError(f"cannot import {package!r} from {str(home)!r}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[package] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            sys.modules.pop(package, None)
            raise
        return
    saved = list(sys.path)
    sys.path[:] = [entry for entry in saved if not _is_cwd(entry)]
    try:
        importlib.import_module(package)
    finally:
        sys.path[:] = saved + [entry for entry in sys.path if entry not in saved]


def _load_plugin(name: str) -> None:
    """Load the entry point ``name`` of :data:`ENTRY_POINT_GROUP`, which registers it.

    Its package is imported from where it is installed (:func:`_import_top_level`):
    a folder of that name in the working directory is never imported.
    """
    found = list(entry_points(group=ENTRY_POINT_GROUP, name=name))
    package = found[0].module.partition(".")[0] if found else _PLUGINS.get(name)
    if package is None:  # nobody declares it: get() reports an unknown name
        return
    try:
        if not found:
            raise ImportError(f"no {name!r} entry point in the {ENTRY_POINT_GROUP!r} group")
        _import_top_level(package)
        found[0].load()()
    except ImportError as exc:
        raise ConfigurationError(
            f"the {name!r} generating mechanism needs the {package!r} package "
            f"(install alice-gym with the 'rl' extra): {exc}",
            argument="generator",
        ) from exc


def from_spec(spec: str, **kwargs: Any) -> GeneratingMechanism:
    """A mechanism from ``NAME`` or ``NAME:PATH`` (e.g. ``sb3:runs/x/model.zip``).

    ``PATH`` is passed as the ``path`` keyword; other keywords pass through.
    """
    name, sep, path = spec.partition(":")
    if sep:
        kwargs = {**kwargs, "path": path}
    return get(name, **kwargs)


def get(name: str, **kwargs: Any) -> GeneratingMechanism:
    """A new instance of the mechanism registered as ``name``, built with ``kwargs``.

    A name registered through :data:`ENTRY_POINT_GROUP` (``"sb3"``: ``agents``) is
    loaded here on first use.

    Raises:
        ConfigurationError: for an unknown name (the message lists the valid
            ones) or arguments the factory rejects.
    """
    if name not in _REGISTRY:
        _load_plugin(name)
    if name not in _REGISTRY:
        raise ConfigurationError(
            f"unknown generating mechanism {name!r}; expected {choices_text(names())}",
            argument="generator",
        )
    try:
        mechanism = _REGISTRY[name](**kwargs)
    except TypeError as exc:
        raise ConfigurationError(
            f"bad arguments for generating mechanism {name!r}: {exc}", argument="generator"
        ) from exc
    if not isinstance(mechanism, GeneratingMechanism):
        raise ConfigurationError(
            f"factory of {name!r} returned {mechanism!r:.60}, which has no name and propose()",
            argument="generator",
        )
    return mechanism
