"""Checkpoints of long ALICE runs: progress kept as it is made, and a resume that ends alike.

A :class:`RunCheckpoint` is a folder (``DIR/checkpoint`` of ``alice-gym alice run``)
holding, after every ``every`` exposures:

* ``state.json``: the rows recorded so far, the loop's random generator state, the
  environment's ``np_random`` state and the names of the two files below;
* ``library-NNNNNN.json``: the correspondence library (its own format);
* ``history-NNNNNN.npz``: the history (:meth:`~alice_gym.alice.history.History.to_arrays`).

Each file is written atomically, the library and history first and ``state.json``
last, so the folder always describes one complete exposure boundary; a file no
longer named by ``state.json`` is removed after it.  :meth:`RunCheckpoint.restore`
puts a fresh loop back at that boundary, so that the exposures after it give the
same rows and library as an uninterrupted run with the same seed (the wall times
aside): every random draw of the loop, of its mechanisms (through
``situation.rng``) and of the environment's resets comes from the two generators
restored.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from alice_gym.alice.history import History
from alice_gym.alice.library import CorrespondenceLibrary
from alice_gym.alice.stream import Carry
from alice_gym.core.errors import InputError
from alice_gym.core.io import atomic_write, atomic_write_text
from alice_gym.core.validate import positive_int

__all__ = ["RunCheckpoint", "StreamCheckpoint", "StreamState", "CHECKPOINT_FORMAT",
           "STREAM_CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = "alice-gym/alice-checkpoint"
STREAM_CHECKPOINT_FORMAT = "alice-gym/alice-stream-checkpoint"
_VERSION = 1
#: The largest ``state.json`` read (rows of at most 100000 exposures).
_MAX_STATE_BYTES = 1 << 30


def _finite_or_none(value: Any) -> Any:
    """Rows as JSON: non-finite floats become ``null`` (read back as NaN)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [_finite_or_none(v) for v in value]
    return value


def _nan_for_none(row: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in row.items():
        if v is None:
            v = float("nan")
        elif isinstance(v, list):
            v = [float("nan") if x is None else x for x in v]
        out[k] = v
    return out


def _save_history(path: Path, history: History) -> None:
    """Write a history's arrays (:meth:`History.to_arrays`) to an npz file atomically."""
    arrays = history.to_arrays()
    atomic_write(path, lambda f: np.savez(f, **arrays))  # type: ignore[arg-type]


def _load_history(path: Path) -> History:
    """The history :func:`_save_history` wrote (nothing unpickled)."""
    with np.load(path, allow_pickle=False) as npz:
        return History.from_arrays({k: npz[k] for k in npz.files})


def _remove_stale(folder: Path, keep: set[str]) -> None:
    """Remove the files of earlier checkpoints: every file but ``keep`` (and hidden ones)."""
    for old in folder.iterdir():
        if old.name not in keep and not old.name.startswith("."):
            old.unlink(missing_ok=True)


def _read_state(path: Path, fmt: str) -> dict[str, Any]:
    """A checkpoint's ``state.json``, checked for its format and version."""
    try:
        if path.stat().st_size > _MAX_STATE_BYTES:
            raise InputError("checkpoint state larger than 1 GiB", path=path)
        state = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"unreadable checkpoint ({exc}); run without --resume",
                         path=path) from None
    if not isinstance(state, dict) or state.get("format") != fmt or \
            state.get("version") != _VERSION:
        raise InputError(f"not a checkpoint of this version ({fmt} {_VERSION})", path=path)
    return state


class RunCheckpoint:
    """The checkpoint folder of one ALICE run (see the module docstring).

    Args:
        folder: the folder (created on the first save).
        every: save after every ``every`` exposures (and after the last).
        on_save: called with the record after every exposure, after the save when one is
            due (e.g. to rewrite ``record.csv``; a resume takes its rows from
            ``state.json``, so rows written after the last save are made again).
    """

    def __init__(self, folder: str | Path, every: int = 1, on_save: Any = None) -> None:
        self.folder = Path(folder)
        self.every = positive_int(every, "checkpoint_every")
        self.on_save = on_save

    @property
    def state_path(self) -> Path:
        """``folder/state.json``."""
        return self.folder / "state.json"

    def exists(self) -> bool:
        """Whether a checkpoint has been saved here."""
        return self.state_path.is_file()

    def due(self, done: int, total: int) -> bool:
        """Whether to save after ``done`` of ``total`` exposures."""
        return done % self.every == 0 or done == total

    def after_exposure(self, loop: Any, record: Any, total: int) -> None:
        """After each exposure: :meth:`save` when due, then ``on_save``."""
        if self.due(len(record.rows), total):
            self.save(loop, record)
        if self.on_save is not None:
            self.on_save(record)

    def save(self, loop: Any, record: Any) -> None:
        """Save the loop's state after the exposures in ``record.rows``."""
        self.folder.mkdir(parents=True, exist_ok=True)
        done = len(record.rows)
        lib_name, hist_name = f"library-{done:06d}.json", f"history-{done:06d}.npz"
        loop.library.save(self.folder / lib_name)
        _save_history(self.folder / hist_name, loop.hist)
        rows = [{k: _finite_or_none(v) for k, v in row.items()} for row in record.rows]
        state = {"format": CHECKPOINT_FORMAT, "version": _VERSION, "exposures_done": done,
                 "library": lib_name, "history": hist_name, "rows": rows,
                 "rng": loop.rng.bit_generator.state,
                 "env_rng": loop.base.np_random.bit_generator.state}  # fmt: skip
        atomic_write_text(self.state_path, json.dumps(state, allow_nan=False) + "\n")
        _remove_stale(self.folder, {lib_name, hist_name, "state.json"})

    def restore(self, loop: Any, record: Any) -> int:
        """Put ``loop`` (fresh, same configuration) and ``record`` back at the saved
        boundary; returns the next exposure's index (0 if nothing was saved)."""
        if not self.exists():
            return 0
        state = _read_state(self.state_path, CHECKPOINT_FORMAT)
        try:
            library = CorrespondenceLibrary.load(self.folder / state["library"])
            history = _load_history(self.folder / state["history"])
            rows = [_nan_for_none(r) for r in state["rows"]]
            loop.rng.bit_generator.state = state["rng"]
            loop.base.np_random.bit_generator.state = state["env_rng"]
        except (KeyError, TypeError, ValueError, OSError) as exc:
            raise InputError(f"inconsistent checkpoint ({type(exc).__name__}: {exc!s:.120}); "
                             "run without --resume", path=self.state_path) from None
        loop.library = record.library = library
        loop.hist = record.history = history
        record.rows[:] = rows
        return len(rows)


