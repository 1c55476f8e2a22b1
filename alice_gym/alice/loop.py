"""The ALICE loop: repeated exposures to a demonstration (report section 5, figure 1).

:func:`run` exposes an imitator (a :class:`~alice_gym.bodies.env.JabberwockyEnv`)
to the demonstration again and again.  Each exposure is one episode; for each
of the model's sub-goals ``k`` in turn:

1. the sub-goal's metric targets are computed from the imitator's poses now
   (:func:`alice_gym.core.solver.target_function`, prepared once per sub-goal), and
   the environment's sub-goal bookkeeping is set to ``k`` (so that
   observations, ``env.targets`` and ``env.subgoal_index`` describe it, whether
   or not the previous sub-goal was achieved: a weak imitator still sees every
   sub-goal);
2. the *key* is built (:class:`EffectKey`): the model's effect at ``k``
   (displacement and rotation per object) and optionally the imitator's
   state;
   A sub-goal already achieved at its start (the model did not move, or the
   imitator happens to stand where it should) needs no action: it counts as
   achieved without a lookup (counted in the record's ``already_achieved``).
3. ``library.lookup(key)``: on a *miss* the generating mechanism proposes a
   sequence and a new entry is *created*; on a *hit* the entry is *used*
   (with ``selection="metric"`` every stored sequence is evaluated from the
   snapshot and the best is taken; otherwise the library's named criterion
   chooses one) and, when that is not already a success, the generating
   mechanism is asked too and the entry *modified* if its proposal is better
   by the metric (both evaluated from the same snapshot);
4. the chosen sequence is executed with ``env.step``; every step goes into
   the :class:`~alice_gym.alice.history.History` (action, poses before and
   after); the sub-goal's summed metric at the end is the outcome, recorded
   with :meth:`~alice_gym.alice.library.CorrespondenceLibrary.record_use`.

After each exposure, with ``history=True``, the
:class:`~alice_gym.alice.history.HistoryMechanism` mines the history for
subsequences whose effect matches an entry's key and adds them to the entry
(*update from history*).

Effect frame.  A differential-drive robot's effect rotates with its heading,
so on the robots platform the effects are by default expressed in each
imitator object's own frame at the start (``effect_frame="imitator"``): the
model's displacement rotated by minus the imitator robot's heading, and
likewise the imitator's own displacements in the history.  A sequence found
anywhere in the history then has the same effect when replayed from a
different heading (walls and other robots aside).  ``"world"`` (the default on
other platforms) keeps the table's frame.

Every exposure adds a row to the :class:`Record`.  Runs are deterministic
under ``seed``: the same call gives the same rows except ``wall_time``.
"""

from __future__ import annotations

import csv
import io
import math
import time
import weakref
from dataclasses import dataclass, field
from os import PathLike
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.alice.generators import (
    GeneratingMechanism,
    Situation,
    clip_sequence,
    get,
    rollout_poses,
)
from alice_gym.alice.history import History, HistoryMechanism
from alice_gym.alice.keys import KeyBuilder
from alice_gym.alice.library import SELECTION_CRITERIA, CorrespondenceLibrary
from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.io import atomic_write_text
from alice_gym.core.solver import target_function

__all__ = ["run", "Record", "EffectKey", "RECORD_COLUMNS", "EFFECT_FRAMES", "SELECTIONS"]

#: The columns of :meth:`Record.to_csv`, in order.
RECORD_COLUMNS = (
    "exposure", "library_size", "created", "modified", "history_updates", "hits",
    "mean_metric", "final_metric", "actions", "generator_calls", "wall_time",
    "success", "subgoals_achieved", "env_steps", "sim_steps", "already_achieved",
)  # fmt: skip
#: Frames the effect part of the key can be expressed in.
EFFECT_FRAMES = ("auto", "world", "imitator")
#: How a hit chooses among an entry's sequences: ``"metric"`` or a library criterion.
SELECTIONS = ("metric", *SELECTION_CRITERIA)
#: Which part of the history is mined after each exposure.
MINE_MODES = ("all", "exposure")


# ------------------------------------------------------------------ record


