"""The ALICE loop: repeated exposures to a demonstration (report section 5, figure 1).

:func:`run` exposes an imitator (a :class:`~alice_gym.bodies.env.JabberwockyEnv`, or
any :class:`~alice_gym.alice.protocol.ImitationEnv`) to the demonstration again and
again, as its :class:`LoopConfig` says.  Each exposure is one episode; for each of
the model's sub-goals ``k`` in turn:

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
import warnings
import weakref
from dataclasses import dataclass, field, fields, replace
from os import PathLike
from typing import Any, cast

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from tqdm.auto import tqdm

import alice_gym  # noqa: F401  (registers the environment ids that run() accepts)
from alice_gym.alice.generators import (
    GeneratingMechanism,
    Situation,
    clip_sequence,
    get,
    rollout_poses,
)
from alice_gym.alice.history import History, HistoryMechanism
from alice_gym.alice.keys import KeyBuilder
from alice_gym.alice.library import (
    SELECTION_CRITERIA,
    ActionSequence,
    CorrespondenceLibrary,
    Entry,
)
from alice_gym.alice.objects import (
    ADAPT_CORRECTIONS,
    KEY_MODES,
    ObjectKeys,
    ObjectPlan,
    Pick,
    adapted_part,
    object_key_builder,
    object_layer,
)
from alice_gym.alice.protocol import ImitationEnv
from alice_gym.core.errors import ConfigurationError, LibraryFileError, choices_text
from alice_gym.core.io import atomic_write_text
from alice_gym.core.solver import target_function
from alice_gym.core.validate import positive_int

__all__ = ["run", "check_run", "LoopConfig", "Record", "EffectKey", "RECORD_COLUMNS", "EFFECT_FRAMES", "SELECTIONS"]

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
        history: the imitator's history at the end (pass it as ``history_buffer``
            to a later run to mine it there).

    Rows also carry, in memory only, ``needing_action`` (sub-goals not achieved
    at their start), ``served`` (those executed from the library without asking
    the mechanism; ``served_adapted`` of them with a part adapted from
    neighbours), ``search_env_steps`` and ``search_sim_steps`` (the mechanism's
    own rollouts' steps and low-level steps) and ``library_sim_steps`` (the
    low-level steps of the loop's own rollouts: stored and adapted sequences
    evaluated from the snapshot).
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    library: CorrespondenceLibrary | None = None
    config: dict[str, Any] = field(default_factory=dict)
    history: History | None = None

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


def default_key_builder(env: ImitationEnv) -> KeyBuilder:
    """The model's effect only; angles weighted like the env's metric, or negligibly.

    With an angular metric, one radian counts ``env.angle_weight`` metres (as
    in the metric); otherwise rotations barely count (the imitator need not
    match them).
    """
    uses_angle = bool(getattr(env.metric_spec, "uses_angle", False))
    return KeyBuilder(("model_effect",), length_scale=1.0,
                      angle_scale=float(env.angle_weight) if uses_angle else 1e-6)  # fmt: skip


# ------------------------------------------------------------------ config


@dataclass(frozen=True)
class LoopConfig:
    """How :func:`run` runs the loop: one field per keyword of :func:`run`.

    Checked on construction (the same checks and messages as :func:`run`'s
    keywords); :func:`run` builds one from its keywords, or takes one as
    ``config=`` (its keywords then replace fields).

    Attributes:
        exposures: how many exposures (episodes), ``>= 1``.
        history: run the history mechanism after each exposure.
        seed: seeds the environment's first reset and the loop's random
            generator (passed to the mechanism as ``situation.rng``), ``>= 0``.
        random_starts: a new random imitator start each exposure, drawn from the
            environment's ``np_random`` (seeded by the first ``reset``).
        threshold: the library's similarity threshold (key distance), used
            when ``library`` is not given.
        key_builder: which parts form the key (None: :func:`default_key_builder`).
        effect_frame: ``"world"``, ``"imitator"`` or ``"auto"`` (``"imitator"``
            on the robots platform, ``"world"`` elsewhere).
        library: a library to continue (it is updated in place); None: a new one
            with ``threshold``, ``max_sequences``, retention ``"best"``.
        history_mechanism: None: ``HistoryMechanism(max_length=
            max_steps_per_subgoal, retention="best", keep=max_sequences)`` valued
            by :meth:`EffectKey.effect_value_fn`.
        history_window: the most steps the history keeps.
        history_max_length: the longest subsequence mined (None:
            ``max_steps_per_subgoal``).
        mine: after each exposure, mine the whole history window (``"all"``: new
            entries also learn from older experience) or only subsequences that
            end in this exposure (``"exposure"``: cheaper).
        selection: on a hit, ``"metric"`` (evaluate every stored sequence from
            the snapshot and take the best) or a library criterion
            (``"shortest"``, ``"best_recent"``, ``"most_used"``, ``"random"``).
        max_sequences: the most sequences a new library's entry keeps.
        max_steps_per_subgoal: the longest sequence a mechanism may propose
            (None: the environment's ``default_sequence_length``, sized per
            platform and control level so that ``analytic`` can finish every
            sub-goal).
        progress: show a tqdm progress bar.
        key_mode: ``"scene"`` (one key of every object's effect, the report's) or
            ``"object"`` (each object keyed and served apart, re-targeted to the
            object it is applied to: :mod:`alice_gym.alice.objects`; needs
            ``control="commands"``).
        warm_radius: on a miss, the nearest entry within this key distance hands the
            mechanism its sequence as a warm start (re-targeted in key mode
            ``"object"``); None: no warm start on a miss.
        adapt: in key mode ``"object"``, an object that misses is tried with a part
            adapted from its neighbours within ``warm_radius``
            (:func:`alice_gym.alice.objects.adapted_part`), verified by a rollout,
            before the mechanism is asked.
        history_buffer: a :class:`History` to continue (updated in place), so that
            the history mechanism mines experience from earlier runs (e.g. earlier
            demonstrations of a stream); None: a new one of ``history_window``
            steps.  In key mode ``"object"`` it holds one object per step.
    """

    exposures: int = 10
    history: bool = True
    seed: int = 0
    random_starts: bool = False
    threshold: float = 0.02
    key_builder: KeyBuilder | None = None
    effect_frame: str = "auto"
    library: CorrespondenceLibrary | None = None
    history_mechanism: HistoryMechanism | None = None
    history_window: int = 20000
    history_max_length: int | None = None
    mine: str = "all"
    selection: str = "metric"
    max_sequences: int = 5
    max_steps_per_subgoal: int | None = None
    progress: bool = True
    key_mode: str = "scene"
    warm_radius: float | None = None
    history_buffer: History | None = None
    adapt: bool = False

    def __post_init__(self) -> None:
        set_field = object.__setattr__
        set_field(self, "exposures", positive_int(self.exposures, "exposures"))
        if self.max_steps_per_subgoal is not None:
            set_field(self, "max_steps_per_subgoal",
                      positive_int(self.max_steps_per_subgoal, "max_steps_per_subgoal"))
        set_field(self, "seed", positive_int(self.seed, "seed", minimum=0))
        if self.selection not in SELECTIONS:
            raise ConfigurationError(
                f"unknown selection {self.selection!r}; expected {choices_text(SELECTIONS)}",
                argument="selection",
            )
        if self.mine not in MINE_MODES:
            raise ConfigurationError(
                f"unknown mining mode {self.mine!r}; expected {choices_text(MINE_MODES)}",
                argument="mine",
            )
        if self.key_mode not in KEY_MODES:
            raise ConfigurationError(
                f"unknown key mode {self.key_mode!r}; expected {choices_text(KEY_MODES)}",
                argument="key_mode",
            )
        if self.warm_radius is not None and not (
                isinstance(self.warm_radius, (int, float)) and math.isfinite(self.warm_radius)
                and self.warm_radius >= 0):
            raise ConfigurationError(f"must be a finite number >= 0 or None, got "
                                     f"{self.warm_radius!r:.60}", argument="warm_radius")
        if self.history_buffer is not None and not isinstance(self.history_buffer, History):
            raise ConfigurationError(f"must be a History or None, got {self.history_buffer!r:.60}",
                                     argument="history_buffer")
        if self.effect_frame not in EFFECT_FRAMES:
            raise ConfigurationError(
                f"unknown effect frame {self.effect_frame!r}; expected "
                f"{choices_text(EFFECT_FRAMES)}",
                argument="effect_frame",
            )


_CONFIG_FIELDS = tuple(f.name for f in fields(LoopConfig))


class _FromConfig:
    """The default of :func:`run`'s positional ``exposures`` and ``history``: the config's."""

    def __repr__(self) -> str:
        return "<from config>"


_FROM_CONFIG: Any = _FromConfig()


def _check_options(options: dict[str, Any]) -> None:
    """Raise ``TypeError`` for a keyword of :func:`run` that is not a :class:`LoopConfig` field."""
    for name in options:
        if name not in _CONFIG_FIELDS:
            raise TypeError(f"run() got an unexpected keyword argument {name!r}")


def _loop_config(config: LoopConfig | None, options: dict[str, Any]) -> LoopConfig:
    """``config`` (default: the defaults) with ``options`` replacing fields, checked."""
    if config is None:
        return LoopConfig(**options)
    if not isinstance(config, LoopConfig):
        raise ConfigurationError(f"must be a LoopConfig, got {config!r:.60}", argument="config")
    return replace(config, **options) if options else config


# --------------------------------------------------------------- the loop


class _StepCounter:
    """A transparent proxy of the environment that counts ``step`` calls."""

    def __init__(self, env: ImitationEnv) -> None:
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


def _resolve_env(env: ImitationEnv | gym.Env[Any, Any] | str) -> ImitationEnv:
    if isinstance(env, str):
        env = gym.make(env)  # (importing alice_gym registered the ids)
    base = getattr(env, "unwrapped", env)
    for attr in ("subgoals", "metric_spec", "embodiment", "get_state", "set_state"):
        if not hasattr(base, attr):
            raise ConfigurationError(
                f"must be a JabberwockyEnv (or its id), got {type(base).__name__}", argument="env"
            )
    return cast(ImitationEnv, base)


def _resolve_generator(generator: GeneratingMechanism | str) -> GeneratingMechanism:
    gen = get(generator) if isinstance(generator, str) else generator
    if not isinstance(gen, GeneratingMechanism):
        raise ConfigurationError(
            f"must be a GeneratingMechanism or a registered name, got {generator!r:.60}",
            argument="generator",
        )
    return gen


def _library_error(library: CorrespondenceLibrary, reason: str) -> Exception:
    """The error of a continued library that does not fit the run: naming its file if any."""
    source = getattr(library, "source", None)
    if source is not None:
        return LibraryFileError(f"does not fit this run: {reason}", path=source)
    return ConfigurationError(reason, argument="library")


def _check_library(library: CorrespondenceLibrary, wanted: dict[str, Any], key_dim: int,
                   action_dim: int) -> None:
    """A continued library must have been keyed the way this run keys (else no key can
    match), at this control level, with keys and actions of this run's widths.  A
    ``key_config`` saved before it named its ``control`` and ``key_mode`` is taken as
    whole-scene keys at any level (its widths are still checked)."""
    stored = getattr(library, "key_config", None)
    if stored and "control" not in stored:
        where = getattr(library, "source", None) or "the library"
        warnings.warn(f"{where} does not record its control level (made before libraries "
                      f"did); it is taken as made at this run's, {wanted.get('control')!r}",
                      stacklevel=3)
    if stored:
        stored = {"key_mode": "scene", **stored}
        given = {"key_mode": "scene", **wanted}
        diff = sorted(k for k in set(stored) | set(given) if stored.get(k) != given.get(k)
                      and not (k == "control" and k not in (library.key_config or {})))
        if diff:
            shown = "; ".join(f"{k}: {stored.get(k)!r:.40} there, {given.get(k)!r:.40} here"
                              for k in diff)  # fmt: skip
            raise _library_error(library, (
                f"the library was keyed differently from this run (key_config differs in "
                f"{choices_text(diff)}: {shown}); build it with the same platform, control "
                "level, metrics and key builder"))
    if library.key_dim is not None and library.key_dim != key_dim:
        raise _library_error(library, f"its keys have {library.key_dim} components, this "
                                      f"run's {key_dim}")  # fmt: skip
    if library.action_dim is not None and library.action_dim != action_dim:
        raise _library_error(library, f"its actions are {library.action_dim} wide, this "
                                      f"run's {action_dim} (another body, object count or "
                                      "control level)")  # fmt: skip


def _float(x: float) -> float:
    return float(x) if math.isfinite(x) else float("nan")


@dataclass
class _Tally:
    """What one exposure counts, sub-goal by sub-goal."""

    created: int = 0
    modified: int = 0
    hits: int = 0
    gen_calls: int = 0
    actions: int = 0
    already: int = 0
    env_steps: int = 0
    sim_steps: int = 0
    faulted: bool = False
    needing: int = 0
    served: int = 0
    adapted: int = 0
    exec_sim: int = 0
    search_env: int = 0
    search_sim: int = 0
    values: list[float] = field(default_factory=list)
    oks: list[bool] = field(default_factory=list)

    def score(self, value: float, ok: bool) -> None:
        """Record one sub-goal's summed metric at its end and whether it was achieved."""
        self.values.append(value)
        self.oks.append(ok)


