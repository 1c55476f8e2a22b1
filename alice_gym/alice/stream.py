"""A stream of demonstrations: one library carried over many tasks (report section 5).

The report's library grows as the imitator meets demonstrations, so that later
imitations are cheaper.  :func:`run_stream` exposes one body to a sequence of
demonstrations (scenario specs, :func:`parse_scenarios`), each for a few
exposures of the ALICE loop (:func:`alice_gym.alice.loop.run`), and carries the
library and the history from one demonstration to the next.  Its *condition*
says what carries:

==========================  =====================================================
condition                   library / history at each demonstration's start
==========================  =====================================================
``carried``                 the stream's library and history so far
``fresh``                   an empty library and history (the control)
``carried-no-history``      the stream's library; no history mechanism
``fresh-no-history``        an empty library; no history mechanism
==========================  =====================================================

Between demonstrations a carried library merges its near-duplicate entries
(:meth:`~alice_gym.alice.library.CorrespondenceLibrary.merge_duplicates`) and,
with ``max_entries``, evicts the least useful ones
(:meth:`~alice_gym.alice.library.CorrespondenceLibrary.evict`).

Each demonstration gives one row (:data:`STREAM_COLUMNS`): the share of its
sub-goals needing action that the library served on the first exposure, the
mechanism's calls and its own search cost (rollout steps and low-level steps)
over the demonstration's exposures, success on the first and the last exposure,
and the library's size.  :func:`plot_stream` draws the cost, the share and the
size against the demonstration's index, one line per condition.
"""

from __future__ import annotations

import csv
import io
import itertools
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from os import PathLike
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from alice_gym.alice.history import History
from alice_gym.alice.library import CorrespondenceLibrary
from alice_gym.alice.loop import LoopConfig, default_key_builder, run
from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.io import atomic_write_text
from alice_gym.core.scenarios import family_info, parse_spec, spec_string
from alice_gym.core.viz import save_figure

__all__ = ["CONDITIONS", "STREAM_COLUMNS", "StreamRecord", "StreamConfig", "parse_scenarios", "run_stream",
           "plot_stream", "shuffled"]  # fmt: skip

#: The conditions of a stream (see the module docstring).
CONDITIONS = ("carried", "fresh", "carried-no-history", "fresh-no-history")
#: The columns of ``stream.csv``, in order.
STREAM_COLUMNS = (
    "condition", "index", "scenario", "seed", "exposures", "needing_first", "hits_first",
    "served_first", "served_adapted_first", "served_share_first", "generator_calls",
    "search_env_steps", "search_sim_steps", "library_sim_steps", "history_updates",
    "success_first", "success_last", "library_size", "entries_added", "merged", "evicted",
    "wall_time",
)  # fmt: skip
#: The most demonstrations one stream may hold (a range expands to this many at most).
MAX_STREAM = 10_000
_RANGE = re.compile(r"^\s*(\d+)\s*\.\.\s*(\d+)\s*$")


def _expand(family: str, fields: list[str]) -> list[str]:
    """The specs of one family's fields, each ``a..b`` range expanded (every combination)."""
    choices: list[list[str]] = []
    for text in fields:
        key, eq, value = text.partition("=")
        m = _RANGE.match(value) if eq else None
        if m is None:
            choices.append([text.strip()])
            continue
        lo, hi = int(m.group(1)), int(m.group(2))
        if hi < lo or hi - lo >= MAX_STREAM:
            raise ConfigurationError(f"range {value.strip()!r} of {family!r}: expected a..b with "
                                     f"a <= b and at most {MAX_STREAM} values",
                                     argument="--scenarios")  # fmt: skip
        choices.append([f"{key.strip()}={v}" for v in range(lo, hi + 1)])
    specs = []
    for combo in itertools.product(*choices):
        text = family + (":" + ",".join(combo) if combo else "")
        name, params = parse_spec(text)
        specs.append(spec_string(name, params))
    return specs