@dataclass
class Record:
    """The per-exposure record of :func:`run`.

    Attributes:
        rows: one dict per exposure with the keys of :data:`RECORD_COLUMNS`,
            plus ``subgoal_metrics``: the summed metric at the end of each
            sub-goal, in order, and ``subgoal_success``: whether each was
            achieved (both kept in memory, not written by :meth:`to_csv`).
        library: the correspondence library at the end.
        config: the run's configuration (JSON-serialisable).
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    library: CorrespondenceLibrary | None = None
    config: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        """The number of exposures recorded."""
        return len(self.rows)

    def column(self, name: str) -> NDArray[Any]:
        """One column as an array (e.g. ``record.column("mean_metric")``)."""
        if name not in RECORD_COLUMNS:
            raise ConfigurationError(
                f"unknown column {name!r}; expected {choices_text(RECORD_COLUMNS)}",
                argument="name",
            )
        return np.array([row[name] for row in self.rows])

    def to_csv_text(self) -> str:
        """The record as CSV text (floats with ``repr`` precision, booleans as 0/1)."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(RECORD_COLUMNS)
        for row in self.rows:
            cells = []
            for col in RECORD_COLUMNS:
                v = row[col]
                if isinstance(v, bool):
                    cells.append(str(int(v)))
                elif isinstance(v, float):
                    cells.append(repr(v))
                else:
                    cells.append(str(v))
            writer.writerow(cells)
        return buf.getvalue()

    def to_csv(self, path: str | PathLike[str]) -> None:
        """Write :meth:`to_csv_text` to ``path`` atomically."""
        atomic_write_text(path, self.to_csv_text())


# --------------------------------------------------------------------- key