@dataclass
class StreamState:
    """A stream's saved progress (:meth:`StreamCheckpoint.restore`).

    Attributes:
        rows: every row made so far, of every condition.
        finished: the libraries of the carried conditions that are done.
        condition: the condition in progress (None: none).
        carry: where it stands: the next demonstration's index, its library and history.
    """

    rows: list[dict[str, Any]]
    finished: dict[str, CorrespondenceLibrary]
    condition: str | None
    carry: Carry


class StreamCheckpoint:
    """The checkpoint folder of one stream (``DIR/checkpoint`` of ``alice-gym alice stream``).

    After every demonstration: ``state.json`` (the rows so far, the condition in progress
    and its next demonstration), that condition's library and history, and the libraries
    of the carried conditions already done; written as :class:`RunCheckpoint` writes
    (files first, ``state.json`` last, stale files removed after).

    Args:
        folder: the folder (created on the first save).
        on_save: called with the stream's record after each save (e.g. to rewrite
            ``stream.csv`` with exactly the saved rows).
    """

    def __init__(self, folder: str | Path, on_save: Any = None) -> None:
        self.folder = Path(folder)
        self.on_save = on_save

    @property
    def state_path(self) -> Path:
        """``folder/state.json``."""
        return self.folder / "state.json"

    def save(self, record: Any, condition: str, carry: Carry) -> None:
        """Save the stream after a demonstration of ``condition``."""
        self.folder.mkdir(parents=True, exist_ok=True)
        keep = {"state.json"}
        current: dict[str, Any] = {"condition": condition, "next": carry.start}
        if carry.library is not None:
            current["library"] = f"library-{condition}-{carry.start:06d}.json"
            carry.library.save(self.folder / current["library"])
            keep.add(current["library"])
        if carry.history is not None:
            current["history"] = f"history-{condition}-{carry.start:06d}.npz"
            _save_history(self.folder / current["history"], carry.history)
            keep.add(current["history"])
        finished = {}
        for done, library in record.libraries.items():
            finished[done] = f"library-{done}-final.json"
            if not (self.folder / finished[done]).exists():
                library.save(self.folder / finished[done])
            keep.add(finished[done])
        rows = [{k: _finite_or_none(v) for k, v in row.items()} for row in record.rows]
        state = {"format": STREAM_CHECKPOINT_FORMAT, "version": _VERSION, "rows": rows,
                 "current": current, "finished": finished}
        atomic_write_text(self.state_path, json.dumps(state, allow_nan=False) + "\n")
        _remove_stale(self.folder, keep)
        if self.on_save is not None:
            self.on_save(record)

    def restore(self) -> StreamState | None:
        """The saved progress, or None if nothing was saved."""
        if not self.state_path.is_file():
            return None
        state = _read_state(self.state_path, STREAM_CHECKPOINT_FORMAT)
        try:
            rows = [_nan_for_none(r) for r in state["rows"]]
            finished = {c: CorrespondenceLibrary.load(self.folder / name)
                        for c, name in state["finished"].items()}  # fmt: skip
            cur = state["current"]
            carry = Carry(start=int(cur["next"]))
            if "library" in cur:
                carry.library = CorrespondenceLibrary.load(self.folder / cur["library"])
            if "history" in cur:
                carry.history = _load_history(self.folder / cur["history"])
        except (KeyError, TypeError, ValueError, OSError) as exc:
            raise InputError(f"inconsistent checkpoint ({type(exc).__name__}: {exc!s:.120}); "
                             "run without --resume", path=self.state_path) from None
        return StreamState(rows, finished, cur["condition"], carry)