def parse_scenarios(text: str) -> list[str]:
    """The scenario specs of a stream, in order: ``'move-one:seed=1..10,rotate-all:seed=1..3'``.

    Comma-separated; a field with ``:`` (or without ``=``) starts the next family, a
    ``key=value`` field belongs to the family before it (``line-up:seed=3,n_objects=4``
    is one spec); ``a..b`` (integers) expands to every value.  Each spec is checked by
    :func:`alice_gym.core.scenarios.parse_spec`.

    Raises:
        ConfigurationError: an empty stream, an unknown family or parameter, a bad
            range, or more than :data:`MAX_STREAM` demonstrations (``--scenarios``).
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigurationError("must name at least one scenario", argument="--scenarios")
    groups: list[tuple[str, list[str]]] = []
    for token in text.split(","):
        name, sep, rest = token.partition(":")
        if sep or "=" not in token:
            groups.append((name.strip(), [rest] if sep and rest.strip() else []))
        elif groups:
            groups[-1][1].append(token)
        else:
            raise ConfigurationError(f"{token.strip()!r:.40} comes before any scenario name",
                                     argument="--scenarios")  # fmt: skip
    specs: list[str] = []
    for family, fields in groups:
        try:
            family_info(family)
            specs += _expand(family, fields)
        except ConfigurationError:
            raise
        except Exception as exc:  # an InputError of the scenario layer
            raise ConfigurationError(f"{family!r}: {exc}", argument="--scenarios") from exc
        if len(specs) > MAX_STREAM:
            raise ConfigurationError(f"holds more than {MAX_STREAM} demonstrations",
                                     argument="--scenarios")  # fmt: skip
    return specs


def shuffled(specs: Sequence[str], seed: int | None) -> list[str]:
    """``specs`` in a random order drawn from ``seed`` (None: as given)."""
    out = list(specs)
    if seed is not None:
        order = np.random.default_rng(seed).permutation(len(out))
        out = [out[i] for i in order]
    return out


@dataclass
class StreamRecord:
    """What :func:`run_stream` returns: one row per demonstration and condition, and each
    carried condition's library at the end."""

    rows: list[dict[str, Any]] = field(default_factory=list)
    libraries: dict[str, CorrespondenceLibrary] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)

    def to_csv_text(self) -> str:
        """The rows as CSV text (floats with ``repr`` precision, booleans as 0/1)."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(STREAM_COLUMNS)
        for row in self.rows:
            writer.writerow([str(int(v)) if isinstance(v, bool) else repr(v)
                             if isinstance(v, float) else str(v)
                             for v in (row[c] for c in STREAM_COLUMNS)])  # fmt: skip
        return buf.getvalue()

    def to_csv(self, path: str | PathLike[str]) -> None:
        """Write :meth:`to_csv_text` atomically."""
        atomic_write_text(path, self.to_csv_text())


EnvFactory = Callable[[str], Any]


@dataclass(frozen=True)
class StreamConfig:
    """How :func:`run_stream` runs: the loop's settings plus what carries between tasks.

    Attributes:
        loop: the ALICE loop's settings for each demonstration (its ``seed`` is the
            first demonstration's; demonstration ``j`` uses ``seed + j``; its
            ``history`` is overridden by the condition).
        conditions: which of :data:`CONDITIONS` to run, in order.
        max_entries: cap a carried library at this many entries (None: no cap).
        merge_radius: merge carried entries nearer than this (None: half the
            threshold; 0 merges only equal keys).
    """

    loop: LoopConfig = field(default_factory=LoopConfig)
    conditions: tuple[str, ...] = ("carried",)
    max_entries: int | None = None
    merge_radius: float | None = None

    def __post_init__(self) -> None:
        if not self.conditions:
            raise ConfigurationError("must name at least one condition", argument="conditions")
        for c in self.conditions:
            if c not in CONDITIONS:
                raise ConfigurationError(f"unknown condition {c!r}; expected "
                                         f"{choices_text(CONDITIONS)}", argument="conditions")


def _row(condition: str, index: int, spec: str, cfg: LoopConfig, rows: list[dict[str, Any]],
         library: CorrespondenceLibrary, added: int) -> dict[str, Any]:
    """One demonstration's row of ``stream.csv`` from its loop record's rows."""
    first = rows[0]
    need = int(first["needing_action"])
    return {
        "condition": condition, "index": index, "scenario": spec, "seed": cfg.seed,
        "exposures": len(rows), "needing_first": need, "hits_first": int(first["hits"]),
        "served_first": int(first["served"]),
        "served_adapted_first": int(first["served_adapted"]),
        "served_share_first": float(first["served"] / need) if need else float("nan"),
        "generator_calls": sum(int(r["generator_calls"]) for r in rows),
        "search_env_steps": sum(int(r["search_env_steps"]) for r in rows),
        "search_sim_steps": sum(int(r["search_sim_steps"]) for r in rows),
        "library_sim_steps": sum(int(r["library_sim_steps"]) for r in rows),
        "history_updates": sum(int(r["history_updates"]) for r in rows),
        "success_first": bool(first["success"]), "success_last": bool(rows[-1]["success"]),
        "library_size": len(library), "entries_added": added, "merged": 0, "evicted": 0,
        "wall_time": sum(float(r["wall_time"]) for r in rows),
    }  # fmt: skip


Progress = Callable[[dict[str, Any]], None] | None


@dataclass
class Carry:
    """What a condition carries from one demonstration to the next, and where it stands:
    the next demonstration's index, the library and the history (None when fresh)."""

    start: int = 0
    library: CorrespondenceLibrary | None = None
    history: History | None = None