@dataclass
class _Choice:
    """The sequence a sub-goal executes: its library entry and stored sequence (if any)."""

    entry: Entry
    stored: ActionSequence | None
    actions: NDArray[np.floating[Any]]


class _Loop:
    """One run of the loop: the environment, the mechanism, the library and the history,
    with each sub-goal's targets and key prepared once.

    :meth:`exposure` is one episode, in named steps: :meth:`_start` (the exposure),
    :meth:`_subgoal` (the sub-goal: targets, key), :meth:`_choose` (the lookup, with
    :meth:`_miss` / :meth:`_hit` and :meth:`_propose_better`: the proposal and the
    update of the entry), :meth:`_execute` (the chosen sequence, into the history) and
    :meth:`_mine` (the update from history).
    """

    def __init__(self, base: ImitationEnv, gen: GeneratingMechanism, cfg: LoopConfig) -> None:
        self.base, self.gen, self.cfg = base, gen, cfg
        max_steps = cfg.max_steps_per_subgoal
        if max_steps is None:
            max_steps = positive_int(int(getattr(base, "default_sequence_length", 40)),
                                     "max_steps_per_subgoal")
        self.max_steps = max_steps
        frame = cfg.effect_frame
        if frame == "auto":
            frame = base.embodiment.effect_frame
        self.effect_frame = frame
        self.layer: Any = object_layer(base) if cfg.key_mode == "object" else None
        self.objects: ObjectKeys | None = None
        if self.layer is not None:
            builder = cfg.key_builder if cfg.key_builder is not None else object_key_builder(base)
            self.objects = ObjectKeys(builder, frame)
        else:
            builder = cfg.key_builder if cfg.key_builder is not None else default_key_builder(base)
        self.keys = EffectKey(builder, frame)
        self.n = int(base.n_objects)
        self.uses_proprio = "proprioception" in builder.parts
        self.proprio_dim = (int(np.size(base.embodiment.proprioception()))
                            if self.uses_proprio else 0)  # fmt: skip
        self.key_config = {**(self.keys.to_dict() if self.objects is None
                              else self.objects.to_dict()),
                           "control": str(getattr(base, "control", "low"))}  # fmt: skip
        self.library = self._library()
        self.history_mechanism = self._history_mechanism()
        self.key_fn = (self.keys.history_key_fn() if self.objects is None
                       else self.objects.history_key_fn())  # fmt: skip
        self.hist = (cfg.history_buffer if cfg.history_buffer is not None
                     else History(cfg.history_window))  # fmt: skip
        self.rng = np.random.default_rng(cfg.seed)
        self.counted = _StepCounter(base)
        spec = base.metric_spec
        # the summed metric and the sub-goal test of one configuration, without re-validation
        self.cost_of = spec.cost_function(base.angle_weight, base.position_tolerance,
                                          base.angle_tolerance)  # fmt: skip
        self.errors_of = spec.error_function()
        self.masks = list(zip(*(m.tolist() for m in spec.aspect_masks())))
        # stored sequences clipped to the action space once (their actions are read-only;
        # a replaced actions array is noticed); weak keys: a sequence the library drops
        # leaves the cache too
        self.clipped: weakref.WeakKeyDictionary[Any, tuple[Any, NDArray[np.float32]]] = (
            weakref.WeakKeyDictionary())
        # each sub-goal's targets as a function of the imitator's poses, prepared once
        self.n_sub = len(base.subgoals)
        pairs = [base.subgoals.model_pair(k) for k in range(self.n_sub)]
        self.target_fns = [target_function(spec, *pair) for pair in pairs]
        self.key_fns = [self.keys.prepare(*pair) for pair in pairs]

    def _library(self) -> CorrespondenceLibrary:
        """The library to continue (checked against this run's keys) or a new one."""
        cfg = self.cfg
        if cfg.library is not None:
            n_keyed = 1 if self.objects is not None else self.n
            width = (int(self.layer.object_width) if self.layer is not None
                     else int(np.prod(getattr(self.base.action_space, "shape", (1,)))))  # fmt: skip
            _check_library(cfg.library, self.key_config,
                           self.keys.builder.key_dim(n_keyed, self.proprio_dim), width)
            return cfg.library
        return CorrespondenceLibrary(cfg.threshold, max_sequences=cfg.max_sequences,
                                     selection="best_recent", retention="best",
                                     key_config=self.key_config)  # fmt: skip

    def _history_mechanism(self) -> HistoryMechanism:
        """The given history mechanism, or one valued by the effect mismatch."""
        cfg = self.cfg
        if cfg.history_mechanism is not None:
            return cfg.history_mechanism
        return HistoryMechanism(
            max_length=self.max_steps if cfg.history_max_length is None
            else cfg.history_max_length,
            retention="best", keep=self.library.max_sequences,
            value_fn=self.keys.effect_value_fn(1 if self.objects is not None else self.n,
                                               self.proprio_dim),
            use_context=self.uses_proprio,
        )

    def config(self) -> dict[str, Any]:
        """The run's configuration, as :attr:`Record.config` holds it."""
        base, cfg = self.base, self.cfg
        return {
            "format": "alice-gym/alice-run", "version": 1,
            "scenario": getattr(base, "scenario_name", None),
            "platform": base.embodiment.name, "control": getattr(base, "control", "low"),
            "metrics": base.metric_spec.to_string(), "granularity": base.granularity,
            "generator": getattr(self.gen, "name", type(self.gen).__name__),
            "exposures": cfg.exposures, "history": bool(cfg.history), "seed": cfg.seed,
            "random_starts": bool(cfg.random_starts), "threshold": self.library.threshold,
            "effect_frame": self.effect_frame, "key_config": self.key_config,
            "key_mode": cfg.key_mode, "warm_radius": cfg.warm_radius,
            "selection": cfg.selection, "max_sequences": self.library.max_sequences,
            "max_steps_per_subgoal": self.max_steps, "history_window": cfg.history_window,
            "mine": cfg.mine, "history_max_length": self.history_mechanism.max_length,
        }  # fmt: skip

    def _evaluate(self, sit: Situation, actions: NDArray[np.floating[Any]],
                  stored: ActionSequence | None = None) -> tuple[float, bool]:
        """The summed metric and success of ``actions`` rolled out from the snapshot."""
        if stored is not None:
            cached = self.clipped.get(stored)
            if cached is None or cached[0] is not actions:
                cached = self.clipped[stored] = (actions, clip_sequence(self.base, actions))
            actions = cached[1][: self.max_steps]  # (a stored sequence may be longer)
        # (rollout_poses counts its steps in sit.env_steps, not through env.step)
        poses, fault = rollout_poses(self.base, sit, actions, restore=False,
                                     clipped=stored is not None)  # fmt: skip
        return (math.inf, False) if fault else self.cost_of(poses[-1], sit.targets)

    # ------------------------------------------------------------ an exposure

    def exposure(self, exposure: int) -> dict[str, Any]:
        """Run one exposure (episode) and return its row of the record."""
        t0 = time.perf_counter()
        counted = self.counted
        counted.count = counted.sim_steps = 0
        tally = _Tally()
        first_step = self.hist.total
        self._start(exposure)
        for k in range(self.n_sub):
            self._subgoal(k, exposure, tally)
        history_updates = self._mine(exposure, first_step)
        tally.env_steps += counted.count
        achieved = sum(tally.oks)
        values = tally.values
        return {
            "exposure": exposure,
            "library_size": len(self.library),
            "created": tally.created,
            "modified": tally.modified,
            "history_updates": int(history_updates),
            "hits": tally.hits,
            "mean_metric": _float(float(np.mean(values))),
            "final_metric": _float(values[-1]),
            "actions": tally.actions,
            "generator_calls": tally.gen_calls,
            "wall_time": time.perf_counter() - t0,
            "success": bool(achieved == self.n_sub and not tally.faulted),
            "subgoals_achieved": achieved,
            "env_steps": tally.env_steps,
            "sim_steps": tally.sim_steps + counted.sim_steps,
            "already_achieved": tally.already,
            "subgoal_metrics": [_float(v) for v in values],
            "subgoal_success": tally.oks,
            "needing_action": tally.needing,
            "served": tally.served,
            "served_adapted": tally.adapted,
            "search_env_steps": tally.search_env,
            "search_sim_steps": tally.search_sim,
            "library_sim_steps": tally.sim_steps + counted.sim_steps - tally.search_sim
            - tally.exec_sim,
        }

    def _start(self, exposure: int) -> None:
        """Reset the episode: the seed on the first exposure, a random start if asked."""
        base, seed = self.base, self.cfg.seed
        if self.cfg.random_starts:
            if exposure == 0:
                base.reset(seed=seed)
            base.reset(options={"imitator_start": base.sample_start()})
        else:
            base.reset(seed=seed if exposure == 0 else None)

    def _subgoal(self, k: int, exposure: int, tally: _Tally) -> None:
        """Sub-goal ``k``: its targets from the poses now, its key, the chosen sequence run."""
        base, emb = self.base, self.base.embodiment
        poses0 = emb.object_poses().copy()
        targets = self.target_fns[k](poses0)
        if tally.faulted:  # the episode ended: the rest score as if nothing moved
            tally.score(self.cost_of(poses0, targets)[0], False)
            return
        base.begin_subgoal(k, targets, poses0)
        value0, ok0 = self.cost_of(poses0, targets)
        if ok0:  # already achieved where it starts: nothing to do, nothing to learn
            tally.score(value0, True)
            tally.already += 1
            return
        tally.needing += 1
        snapshot = base.get_state()
        if self.objects is not None:
            self._object_subgoal(poses0, targets, snapshot, k, exposure, tally)
            return
        proprio = emb.proprioception().copy() if self.uses_proprio else None
        key = self.key_fns[k](poses0, proprio)
        sit = Situation(observation=base.observe(), snapshot=snapshot, subgoal=k,
                        targets=targets, rng=self.rng, max_steps=self.max_steps)  # fmt: skip
        choice = self._choose(key, sit, exposure, tally)
        end = self._execute(np.asarray(choice.actions), proprio, tally)
        value, ok = self.cost_of(end, targets)
        tally.score(value, bool(ok))
        if choice.stored is not None and math.isfinite(value):
            self.library.record_use(choice.entry, choice.stored, value, ok)
        tally.env_steps += sit.env_steps
        tally.sim_steps += sit.sim_steps

    def _choose(self, key: NDArray[np.float64], sit: Situation, exposure: int,
                tally: _Tally) -> _Choice:
        """The lookup: a miss creates an entry, a hit uses (and maybe modifies) one."""
        entry = self.library.lookup(key)
        if entry is None:
            return self._miss(key, sit, exposure, tally)
        return self._hit(entry, sit, exposure, tally)

    def _miss(self, key: NDArray[np.float64], sit: Situation, exposure: int,
              tally: _Tally) -> _Choice:
        """A miss: the mechanism's proposal (warmed by the nearest entry within
        ``warm_radius``, if any) becomes a new entry."""
        if self.cfg.warm_radius is not None:
            near, _ = self.library.nearest(key, self.cfg.warm_radius)
            if near is not None:
                warm = self.library.use(near, "best_recent").actions
                sit.warm_start = np.asarray(warm, dtype=np.float32)[: self.max_steps]
        chosen = self._propose(sit, tally)
        self.base.set_state(sit.snapshot)
        entry = self.library.create(key, chosen, source=self.gen.name, exposure=exposure)
        tally.created += 1
        return _Choice(entry, entry.sequences[0], chosen)

    def _hit(self, entry: Entry, sit: Situation, exposure: int, tally: _Tally) -> _Choice:
        """A hit: the best stored sequence from the snapshot (or the library's criterion's);
        when that is not a success, the mechanism is asked too (:meth:`_propose_better`)."""
        tally.hits += 1
        if self.cfg.selection == "metric":
            cands = list(entry.sequences)
        else:
            cands = [self.library.use(entry, self.cfg.selection, rng=self.rng)]
        scores = [self._evaluate(sit, c.actions, c) for c in cands]
        i_best = min(range(len(cands)), key=lambda j: (scores[j][0], j))
        choice = _Choice(entry, cands[i_best], cands[i_best].actions[: self.max_steps])
        best_score, best_ok = scores[i_best]
        if not best_ok:  # the entry may be improvable
            choice = self._propose_better(choice, best_score, sit, exposure, tally)
        else:
            tally.served += 1
        self.base.set_state(sit.snapshot)
        return choice

    def _propose_better(self, choice: _Choice, best_score: float, sit: Situation,
                        exposure: int, tally: _Tally) -> _Choice:
        """The proposal from the best stored sequence as a warm start; the entry is
        modified if the proposal scores better from the same snapshot."""
        sit.warm_start = np.asarray(choice.actions, dtype=np.float32)[: self.max_steps]
        proposal = self._propose(sit, tally)
        p_score, _ = self._evaluate(sit, proposal)
        entry = choice.entry
        if p_score < best_score and self.library.modify(entry, proposal, self.gen.name,
                                                        exposure=exposure):
            tally.modified += 1
            idx = entry.find(proposal)
            stored = None if idx is None else entry.sequences[idx]
            return _Choice(entry, stored, np.asarray(proposal))
        return choice

    def _propose(self, sit: Situation, tally: _Tally) -> NDArray[np.float32]:
        """The mechanism's proposal; its own search cost goes into the tally."""
        counted = self.counted
        before = (sit.env_steps, sit.sim_steps, counted.count, counted.sim_steps)
        proposal = self.gen.propose(cast(ImitationEnv, counted), sit)
        tally.gen_calls += 1
        tally.search_env += sit.env_steps - before[0] + counted.count - before[2]
        tally.search_sim += sit.sim_steps - before[1] + counted.sim_steps - before[3]
        return proposal

    def _execute(self, seq: NDArray[Any], proprio: NDArray[np.float64] | None,
                 tally: _Tally) -> NDArray[np.float64]:
        """Execute ``seq`` with ``env.step``, recording every step into the history in one
        block; the object poses at the end (the last valid ones after a fault)."""
        base, emb = self.base, self.base.embodiment
        traj = np.empty((len(seq) + 1, self.n, 3))
        traj[0] = emb.object_poses()
        contexts = np.empty((len(seq), self.proprio_dim)) if self.uses_proprio else None
        done = 0
        for a in seq:
            if contexts is not None:
                contexts[done] = proprio
            info = base.step(a)[4]
            sim = int(info.get("sim_steps", 1))
            tally.sim_steps += sim
            tally.exec_sim += sim
            traj[done + 1] = emb.object_poses()
            done += 1
            if "fault" in info:
                tally.faulted = True
                break
            if self.uses_proprio:
                proprio = emb.proprioception()
        good = done - int(tally.faulted)  # the steps that ended well
        if not np.isfinite(traj[1 : good + 1]).all():  # (the environment reports it first)
            finite = np.isfinite(traj[1 : good + 1]).all(axis=(1, 2))
            tally.faulted, good = True, int(np.argmin(finite))
        tally.env_steps += done
        tally.actions += done
        self.last_traj = traj[: good + 1]
        if good and self.cfg.history:  # (without the history mechanism nothing reads it)
            if self.objects is not None:
                self.objects.record(self.hist, self.layer, seq, traj, good)
            else:
                self.hist.extend(seq[:good], traj[: good + 1],
                                 None if contexts is None else contexts[:good])  # fmt: skip
        return traj[done].copy() if not tally.faulted else base.safe_poses()

    # ------------------------------------------------------ key mode "object"

    def _object_subgoal(self, poses0: NDArray[np.float64], targets: NDArray[np.float64],
                        snapshot: dict[str, Any], k: int, exposure: int, tally: _Tally) -> None:
        """Sub-goal ``k`` in key mode ``"object"``: :meth:`_object_plan`, its execution, and
        :meth:`_object_learn` (see :mod:`alice_gym.alice.objects`)."""
        sit = Situation(observation=self.base.observe(), snapshot=snapshot, subgoal=k,
                        targets=targets, rng=self.rng, max_steps=self.max_steps)  # fmt: skip
        plan = self._object_plan(poses0, targets, sit, tally)
        assert plan.actions is not None
        end = plan.end  # (the library's composition, executed already when it succeeded)
        if end is None:
            self.base.set_state(snapshot)
            end = self._execute(np.asarray(plan.actions), None, tally)
        value, ok = self.cost_of(end, targets)
        tally.score(value, bool(ok))
        tally.env_steps += sit.env_steps
        tally.sim_steps += sit.sim_steps
        if not tally.faulted:
            self._object_learn(plan, poses0, end, targets, exposure, tally)

    def _object_errors(self, poses: NDArray[np.float64], targets: NDArray[np.float64]
                       ) -> tuple[list[float], list[bool]]:
        """Per object: its metric value and whether it is within the tolerances."""
        pos, ang = self.errors_of(poses, targets)
        base = self.base
        w, p_tol, a_tol = base.angle_weight, base.position_tolerance, base.angle_tolerance
        values = [float(p + w * a) for p, a in zip(pos.tolist(), ang.tolist())]
        oks = [bool(p <= p_tol and a <= a_tol) for p, a in zip(pos.tolist(), ang.tolist())]
        return values, oks

    def _object_pick(self, entry: Entry, i: int, sit: Situation) -> Pick:
        """Object ``i``'s hit: the entry's best sequence applied to ``i`` alone from the
        snapshot (by ``i``'s own metric value), or the library criterion's choice."""
        if self.cfg.selection != "metric" or len(entry.sequences) == 1:
            criterion = "best_recent" if self.cfg.selection == "metric" else self.cfg.selection
            return Pick(entry, self.library.use(entry, criterion, rng=self.rng))
        best = Pick(entry, entry.sequences[0])
        for seq in entry.sequences:
            actions = self.layer.compose([(i, seq.actions)])[: self.max_steps]
            poses, fault = rollout_poses(self.base, sit, actions, restore=False)
            value = math.inf if fault else self._object_errors(poses[-1], sit.targets)[0][i]
            if value < best.value:
                best = Pick(entry, seq, value)
        return best

    def _object_plan(self, poses0: NDArray[np.float64], targets: NDArray[np.float64],
                     sit: Situation, tally: _Tally) -> ObjectPlan:
        """Look each object needing action up (:meth:`_object_parts`); the composition of the
        parts found is executed if it covers every such object and achieves the sub-goal from
        the snapshot (:meth:`_object_served`), else the mechanism is asked (warmed by those
        parts) and the better of its proposal and the composition runs."""
        assert self.objects is not None
        need = [i for i, ok in enumerate(self._object_errors(poses0, targets)[1]) if not ok]
        plan = ObjectPlan(need)
        parts = self._object_parts(plan, poses0, targets, sit, tally)
        hits, hit_value = self._object_served(plan, parts, poses0, sit, tally)
        if plan.actions is not None:
            tally.served += 1
            tally.adapted += bool(plan.adapted)
            return plan
        warm_actions = self.layer.compose([(i, parts[i]) for i in need if i in parts])
        warm_actions = warm_actions[: self.max_steps]
        sit.warm_start = warm_actions if len(warm_actions) else None
        proposal = self._propose(sit, tally)
        p_value = self._evaluate(sit, proposal)[0] if len(hits) else -math.inf
        if p_value <= hit_value:
            plan.actions, plan.generated = np.asarray(proposal, dtype=np.float32), True
        else:
            plan.actions = hits
        return plan

    def _object_parts(self, plan: ObjectPlan, poses0: NDArray[np.float64],
                      targets: NDArray[np.float64], sit: Situation, tally: _Tally
                      ) -> dict[int, Any]:  # fmt: skip
        """Per object needing action, the part the library offers: a hit's stored part, else
        (with ``adapt``) a part adapted from its neighbours, else (with ``warm_radius``) the
        nearest neighbour's part as a warm start only."""
        assert self.objects is not None
        keys = {i: self.objects.required(poses0[i], targets[i], self.masks[i]) for i in plan.need}
        parts: dict[int, Any] = {}
        radius = self.cfg.warm_radius
        for i in plan.need:
            entry = self.library.lookup(keys[i])
            if entry is not None:
                tally.hits += 1
                plan.picks[i] = self._object_pick(entry, i, sit)
                parts[i] = plan.picks[i].stored.actions
            if radius is not None and self.cfg.adapt:  # (a hit too: its key is only near)
                adaptation = adapted_part(self.library, keys[i], radius)
                if adaptation is not None and (entry is None or adaptation.jt is not None):
                    plan.adapted[i] = adaptation
                    parts[i] = adaptation.part
            elif radius is not None and entry is None:
                near, _ = self.library.nearest(keys[i], radius)
                if near is not None:
                    parts[i] = self.library.use(near, "best_recent").actions
        return parts

    def _object_try(self, actions: NDArray[np.float32], sit: Situation, tally: _Tally,
                    keep: bool) -> NDArray[np.float64] | None:
        """Execute ``actions`` from the snapshot for real (into the history and the tally) when
        the result may be kept (``keep``), else roll them out: the poses at the end, or None
        after a fault (rewound).  A try that falls short is undone by :meth:`_object_rewind`,
        so a composition that works costs one execution, not a rollout and an execution."""
        if not keep:
            poses, fault = rollout_poses(self.base, sit, actions, restore=False)
            return None if fault else poses[-1]
        mark = (tally.exec_sim, tally.actions)
        self.base.set_state(sit.snapshot)
        end = self._execute(np.asarray(actions), None, tally)
        if tally.faulted:
            tally.faulted = False
            self._object_rewind(sit, tally, mark)
            return None
        return end

    def _object_rewind(self, sit: Situation, tally: _Tally, mark: tuple[int, int]) -> None:
        """Undo a try that falls short: the world back to the snapshot.  Its low-level steps
        (since ``mark``, the tally's ``(exec_sim, actions)`` before it) count as the library's
        verification, and its actions not as the imitation's; they stay in ``env_steps``
        (performed, like rollouts) and in the history (what those commands did is
        experience)."""
        self.base.set_state(sit.snapshot)
        tally.exec_sim, tally.actions = mark

    def _object_served(self, plan: ObjectPlan, parts: dict[int, Any],
                       poses0: NDArray[np.float64], sit: Situation, tally: _Tally
                       ) -> tuple[NDArray[np.float32], float]:  # fmt: skip
        """The composition of the hits and adapted parts, tried (:meth:`_object_try`), and its
        best value; ``plan.actions`` and ``plan.end`` are set when it covers every object
        needing action and achieves the sub-goal, after up to :data:`ADAPT_CORRECTIONS`
        corrections of the adapted parts (each one more try)."""
        assert self.objects is not None
        own = [i for i in plan.need if i in plan.picks or i in plan.adapted]  # (no warm-only)
        covered = len(own) == len(plan.need)
        hits = self.layer.compose([(i, parts[i]) for i in own])[: self.max_steps]
        best = (hits, math.inf)
        for attempt in range(ADAPT_CORRECTIONS + 1):
            if not len(hits):
                break
            mark = (tally.exec_sim, tally.actions)
            end = self._object_try(hits, sit, tally, keep=covered)
            if end is None:
                break
            value, ok = self.cost_of(end, sit.targets)
            if value < best[1]:
                best = (hits, value)
            if ok and covered:
                plan.actions, plan.end = hits, end
                return best
            if not covered:  # the mechanism is asked anyway: no corrections
                break
            self._object_rewind(sit, tally, mark)
            fixed = False
            for i, adaptation in plan.adapted.items():
                step = adaptation.corrected(self.objects.key(poses0[i], end[i]))
                if step is not None and attempt < ADAPT_CORRECTIONS:
                    adaptation.part = parts[i] = step
                    fixed = True
            if not fixed:
                break
            hits = self.layer.compose([(i, parts[i]) for i in own])[: self.max_steps]
        return best

    def _object_learn(self, plan: ObjectPlan, poses0: NDArray[np.float64],
                      end: NDArray[np.float64], targets: NDArray[np.float64], exposure: int,
                      tally: _Tally) -> None:
        """The library after the sub-goal: each hit's outcome recorded; from a proposal, each
        needing object's part stored under the effect it had (a new entry, or a sequence
        added to the entry of that effect)."""
        assert self.objects is not None and plan.actions is not None
        values, oks = self._object_errors(end, targets)
        learn = plan.need if plan.generated else list(plan.adapted)
        if not plan.generated:
            for i, pick in plan.picks.items():
                if i not in plan.adapted:  # (an adapted part is not the stored one)
                    self.library.record_use(pick.entry, pick.stored, values[i], oks[i])
        source = self.gen.name if plan.generated else "adapted"
        parts = self.layer.split(plan.actions)
        for i in learn:
            rows = parts[i][1]
            if not len(rows):
                continue
            key = self.objects.key(poses0[i], end[i])
            entry = self.library.lookup(key)
            if entry is None:
                self.library.create(key, rows, source=source, exposure=exposure)
                tally.created += 1
            elif self.library.modify(entry, rows, source, exposure=exposure):
                tally.modified += 1

    def _mine(self, exposure: int, first_step: int) -> int:
        """The update from history: subsequences whose effect matches an entry's key."""
        if not (self.cfg.history and len(self.hist) > 0):
            return 0
        since = None if self.cfg.mine == "all" else first_step
        return int(self.history_mechanism.mine(self.hist, self.library, self.key_fn,
                                               exposure=exposure, since=since))