def _body_frame(
    start: NDArray[np.float64], end: NDArray[np.float64], heading: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(zero poses, effect)`` with the displacement ``end - start`` rotated by ``-heading``."""
    d = end[..., :2] - start[..., :2]
    c, s = np.cos(heading), np.sin(heading)
    eff = np.empty(np.broadcast_shapes(d.shape[:-1], heading.shape) + (3,))
    eff[..., 0] = c * d[..., 0] + s * d[..., 1]
    eff[..., 1] = -s * d[..., 0] + c * d[..., 1]
    eff[..., 2] = end[..., 2] - start[..., 2]
    return np.zeros_like(eff), eff


class EffectKey:
    """Keys for the loop: a :class:`KeyBuilder` plus the frame of the effect part.

    Args:
        builder: which parts form the key and how they are scaled.
        effect_frame: ``"world"`` or ``"imitator"`` (see the module docstring).
    """

    def __init__(self, builder: KeyBuilder, effect_frame: str = "world") -> None:
        if effect_frame not in EFFECT_FRAMES[1:]:
            raise ConfigurationError(
                f"unknown effect frame {effect_frame!r}; expected {choices_text(EFFECT_FRAMES[1:])}",
                argument="effect_frame",
            )
        self.builder = builder
        self.effect_frame = effect_frame
        # a key of the model's effect alone is built in plain Python (see build)
        self._effect_only = builder.parts == ("model_effect",)

    def build(
        self,
        model_before: NDArray[np.float64],
        model_after: NDArray[np.float64],
        imitator_poses: NDArray[np.float64],
        proprioception: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]:
        """The key of the model's effect ``model_before -> model_after`` for this imitator.

        With the key being the model's effect alone (the default), one ``(N, 3)``
        configuration is encoded in plain Python, the same formulas as
        :meth:`KeyBuilder.build` (faster than numpy for a handful of objects).
        """
        if (self._effect_only and np.ndim(model_before) == 2 and np.ndim(model_after) == 2
                and np.shape(model_before) == np.shape(model_after)):
            return self.prepare(model_before, model_after)(imitator_poses)  # type: ignore[no-any-return]
        if self.effect_frame == "imitator":
            model_before, model_after = _body_frame(model_before, model_after,
                                                    np.asarray(imitator_poses)[..., 2])  # fmt: skip
        return self.builder.build(model_before, model_after, imitator_poses, proprioception)

    def prepare(self, model_before: NDArray[np.float64], model_after: NDArray[np.float64]
                ) -> Any:
        """``key_of(imitator_poses, proprioception=None)``: :meth:`build` for one model effect.

        For the default key (the model's effect alone) the per-object effect is
        computed once here and only the imitator frame's rotation at each call
        (the same operations as :meth:`build`, so the same key, bit for bit;
        tested); otherwise ``key_of`` calls :meth:`build`.
        """
        if not (self._effect_only and np.ndim(model_before) == 2 and np.ndim(model_after) == 2
                and np.shape(model_before) == np.shape(model_after)):
            return lambda imitator_poses, proprioception=None: self.build(
                model_before, model_after, imitator_poses, proprioception)
        b = self.builder
        w = b.weights.get("model_effect", 1.0)
        ls, an = b.length_scale * w, b.angle_scale * w
        sincos = b.angle_encoding == "sincos"
        pi, two_pi = math.pi, 2.0 * math.pi
        moves: list[tuple[float, float]] = []
        angles: list[tuple[float, ...]] = []
        before = np.asarray(model_before, dtype=np.float64).tolist()
        after = np.asarray(model_after, dtype=np.float64).tolist()
        for (x0, y0, t0), (x1, y1, t1) in zip(before, after):
            dt = t1 - t0
            moves.append((x1 - x0, y1 - y0))
            if sincos:
                angles.append((math.cos(dt) * an, math.sin(dt) * an))
            else:
                wrapped = (dt + pi) % two_pi - pi
                if wrapped <= -pi:
                    wrapped += two_pi
                angles.append(((dt if -pi < dt <= pi else wrapped) * an,))
        shape = np.shape(model_before)
        if self.effect_frame == "world":
            out: list[float] = []
            for (dx, dy), ang in zip(moves, angles):
                out += (dx * ls, dy * ls, *ang)
            key = np.array(out, dtype=np.float64)
            if not np.isfinite(key).all():
                raise ConfigurationError("contains NaN or infinity", argument="model_before")
            key.setflags(write=False)
            return lambda imitator_poses=None, proprioception=None: key.copy()
        cos, sin = math.cos, math.sin

        def key_of(imitator_poses: Any, proprioception: Any = None) -> NDArray[np.float64]:
            if imitator_poses is None:
                raise ConfigurationError("is required by the imitator effect frame",
                                         argument="imitator_poses")
            imitator = np.asarray(imitator_poses, dtype=np.float64)
            if imitator.shape != shape:
                raise ConfigurationError(f"has shape {imitator.shape}, model_before {shape}",
                                         argument="imitator_poses")
            out: list[float] = []
            for (dx, dy), ang, h in zip(moves, angles, imitator[:, 2].tolist()):
                c, s = cos(h), sin(h)
                out += ((c * dx + s * dy) * ls, (-s * dx + c * dy) * ls, *ang)
            key = np.array(out, dtype=np.float64)
            if not np.isfinite(key).all():
                raise ConfigurationError("contains NaN or infinity", argument="model_before")
            return key

        return key_of

    def history_key_fn(self) -> Any:
        """``key_fn(start, end, context=None)`` for :meth:`HistoryMechanism.mine`."""
        if self.effect_frame == "world":
            return self.builder.history_key_fn()
        builder = self.builder

        def key_fn(
            start: NDArray[np.float64], end: NDArray[np.float64], context: Any = None
        ) -> NDArray[np.float64]:
            start = np.asarray(start, dtype=np.float64)
            b, a = _body_frame(start, np.asarray(end, dtype=np.float64), start[..., 2])
            return builder.build(b, a, start, context)

        return key_fn

    def effect_value_fn(self, n_objects: int, proprioception_dim: int = 0) -> Any:
        """A history ``value_fn``: the summed per-object effect mismatch in metres.

        For each object, the Euclidean norm of its block of the ``model_effect``
        part of ``effect_key - entry_key``, divided by the builder's
        ``length_scale``: what a displacement metric would score if the
        sequence had the same effect when replayed.  ``None`` without a
        ``model_effect`` part.

        The function carries ``batch(effect_keys (M, D), entry_keys (M, D)) ->
        (M,)``, the same values for many matches at once (the scalar form is
        that batch of one, so both give identical numbers), which
        :meth:`HistoryMechanism.mine` uses when present.
        """
        b = self.builder
        if "model_effect" not in b.parts:
            return None
        offset = 0
        width = 2 + (2 if b.angle_encoding == "sincos" else 1)
        for p in b.parts[: b.parts.index("model_effect")]:
            offset += proprioception_dim if p == "proprioception" else n_objects * width
        scale = b.length_scale * b.weights.get("model_effect", 1.0)

        def batch(effect_keys: NDArray[np.float64], entry_keys: NDArray[np.float64]
                  ) -> NDArray[np.float64]:  # fmt: skip
            diff = (np.asarray(effect_keys, dtype=np.float64)
                    - np.asarray(entry_keys, dtype=np.float64))[:, offset : offset + n_objects * width]
            per = np.sqrt(np.sum(diff.reshape(-1, n_objects, width) ** 2, axis=2))
            return np.asarray(np.sum(per, axis=1) / scale, dtype=np.float64)

        def value_fn(actions: Any, effect_key: NDArray[np.float64],
                     entry_key: NDArray[np.float64]) -> float:  # fmt: skip
            return float(batch(np.asarray(effect_key)[None], np.asarray(entry_key)[None])[0])

        value_fn.batch = batch  # type: ignore[attr-defined]
        return value_fn

    def to_dict(self) -> dict[str, Any]:
        """The builder's description plus ``effect_frame`` (the library's ``key_config``)."""
        return {**self.builder.to_dict(), "effect_frame": self.effect_frame}


def default_key_builder(env: Any) -> KeyBuilder:
    """The model's effect only; angles weighted like the env's metric, or negligibly.

    With an angular metric, one radian counts ``env.angle_weight`` metres (as
    in the metric); otherwise rotations barely count (the imitator need not
    match them).
    """
    uses_angle = bool(getattr(env.metric_spec, "uses_angle", False))
    return KeyBuilder(("model_effect",), length_scale=1.0,
                      angle_scale=float(env.angle_weight) if uses_angle else 1e-6)  # fmt: skip


# -------------------------------------------------------------------- run


class _StepCounter:
    """A transparent proxy of the environment that counts ``step`` calls."""

    def __init__(self, env: Any) -> None:
        self._env = env
        self.count = 0
        self.sim_steps = 0

    def step(self, action: Any) -> Any:
        self.count += 1
        out = self._env.step(action)
        self.sim_steps += int(out[4].get("sim_steps", 1))
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self._env, name)


def _positive_int(value: Any, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigurationError(f"must be an integer >= {minimum}, got {value!r}", argument=name)
    return int(value)


def _resolve_env(env: Any) -> Any:
    if isinstance(env, str):
        import gymnasium as gym

        import alice_gym  # noqa: F401  (registers the ids)

        env = gym.make(env)
    base = getattr(env, "unwrapped", env)
    for attr in ("subgoals", "metric_spec", "embodiment", "get_state", "set_state"):
        if not hasattr(base, attr):
            raise ConfigurationError(
                f"must be a JabberwockyEnv (or its id), got {type(base).__name__}", argument="env"
            )
    return base


def _check_library_keys(library: CorrespondenceLibrary, keys: EffectKey) -> None:
    """A continued library must have been keyed the way this run keys (else no key can match)."""
    stored = getattr(library, "key_config", None)
    wanted = keys.to_dict()
    if stored and stored != wanted:
        diff = sorted(k for k in set(stored) | set(wanted) if stored.get(k) != wanted.get(k))
        raise ConfigurationError(
            f"the library was keyed differently from this run (key_config differs in "
            f"{choices_text(diff)}); build it with the same platform, metrics and key builder",
            argument="library",
        )


def _float(x: float) -> float:
    return float(x) if math.isfinite(x) else float("nan")


def run(
    env: Any,
    generator: GeneratingMechanism | str,
    exposures: int = 10,
    history: bool = True,
    *,
    seed: int = 0,
    random_starts: bool = False,
    threshold: float = 0.02,
    key_builder: KeyBuilder | None = None,
    effect_frame: str = "auto",
    library: CorrespondenceLibrary | None = None,
    history_mechanism: HistoryMechanism | None = None,
    history_window: int = 20000,
    history_max_length: int | None = None,
    mine: str = "all",
    selection: str = "metric",
    max_sequences: int = 5,
    max_steps_per_subgoal: int | None = None,
    progress: bool = True,
) -> Record:
    """Expose the imitator to the demonstration ``exposures`` times (the ALICE loop).

    Args:
        env: a :class:`~alice_gym.bodies.env.JabberwockyEnv` (wrappers are looked
            through) or a registered id such as ``"Jabberwocky-Robots-v0"``.
        generator: a :class:`GeneratingMechanism` or a registered name
            (:func:`alice_gym.alice.generators.get`).
        exposures: how many exposures (episodes).
        history: run the history mechanism after each exposure.
        seed: seeds the environment's first reset and the loop's random
            generator (passed to the mechanism as ``situation.rng``).
        random_starts: a new random imitator start each exposure, drawn from the
            environment's ``np_random`` (seeded by the first ``reset``).
        threshold: the library's similarity threshold (key distance), used
            when ``library`` is not given.
        key_builder: which parts form the key (default:
            :func:`default_key_builder`).
        effect_frame: ``"world"``, ``"imitator"`` or ``"auto"`` (``"imitator"``
            on the robots platform, ``"world"`` elsewhere).
        library: a library to continue (default: a new one with ``threshold``,
            ``max_sequences``, retention ``"best"``).
        history_mechanism: default: ``HistoryMechanism(max_length=
            max_steps_per_subgoal, retention="best", keep=max_sequences)`` valued by
            :meth:`EffectKey.effect_value_fn`.
        history_window: the most steps the history keeps.
        history_max_length: the longest subsequence mined (default
            ``max_steps_per_subgoal``).
        mine: after each exposure, mine the whole history window (``"all"``: new
            entries also learn from older experience) or only subsequences that
            end in this exposure (``"exposure"``: cheaper).
        selection: on a hit, ``"metric"`` (evaluate every stored sequence from
            the snapshot and take the best) or a library criterion
            (``"shortest"``, ``"best_recent"``, ``"most_used"``, ``"random"``).
        max_sequences: the most sequences a new library's entry keeps.
        max_steps_per_subgoal: the longest sequence a mechanism may propose
            (default: the environment's ``default_sequence_length``, sized per
            platform and control level so that ``analytic`` can finish every
            sub-goal).
        progress: show a tqdm progress bar.

    Returns:
        The :class:`Record` (rows, the final library and the configuration).
    """
    base = _resolve_env(env)
    exposures = _positive_int(exposures, "exposures")
    if max_steps_per_subgoal is None:
        max_steps_per_subgoal = int(getattr(base, "default_sequence_length", 40))
    max_steps = _positive_int(max_steps_per_subgoal, "max_steps_per_subgoal")
    seed = _positive_int(seed, "seed", minimum=0)
    if selection not in SELECTIONS:
        raise ConfigurationError(
            f"unknown selection {selection!r}; expected {choices_text(SELECTIONS)}",
            argument="selection",
        )
    gen = get(generator) if isinstance(generator, str) else generator
    if not isinstance(gen, GeneratingMechanism):
        raise ConfigurationError(
            f"must be a GeneratingMechanism or a registered name, got {generator!r:.60}",
            argument="generator",
        )
    if mine not in MINE_MODES:
        raise ConfigurationError(
            f"unknown mining mode {mine!r}; expected {choices_text(MINE_MODES)}", argument="mine"
        )
    if effect_frame not in EFFECT_FRAMES:
        raise ConfigurationError(
            f"unknown effect frame {effect_frame!r}; expected {choices_text(EFFECT_FRAMES)}",
            argument="effect_frame",
        )
    if effect_frame == "auto":
        effect_frame = "imitator" if base.embodiment.name == "robots" else "world"
    builder = key_builder if key_builder is not None else default_key_builder(base)
    keys = EffectKey(builder, effect_frame)
    n = int(base.n_objects)
    uses_proprio = "proprioception" in builder.parts
    proprio_dim = int(np.size(base.embodiment.proprioception())) if uses_proprio else 0
    if library is not None:
        _check_library_keys(library, keys)
    else:
        library = CorrespondenceLibrary(threshold, max_sequences=max_sequences,
                                        selection="best_recent", retention="best",
                                        key_config=keys.to_dict())  # fmt: skip
    if history_mechanism is None:
        history_mechanism = HistoryMechanism(
            max_length=max_steps if history_max_length is None else history_max_length,
            retention="best", keep=library.max_sequences,
            value_fn=keys.effect_value_fn(n, proprio_dim), use_context=uses_proprio,
        )
    key_fn = keys.history_key_fn()
    hist = History(history_window)
    rng = np.random.default_rng(seed)
    counted = _StepCounter(base)
    emb = base.embodiment
    spec = base.metric_spec
    n_sub = len(base.subgoals)
    pos_tol, ang_tol = base.position_tolerance, base.angle_tolerance
    w_angle = base.angle_weight
    config = {
        "format": "alice-gym/alice-run", "version": 1,
        "scenario": getattr(base, "scenario_name", None),
        "platform": emb.name, "control": getattr(base, "control", "low"),
        "metrics": spec.to_string(), "granularity": base.granularity,
        "generator": getattr(gen, "name", type(gen).__name__), "exposures": exposures,
        "history": bool(history), "seed": seed, "random_starts": bool(random_starts),
        "threshold": library.threshold, "effect_frame": effect_frame,
        "key_config": keys.to_dict(), "selection": selection,
        "max_sequences": library.max_sequences, "max_steps_per_subgoal": max_steps,
        "history_window": history_window, "mine": mine,
        "history_max_length": history_mechanism.max_length,
    }  # fmt: skip
    record = Record(library=library, config=config)

    # the summed metric and the sub-goal test of one configuration, without re-validation
    cost_of = spec.cost_function(w_angle, pos_tol, ang_tol)

    # stored sequences clipped to the action space once (their actions are read-only;
    # a replaced actions array is noticed); weak keys: a sequence the library drops
    # leaves the cache too
    clipped: weakref.WeakKeyDictionary[Any, tuple[Any, NDArray[np.float32]]] = (
        weakref.WeakKeyDictionary())

    def evaluate(sit: Situation, actions: NDArray[np.floating[Any]], stored: Any = None
                 ) -> tuple[float, bool]:  # fmt: skip
        if stored is not None:
            cached = clipped.get(stored)
            if cached is None or cached[0] is not actions:
                cached = clipped[stored] = (actions, clip_sequence(base, actions))
            actions = cached[1]
        # (rollout_poses counts its steps in sit.env_steps, not through env.step)
        poses, fault = rollout_poses(base, sit, actions, restore=False,
                                     clipped=stored is not None)  # fmt: skip
        return (math.inf, False) if fault else cost_of(poses[-1], sit.targets)

    # each sub-goal's targets as a function of the imitator's poses, prepared once
    target_fns = [target_function(spec, *base.subgoals.model_pair(k)) for k in range(n_sub)]
    key_fns = [keys.prepare(*base.subgoals.model_pair(k)) for k in range(n_sub)]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=exposures, desc=f"ALICE {config['generator']}", unit="exposure")
    start_poses = None
    for exposure in range(exposures):
        t0 = time.perf_counter()
        counted.count = counted.sim_steps = 0
        env_steps = sim_steps = 0
        created = modified = hits = gen_calls = actions_done = already = 0
        values: list[float] = []
        oks: list[bool] = []
        first_step = hist.total
        if random_starts:
            if exposure == 0:
                base.reset(seed=seed)
            start_poses = base.sample_start()
            base.reset(options={"imitator_start": start_poses})
        else:
            base.reset(seed=seed if exposure == 0 else None)
        faulted = False
        for k in range(n_sub):
            poses0 = emb.object_poses().copy()
            targets = target_fns[k](poses0)
            if faulted:  # the episode ended: the rest score as if nothing moved
                values.append(cost_of(poses0, targets)[0])
                oks.append(False)
                continue
            base.begin_subgoal(k, targets, poses0)
            value0, ok0 = cost_of(poses0, targets)
            if ok0:  # already achieved where it starts: nothing to do, nothing to learn
                values.append(value0)
                oks.append(True)
                already += 1
                continue
            snapshot = base.get_state()
            proprio = emb.proprioception().copy() if uses_proprio else None
            key = key_fns[k](poses0, proprio)
            sit = Situation(observation=base.observe(), snapshot=snapshot, subgoal=k,
                            targets=targets, rng=rng, max_steps=max_steps)  # fmt: skip
            entry = library.lookup(key)
            chosen: NDArray[np.floating[Any]]
            seq_obj = None
            if entry is None:
                chosen = gen.propose(counted, sit)
                gen_calls += 1
                base.set_state(snapshot)
                entry = library.create(key, chosen, source=gen.name, exposure=exposure)
                seq_obj = entry.sequences[0]
                created += 1
            else:
                hits += 1
                if selection == "metric":
                    cands = list(entry.sequences)
                else:
                    cands = [library.use(entry, selection, rng=rng)]
                scores = [evaluate(sit, c.actions, c) for c in cands]
                i_best = min(range(len(cands)), key=lambda j: (scores[j][0], j))
                seq_obj = cands[i_best]
                chosen = seq_obj.actions
                best_score, best_ok = scores[i_best]
                if not best_ok:  # the entry may be improvable: ask the mechanism too,
                    # from the best stored sequence as a starting point
                    sit.warm_start = np.asarray(chosen, dtype=np.float32)[:max_steps]
                    proposal = gen.propose(counted, sit)
                    gen_calls += 1
                    p_score, _ = evaluate(sit, proposal)
                    if p_score < best_score and library.modify(
                        entry, proposal, gen.name, exposure=exposure
                    ):
                        modified += 1
                        idx = entry.find(proposal)
                        seq_obj = None if idx is None else entry.sequences[idx]
                        chosen = np.asarray(proposal)
                base.set_state(snapshot)
            # execute, recording every step into the history in one block
            seq = np.asarray(chosen)
            traj = np.empty((len(seq) + 1, n, 3))
            traj[0] = emb.object_poses()
            contexts = np.empty((len(seq), proprio_dim)) if uses_proprio else None
            done = 0
            for a in seq:
                if contexts is not None:
                    contexts[done] = proprio
                info = base.step(a)[4]
                sim_steps += int(info.get("sim_steps", 1))
                traj[done + 1] = emb.object_poses()
                done += 1
                if "fault" in info:
                    faulted = True
                    break
                if uses_proprio:
                    proprio = emb.proprioception()
            good = done - int(faulted)  # the steps that ended well
            if not np.isfinite(traj[1 : good + 1]).all():  # (the environment reports it first)
                finite = np.isfinite(traj[1 : good + 1]).all(axis=(1, 2))
                faulted, good = True, int(np.argmin(finite))
            env_steps += done
            actions_done += done
            if good and history:  # (without the history mechanism nothing reads it)
                hist.extend(seq[:good], traj[: good + 1],
                            None if contexts is None else contexts[:good])  # fmt: skip
            end = traj[done].copy() if not faulted else base.safe_poses()
            value, ok = cost_of(end, targets)
            values.append(value)
            oks.append(bool(ok))
            if seq_obj is not None and math.isfinite(value):
                library.record_use(entry, seq_obj, value, ok)
            env_steps += sit.env_steps
            sim_steps += sit.sim_steps
        history_updates = 0
        if history and len(hist) > 0:
            history_updates = history_mechanism.mine(hist, library, key_fn, exposure=exposure,
                                                     since=None if mine == "all" else first_step)  # fmt: skip
        env_steps += counted.count
        achieved = sum(oks)
        row = {
            "exposure": exposure,
            "library_size": len(library),
            "created": created,
            "modified": modified,
            "history_updates": int(history_updates),
            "hits": hits,
            "mean_metric": _float(float(np.mean(values))),
            "final_metric": _float(values[-1]),
            "actions": actions_done,
            "generator_calls": gen_calls,
            "wall_time": time.perf_counter() - t0,
            "success": bool(achieved == n_sub and not faulted),
            "subgoals_achieved": achieved,
            "env_steps": env_steps,
            "sim_steps": sim_steps + counted.sim_steps,
            "already_achieved": already,
            "subgoal_metrics": [_float(v) for v in values],
            "subgoal_success": oks,
        }
        record.rows.append(row)
        if bar is not None:
            bar.set_postfix(library=len(library), metric=f"{row['mean_metric']:.4f}")
            bar.update(1)
    if bar is not None:
        bar.close()
    return record