def _scene_builder(specs: Sequence[str], make: EnvFactory, cfg: StreamConfig) -> Any:
    """The key builder of the whole stream: the configured one, else (whole-scene keys) the
    first demonstration's default, so that one key config holds throughout."""
    if cfg.loop.key_builder is not None or cfg.loop.key_mode != "scene":
        return cfg.loop.key_builder
    env = make(specs[0])
    try:
        return default_key_builder(env)
    finally:
        env.close()


def _check_one_count(specs: Sequence[str], make: EnvFactory) -> None:
    """Whole-scene keys hold every object's effect: the stream must keep one object count."""
    counts: dict[int, str] = {}
    for spec in specs:
        env = make(spec)
        try:
            counts.setdefault(int(env.n_objects), spec)
        finally:
            env.close()
    if len(counts) > 1:
        shown = ", ".join(f"{n} in {spec!r}" for n, spec in sorted(counts.items()))
        raise ConfigurationError(f"whole-scene keys need one object count over the stream, got "
                                 f"{shown}; use key mode 'object'", argument="key_mode")


def _condition(specs: Sequence[str], condition: str, make: EnvFactory, generator: Any,
               cfg: StreamConfig, carry: Carry, after: Callable[..., None]
               ) -> CorrespondenceLibrary | None:  # fmt: skip
    """Run the stream under one condition from ``carry.start``, calling ``after(row, carry)``
    after each demonstration; the carried library at the end."""
    carried = condition.startswith("carried")
    history = not condition.endswith("no-history")
    key_builder = _scene_builder(specs, make, cfg)
    for index in range(carry.start, len(specs)):
        spec = specs[index]
        env = make(spec)
        try:
            loop_cfg = replace(cfg.loop, seed=cfg.loop.seed + index, history=history,
                               library=carry.library if carried else None,
                               key_builder=key_builder, progress=False,
                               history_buffer=carry.history if carried else None)  # fmt: skip
            before = 0 if carry.library is None or not carried else len(carry.library)
            record = run(env, generator, config=loop_cfg)
        finally:
            env.close()
        assert record.library is not None
        row = _row(condition, index, spec, loop_cfg, record.rows, record.library,
                   len(record.library) - before)
        if carried:
            carry.library, carry.history = record.library, record.history
            row["merged"] = carry.library.merge_duplicates(cfg.merge_radius)
            if cfg.max_entries is not None:
                row["evicted"] = carry.library.evict(cfg.max_entries)
            row["library_size"] = len(carry.library)
        carry.start = index + 1
        after(row, carry)
    return carry.library if carried else None