def check_run(env: ImitationEnv | gym.Env[Any, Any] | str, generator: GeneratingMechanism | str,
              *, config: LoopConfig | None = None, **options: Any) -> None:
    """Raise what :func:`run` with these arguments would raise before its first exposure
    (a bad setting, a library that does not fit), without running anything."""
    _check_options(options)
    _Loop(_resolve_env(env), _resolve_generator(generator), _loop_config(config, options))


def run(
    env: ImitationEnv | gym.Env[Any, Any] | str,
    generator: GeneratingMechanism | str,
    exposures: int = _FROM_CONFIG,
    history: bool = _FROM_CONFIG,
    *,
    config: LoopConfig | None = None,
    checkpoint: Any = None,
    **options: Any,
) -> Record:
    """Expose the imitator to the demonstration ``exposures`` times (the ALICE loop).

    Args:
        env: a :class:`~alice_gym.bodies.env.JabberwockyEnv` (wrappers are looked
            through; any :class:`~alice_gym.alice.protocol.ImitationEnv`) or a
            registered id such as ``"Jabberwocky-Robots-v0"``.
        generator: a :class:`GeneratingMechanism` or a registered name
            (:func:`alice_gym.alice.generators.get`).
        exposures: how many exposures (episodes); default 10 (or ``config``'s).
        history: run the history mechanism after each exposure; default True
            (or ``config``'s).
        config: the loop's settings (:class:`LoopConfig`; default: its defaults).
        **options: any field of :class:`LoopConfig` (``seed``, ``random_starts``,
            ``threshold``, ``key_builder``, ``effect_frame``, ``library``,
            ``history_mechanism``, ``history_window``, ``history_max_length``,
            ``mine``, ``selection``, ``max_sequences``, ``max_steps_per_subgoal``,
            ``progress``), replacing ``config``'s.
        checkpoint: a :class:`~alice_gym.alice.checkpoint.RunCheckpoint`: the run
            continues from it if it holds a saved state (the same configuration
            is the caller's to ensure) and saves into it as it goes.

    Returns:
        The :class:`Record` (rows, the final library and the configuration).

    Raises:
        TypeError: an option that is not a field of :class:`LoopConfig`.
        ConfigurationError: a bad environment, mechanism or setting (naming it).
    """
    given = dict(options)
    for name, value in (("exposures", exposures), ("history", history)):
        if value is not _FROM_CONFIG:
            given[name] = value
    _check_options(given)
    base = _resolve_env(env)
    cfg = _loop_config(config, given)
    loop = _Loop(base, _resolve_generator(generator), cfg)
    record = Record(library=loop.library, config=loop.config(), history=loop.hist)
    start = 0 if checkpoint is None else checkpoint.restore(loop, record)
    bar = None
    if cfg.progress:
        bar = tqdm(total=cfg.exposures, initial=min(start, cfg.exposures),
                   desc=f"ALICE {record.config['generator']}", unit="exposure")  # fmt: skip
    for exposure in range(start, cfg.exposures):
        row = loop.exposure(exposure)
        record.rows.append(row)
        if checkpoint is not None:
            checkpoint.after_exposure(loop, record, cfg.exposures)
        if bar is not None:
            bar.set_postfix(library=len(loop.library), metric=f"{row['mean_metric']:.4f}")
            bar.update(1)
    if bar is not None:
        bar.close()
    return record