def run_stream(specs: Sequence[str], make: EnvFactory, generator: Any,
               config: StreamConfig | None = None, *,
               progress: Progress = None, checkpoint: Any = None) -> StreamRecord:
    """Run the stream ``specs`` (in this order) under each of ``config.conditions``.

    Args:
        specs: scenario specs (:func:`parse_scenarios`, :func:`shuffled`).
        make: ``make(spec) -> env``: the environment of one demonstration (a
            :class:`~alice_gym.bodies.env.JabberwockyEnv`; closed after it).
        generator: the generating mechanism (an instance or registered name).
        config: the settings (:class:`StreamConfig`).
        progress: called with each row as it is made.
        checkpoint: a :class:`~alice_gym.alice.checkpoint.StreamCheckpoint`: the stream
            continues from its saved state, if any, and saves after every
            demonstration (each demonstration's loop is seeded by its index, so the
            rows after a resume are those of an uninterrupted stream).

    Returns:
        The :class:`StreamRecord`.
    """
    cfg = config or StreamConfig()
    if not specs:
        raise ConfigurationError("must hold at least one scenario", argument="specs")
    record = StreamRecord(config={"format": "alice-gym/alice-stream", "version": 1,
                                  "scenarios": list(specs), "conditions": list(cfg.conditions),
                                  "max_entries": cfg.max_entries,
                                  "merge_radius": cfg.merge_radius})  # fmt: skip
    if cfg.loop.key_mode == "scene":
        _check_one_count(specs, make)
    saved = checkpoint.restore() if checkpoint is not None else None
    if saved is not None:
        record.rows, record.libraries = saved.rows, saved.finished
    for condition in cfg.conditions:
        if sum(r["condition"] == condition for r in record.rows) == len(specs):
            if saved is not None and saved.condition == condition and \
                    saved.carry.library is not None:
                record.libraries.setdefault(condition, saved.carry.library)
            continue  # done before the resume
        carry = saved.carry if saved is not None and saved.condition == condition else Carry()
        t0 = time.perf_counter()

        def after(row: dict[str, Any], carry: Carry, condition: str = condition) -> None:
            record.rows.append(row)
            if checkpoint is not None:
                checkpoint.save(record, condition, carry)
            if progress is not None:
                progress(row)

        lib = _condition(specs, condition, make, generator, cfg, carry, after)
        if lib is not None:
            record.libraries[condition] = lib
        record.config.setdefault("wall_time", {})[condition] = time.perf_counter() - t0
    return record


def plot_stream(rows: Sequence[dict[str, Any]], out: str | PathLike[str], title: str = "") -> None:
    """``growth.png``: per demonstration index, the mechanism's search cost (low-level
    steps, log scale), the share served on the first exposure, and the library's size;
    one line per condition."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    conditions = [c for c in CONDITIONS if any(r["condition"] == c for r in rows)]
    for c in conditions:
        mine = [r for r in rows if r["condition"] == c]
        x = [r["index"] for r in mine]
        cost = [max(1, r["search_sim_steps"]) for r in mine]
        # carried blue, fresh orange; without history dashed (they often coincide)
        style = {"color": "C0" if c.startswith("carried") else "C1", "label": c,
                 "linestyle": "--" if c.endswith("no-history") else "-",
                 "marker": "x" if c.endswith("no-history") else "o", "markersize": 4}
        axes[0].plot(x, cost, **style)
        axes[1].plot(x, [r["served_share_first"] for r in mine], **style)
        axes[2].plot(x, [r["library_size"] for r in mine], **style)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("search sim steps (mechanism; 0 shown as 1)")
    axes[1].set_ylabel("served on the first exposure")
    axes[1].set_ylim(-0.05, 1.05)
    axes[2].set_ylabel("library entries")
    for ax in axes:
        ax.set_xlabel("demonstration")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, out)
    plt.close(fig)
