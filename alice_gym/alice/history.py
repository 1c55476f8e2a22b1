"""The history mechanism of the ALICE framework (report section 5.4).

The imitator's *history* is the list of actions it performed, together with
their resulting states and effects.  The *history mechanism* searches it for
action subsequences whose resulting effect matches the key of an existing
library entry and adds them to that entry, so that the library can improve
beyond what the generating mechanism finds.

:class:`History` is a bounded window (a ring buffer of preallocated numpy
arrays): once ``window`` steps are stored, each new step forgets the oldest,
so memory does not grow.  Steps are *continuous* when a step starts where the
previous one ended; subsequences never span a discontinuity (e.g. a reset
between exposures).

:class:`HistoryMechanism` mines the window vectorised: for a chunk of end
steps ``e`` it forms every start ``s`` with ``min_length <= e - s <=
max_length``, computes all the effect keys ``key_fn(poses[s], poses[e])`` in one
call, and looks them up in the library's KD-tree in one batch
(:meth:`CorrespondenceLibrary.nearest_ids`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from alice_gym.alice.library import RETENTION_RULES, CorrespondenceLibrary
from alice_gym.core.angles import angle_diff
from alice_gym.core.errors import ConfigurationError, choices_text
from alice_gym.core.validate import positive_int

__all__ = ["History", "HistoryMechanism", "HistoryMatches"]

ValueFn = Callable[[NDArray[np.floating[Any]], NDArray[np.float64], NDArray[np.float64]], float]


class History:
    """A bounded window of the imitator's performed actions and their results.

    Args:
        window: the most steps kept; older steps are forgotten.
        continuity_atol: a step is continuous with the previous one if its
            ``state_before`` differs from the previous ``state_after`` by at most
            this much in every coordinate (angles compared modulo 2 pi).
    """

    def __init__(self, window: int = 10000, *, continuity_atol: float = 1e-9) -> None:
        self.window = positive_int(window, "window")
        atol = float(continuity_atol)
        if not math.isfinite(atol) or atol < 0:
            raise ConfigurationError(
                f"must be finite and >= 0, got {continuity_atol!r}", argument="continuity_atol"
            )
        self.continuity_atol = atol
        self._alloc: dict[str, NDArray[Any]] | None = None
        self._head = 0  # ring index of the oldest step
        self._len = 0
        self._total = 0
        self._last_after: NDArray[np.float64] | None = None

    # ------------------------------------------------------------- recording

    def append(
        self,
        action: ArrayLike,
        state_before: ArrayLike,
        state_after: ArrayLike,
        context: ArrayLike | None = None,
    ) -> None:
        """Record one performed action.

        Args:
            action: ``(A,)`` the low-level action performed.
            state_before: ``(N, 3)`` imitator's object poses before the action.
            state_after: ``(N, 3)`` object poses after it.
            context: optional ``(C,)`` extra state at the start (e.g. joint
                state); either every step has one or none does.
        """
        a = np.asarray(action)
        if a.dtype not in (np.float32, np.float64):
            a = a.astype(np.float64)
        a = a.reshape(-1)
        b = np.asarray(state_before, dtype=np.float64)
        f = np.asarray(state_after, dtype=np.float64)
        c = None if context is None else np.asarray(context, dtype=np.float64).reshape(-1)
        if not (np.isfinite(a).all() and np.isfinite(b).all() and np.isfinite(f).all()):
            for name, arr in (("action", a), ("state_before", b), ("state_after", f)):
                if not np.isfinite(arr).all():
                    raise ConfigurationError("contains NaN or infinity", argument=name)
        if b.ndim != 2 or b.shape[1] != 3:
            raise ConfigurationError(
                f"must have shape (N, 3), got {b.shape}", argument="state_before"
            )
        if f.shape != b.shape:
            raise ConfigurationError(
                f"has shape {f.shape}, state_before {b.shape}", argument="state_after"
            )
        if c is not None and not np.all(np.isfinite(c)):
            raise ConfigurationError("contains NaN or infinity", argument="context")
        if self._alloc is None:
            w = self.window
            self._alloc = {
                "actions": np.zeros((w, a.shape[0]), dtype=a.dtype),
                "before": np.zeros((w, *b.shape)),
                "after": np.zeros((w, *b.shape)),
                "continuous": np.zeros(w, dtype=bool),
                "step": np.zeros(w, dtype=np.int64),
            }
            if c is not None:
                self._alloc["context"] = np.zeros((w, c.shape[0]))
        al = self._alloc
        if a.shape != al["actions"].shape[1:]:
            raise ConfigurationError(
                f"has shape {a.shape}, expected {al['actions'].shape[1:]}", argument="action"
            )
        if b.shape != al["before"].shape[1:]:
            raise ConfigurationError(
                f"has shape {b.shape}, expected {al['before'].shape[1:]}", argument="state_before"
            )
        if ("context" in al) != (c is not None) or (
            c is not None and c.shape != al["context"].shape[1:]
        ):
            want = al["context"].shape[1:] if "context" in al else None
            raise ConfigurationError(
                f"must be {'an array of shape ' + str(want) if want else 'None'} "
                "(as on the first step)",
                argument="context",
            )
        continuous = self._continues(b)
        if self._len < self.window:
            slot = (self._head + self._len) % self.window
            self._len += 1
        else:
            slot = self._head
            self._head = (self._head + 1) % self.window
        al["actions"][slot] = a
        al["before"][slot] = b
        al["after"][slot] = f
        al["continuous"][slot] = continuous
        al["step"][slot] = self._total
        if c is not None:
            al["context"][slot] = c
        self._last_after = al["after"][slot]
        self._total += 1

    def _continues(self, before: NDArray[np.float64]) -> bool:
        """Whether a step starting at ``before`` continues the last stored step."""
        if self._last_after is None or self._len == 0:
            return False
        prev = self._last_after
        if (before == prev).all():  # (same shapes: the callers checked them)
            return True  # the usual case: this step starts where the last one ended
        diff = np.abs(before[:, :2] - prev[:, :2])
        dang = np.abs(angle_diff(before[:, 2], prev[:, 2]))
        return bool(np.all(diff <= self.continuity_atol)) and bool(
            np.all(dang <= self.continuity_atol))

    def extend(
        self,
        actions: ArrayLike,
        poses: ArrayLike,
        contexts: ArrayLike | None = None,
    ) -> None:
        """Record ``L`` consecutive actions at once: the same as ``L`` :meth:`append` calls.

        Args:
            actions: ``(L, A)`` the actions performed, in order.
            poses: ``(L + 1, N, 3)`` the object poses before the first action and
                after each one (step ``t`` goes from ``poses[t]`` to ``poses[t + 1]``,
                so the steps after the first are continuous by construction).
            contexts: optional ``(L, C)`` extra state at the start of each step.

        Validated once for the whole block (shapes, finiteness, consistency with
        the steps stored before), then written with a few slice copies.
        """
        a = np.asarray(actions)
        if a.dtype not in (np.float32, np.float64):
            a = a.astype(np.float64)
        if a.ndim != 2:
            raise ConfigurationError(f"must have shape (L, A), got {a.shape}", argument="actions")
        m = a.shape[0]
        p = np.asarray(poses, dtype=np.float64)
        if p.ndim != 3 or p.shape[0] != m + 1 or p.shape[2] != 3:
            raise ConfigurationError(
                f"must have shape (L + 1, N, 3) = ({m + 1}, N, 3), got {p.shape}", argument="poses"
            )
        c = None if contexts is None else np.asarray(contexts, dtype=np.float64)
        if c is not None and (c.ndim != 2 or c.shape[0] != m):
            raise ConfigurationError(f"must have shape ({m}, C), got {c.shape}", argument="contexts")
        if m == 0:
            return
        if not (np.isfinite(a).all() and np.isfinite(p).all()):
            for name, arr in (("actions", a), ("poses", p)):
                if not np.isfinite(arr).all():
                    raise ConfigurationError("contains NaN or infinity", argument=name)
        if c is not None and not np.isfinite(c).all():
            raise ConfigurationError("contains NaN or infinity", argument="contexts")
        al = self._alloc
        first_continuous = True
        if al is None or m == 1:  # allocation and shape checks on the first step: append()
            self.append(a[0], p[0], p[1], None if c is None else c[0])
            if m == 1:
                return
            a, p, c = a[1:], p[1:], None if c is None else c[1:]
            rest = m - 1
            al = self._alloc
            assert al is not None
        else:
            if a.shape[1:] != al["actions"].shape[1:]:
                raise ConfigurationError(f"have shape {a.shape[1:]} per step, expected "
                                         f"{al['actions'].shape[1:]}", argument="actions")
            if p.shape[1:] != al["before"].shape[1:]:
                raise ConfigurationError(f"have shape {p.shape[1:]} per step, expected "
                                         f"{al['before'].shape[1:]}", argument="poses")
            if ("context" in al) != (c is not None) or (
                c is not None and c.shape[1:] != al["context"].shape[1:]
            ):
                want = al["context"].shape[1:] if "context" in al else None
                raise ConfigurationError(
                    f"must be {'an array of shape (L, ' + str(want[0]) + ')' if want else 'None'}"
                    " (as on the first step)", argument="contexts")
            rest = m
            # the first step continues the stored history if it starts where it ended
            first_continuous = self._continues(p[0])
        if rest > self.window:  # only the last ``window`` steps survive
            drop = rest - self.window
            self._total += drop
            a, p, c = a[drop:], p[drop:], None if c is None else c[drop:]
            rest = self.window
        if self._len + rest <= self.window:
            start = (self._head + self._len) % self.window
            self._len += rest
        else:
            overflow = self._len + rest - self.window
            start = (self._head + self._len) % self.window
            self._len = self.window
            self._head = (self._head + overflow) % self.window
        # slots start, start + 1, ... (mod window): one slice, or two across the ring's end
        first_len = min(rest, self.window - start)
        for lo, hi, off in ((start, start + first_len, 0), (0, rest - first_len, first_len)):
            if hi <= lo:
                continue
            sl, src = slice(lo, hi), slice(off, off + hi - lo)
            al["actions"][sl] = a[src]
            al["before"][sl] = p[:-1][src]
            al["after"][sl] = p[1:][src]
            al["continuous"][sl] = True
            al["step"][sl] = self._total + np.arange(off, off + hi - lo)
            if c is not None:
                al["context"][sl] = c[src]
        if rest == m:
            al["continuous"][start] = first_continuous
        self._last_after = al["after"][(start + rest - 1) % self.window]
        self._total += rest

    def clear(self) -> None:
        """Forget every step (the window and array shapes are kept)."""
        self._head = 0
        self._len = 0
        self._last_after = None

    def __len__(self) -> int:
        """The number of stored steps (at most ``window``)."""
        return self._len

    @property
    def total(self) -> int:
        """How many steps were ever appended."""
        return self._total

    @property
    def first_step(self) -> int:
        """The global index of the oldest stored step."""
        return self._total - self._len

    @property
    def nbytes(self) -> int:
        """Bytes held by the ring buffers (fixed once the first step is stored)."""
        return 0 if self._alloc is None else sum(a.nbytes for a in self._alloc.values())

    # ------------------------------------------------------------ persistence

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """The history as plain arrays (oldest step first), for :meth:`from_arrays`:
        ``window``, ``continuity_atol``, ``total`` and, once a step is stored, ``actions``,
        ``before``, ``after``, ``continuous`` (the raw flags), ``step`` and ``context``."""
        out: dict[str, NDArray[Any]] = {
            "window": np.array(self.window), "continuity_atol": np.array(self.continuity_atol),
            "total": np.array(self._total), "has_last": np.array(self._last_after is not None)}
        if self._alloc is not None:
            for name in self._alloc:
                out[name] = self._chrono(name)
            out["alloc_actions"] = np.zeros((0, *self._alloc["actions"].shape[1:]),
                                            dtype=self._alloc["actions"].dtype)
            out["alloc_before"] = np.zeros((0, *self._alloc["before"].shape[1:]))
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]]) -> History:
        """The history :meth:`to_arrays` described: the same steps, continuity and counters,
        so that appending and mining go on exactly as they would have."""
        hist = cls(int(arrays["window"]), continuity_atol=float(arrays["continuity_atol"]))
        hist._total = int(arrays["total"])
        if "alloc_actions" not in arrays:
            return hist
        w = hist.window
        alloc = {"actions": np.zeros((w, *arrays["alloc_actions"].shape[1:]),
                                     dtype=arrays["alloc_actions"].dtype),
                 "before": np.zeros((w, *arrays["alloc_before"].shape[1:])),
                 "after": np.zeros((w, *arrays["alloc_before"].shape[1:])),
                 "continuous": np.zeros(w, dtype=bool), "step": np.zeros(w, dtype=np.int64)}
        if "context" in arrays:
            alloc["context"] = np.zeros((w, *arrays["context"].shape[1:]))
        n = len(arrays["actions"])
        for name, arr in alloc.items():
            arr[:n] = arrays[name]
        hist._alloc, hist._len, hist._head = alloc, n, 0
        if bool(arrays["has_last"]) and n:
            hist._last_after = alloc["after"][n - 1]
        return hist

    # ---------------------------------------------------------------- arrays

    def _chrono(self, name: str) -> NDArray[Any]:
        if self._alloc is None or name not in self._alloc:
            raise ConfigurationError("the history is empty", argument="history")
        arr = self._alloc[name]
        idx = (self._head + np.arange(self._len)) % self.window
        return arr[idx]

    @property
    def actions(self) -> NDArray[np.float64]:
        """``(L, A)`` stored actions, oldest first (a copy; the first action's float dtype)."""
        return self._chrono("actions")

    @property
    def states_before(self) -> NDArray[np.float64]:
        """``(L, N, 3)`` object poses before each stored action."""
        return self._chrono("before")

    @property
    def states_after(self) -> NDArray[np.float64]:
        """``(L, N, 3)`` object poses after each stored action."""
        return self._chrono("after")

    @property
    def contexts(self) -> NDArray[np.float64] | None:
        """``(L, C)`` contexts, or ``None`` if the steps carry none."""
        if self._alloc is None or "context" not in self._alloc:
            return None
        return self._chrono("context")

    @property
    def steps(self) -> NDArray[np.int64]:
        """``(L,)`` global step indices of the stored steps."""
        return self._chrono("step")

    @property
    def poses(self) -> NDArray[np.float64]:
        """``(L + 1, N, 3)``: the first stored ``state_before``, then every ``state_after``.

        Meaningful as one trajectory only where the history is continuous
        (see :attr:`segment_starts`).
        """
        before = self.states_before
        return np.concatenate([before[:1], self.states_after], axis=0)

    @property
    def continuous(self) -> NDArray[np.bool_]:
        """``(L,)``: whether each step starts where the previous stored one ended."""
        c = self._chrono("continuous")
        if c.size:
            c[0] = False
        return c

    @property
    def segment_starts(self) -> NDArray[np.int64]:
        """``(L,)``: for each step, the position of the first step of its continuous run."""
        c = self.continuous
        pos = np.arange(c.shape[0])
        return np.maximum.accumulate(np.where(c, 0, pos)).astype(np.int64)


@dataclass(frozen=True)
class HistoryMatches:
    """Subsequences of a history whose effect matched a library entry.

    All arrays have one element per match; positions are into the history's
    arrays at the time of mining (``actions[start:end]``).

    Attributes:
        start: first action's position.
        end: one past the last action's position.
        entry_id: the matched entry's id.
        distance: the key distance between the effect and the entry key.
        keys: ``(M, D)`` the effect keys.
    """

    start: NDArray[np.int64]
    end: NDArray[np.int64]
    entry_id: NDArray[np.int64]
    distance: NDArray[np.float64]
    keys: NDArray[np.float64]

    def __len__(self) -> int:
        """The number of matches."""
        return int(self.start.shape[0])


class HistoryMechanism:
    """Discover alternative correspondences in the imitator's history (report 5.4).

    Args:
        max_length: the longest subsequence considered.
        retention: how an entry ranks its sequences when it is full:
            ``"shortest"`` (keep the shortest) or ``"best"`` (keep the best by
            ``value_fn``).
        keep: how many sequences an entry keeps (capped by the library's
            ``max_sequences``), e.g. 1 with ``"shortest"`` or 5 with ``"best"``.
        min_length: the shortest subsequence considered.
        value_fn: ``value_fn(actions (L, A), effect_key (D,), entry_key (D,)) ->
            float``, lower is better, used with ``retention="best"``.  The default
            is the key distance between the effect and the entry key.  Values
            should be on the scale of the metric values recorded with
            :meth:`CorrespondenceLibrary.record_use`, since they are compared.
            A ``value_fn`` whose value depends on the keys alone may carry a
            ``batch(effect_keys (M, D), entry_keys (M, D)) -> (M,)`` attribute
            giving the same values for all matches at once; mining then calls
            that instead of one Python call per match (see
            :meth:`alice_gym.alice.loop.EffectKey.effect_value_fn`).
        chunk_pairs: about how many (start, end) pairs are keyed at once; bounds
            the memory of mining.
        use_context: pass the history's context at each start as the third
            argument of ``key_fn``.
        vectorized: ``key_fn`` accepts batches ``(P, N, 3)`` and returns
            ``(P, D)``; if ``False`` it is called once per pair (slow).
    """

    def __init__(
        self,
        max_length: int = 200,
        retention: str = "shortest",
        keep: int = 5,
        min_length: int = 1,
        *,
        value_fn: ValueFn | None = None,
        chunk_pairs: int = 131072,
        use_context: bool = False,
        vectorized: bool = True,
    ) -> None:
        self.max_length = positive_int(max_length, "max_length")
        self.min_length = positive_int(min_length, "min_length")
        if self.min_length > self.max_length:
            raise ConfigurationError(
                f"must be <= max_length ({self.max_length}), got {min_length}",
                argument="min_length",
            )
        if retention not in RETENTION_RULES:
            raise ConfigurationError(
                f"unknown retention rule {retention!r}; expected {choices_text(RETENTION_RULES)}",
                argument="retention",
            )
        self.retention = retention
        self.keep = positive_int(keep, "keep")
        self.value_fn = value_fn
        self.chunk_pairs = positive_int(chunk_pairs, "chunk_pairs")
        self.use_context = bool(use_context)
        self.vectorized = bool(vectorized)

    def _keys(
        self,
        key_fn: Callable[..., Any],
        start: NDArray[np.float64],
        end: NDArray[np.float64],
        ctx: NDArray[np.float64] | None,
        key_dim: int | None,
    ) -> NDArray[np.float64]:
        args: tuple[Any, ...] = (start, end) if ctx is None else (start, end, ctx)
        if self.vectorized:
            keys = np.asarray(key_fn(*args), dtype=np.float64)
        else:
            rows = [key_fn(*(a[i] for a in args)) for i in range(start.shape[0])]
            keys = np.asarray(rows, dtype=np.float64).reshape(start.shape[0], -1)
        if (
            keys.ndim != 2
            or keys.shape[0] != start.shape[0]
            or (key_dim is not None and keys.shape[1] != key_dim)
        ):
            raise ConfigurationError(
                f"returned shape {keys.shape} for {start.shape[0]} pairs, expected "
                f"({start.shape[0]}, {key_dim if key_dim is not None else 'D'})",
                argument="key_fn",
            )
        return keys

    def find_matches(
        self,
        history: History,
        library: CorrespondenceLibrary,
        key_fn: Callable[..., Any],
        *,
        since: int | None = None,
    ) -> HistoryMatches:
        """Every subsequence ``[s, e)`` of the stored history whose effect matches an entry.

        A subsequence matches the entry that :meth:`CorrespondenceLibrary.lookup`
        returns for its effect key ``key_fn(states_before[s], states_after[e - 1])``.
        Subsequences do not span discontinuities.  With ``since``, only
        subsequences whose last action has global step index ``>= since``.
        """
        empty = HistoryMatches(
            start=np.empty(0, dtype=np.int64),
            end=np.empty(0, dtype=np.int64),
            entry_id=np.empty(0, dtype=np.int64),
            distance=np.empty(0),
            keys=np.empty((0, library.key_dim or 0)),
        )
        n = len(history)
        if n == 0 or len(library) == 0:
            return empty
        before = history.states_before
        after = history.states_after
        ctx = history.contexts if self.use_context else None
        if self.use_context and ctx is None:
            raise ConfigurationError("has no contexts but use_context=True", argument="history")
        seg = history.segment_starts
        lengths = np.arange(self.min_length, self.max_length + 1, dtype=np.int64)
        first_end = self.min_length  # e = one past the last action
        if since is not None:
            first_end = max(first_end, since - history.first_step + 1)
        ends_all = np.arange(first_end, n + 1, dtype=np.int64)
        per_chunk = max(1, self.chunk_pairs // lengths.shape[0])
        out: dict[str, list[NDArray[Any]]] = {k: [] for k in ("s", "e", "id", "d", "k")}
        for lo in range(0, ends_all.shape[0], per_chunk):
            ends = ends_all[lo : lo + per_chunk]
            starts = ends[:, None] - lengths[None, :]
            valid = starts >= seg[ends - 1][:, None]
            s = starts[valid]
            e = np.broadcast_to(ends[:, None], starts.shape)[valid]
            if s.size == 0:
                continue
            keys = self._keys(
                key_fn, before[s], after[e - 1], None if ctx is None else ctx[s], library.key_dim
            )
            ids, dist = library.nearest_ids(keys)
            hit = ids >= 0
            if np.any(hit):
                out["s"].append(s[hit])
                out["e"].append(e[hit])
                out["id"].append(ids[hit])
                out["d"].append(dist[hit])
                out["k"].append(keys[hit])
        if not out["s"]:
            return empty
        return HistoryMatches(
            start=np.concatenate(out["s"]),
            end=np.concatenate(out["e"]),
            entry_id=np.concatenate(out["id"]),
            distance=np.concatenate(out["d"]),
            keys=np.concatenate(out["k"]),
        )

    def mine(
        self,
        history: History,
        library: CorrespondenceLibrary,
        key_fn: Callable[..., Any],
        *,
        exposure: int = 0,
        since: int | None = None,
    ) -> int:
        """Search the history and update matching entries (report 5.4, *update an existing entry*).

        For each entry, the matching subsequences are tried best first by the
        retention rule (``"shortest"``: fewest actions, then closest effect,
        then earliest; ``"best"``: lowest value, then fewest actions, then
        earliest) through :meth:`CorrespondenceLibrary.add_from_history`,
        skipping exact duplicates, until one is rejected or ``keep`` were added.

        Args:
            history: the imitator's history.
            library: the correspondence library to update.
            key_fn: ``key_fn(start_poses, end_poses[, context]) -> key`` mapping
                an effect into the library's key space (see
                :meth:`alice_gym.alice.keys.KeyBuilder.history_key_fn`).
            exposure: recorded as the new sequences' ``created``.
            since: only subsequences ending at global step ``>= since``.

        Returns:
            The number of library updates.
        """
        matches = self.find_matches(history, library, key_fn, since=since)
        if len(matches) == 0:
            return 0
        actions = history.actions
        first = history.first_step
        lengths = matches.end - matches.start
        values = matches.distance
        if self.retention == "best" and self.value_fn is not None:
            batch = getattr(self.value_fn, "batch", None)
            if batch is not None:  # a value of the keys alone, for every match at once
                values = np.asarray(batch(matches.keys, library.keys()[matches.entry_id]),
                                    dtype=np.float64).reshape(-1)  # fmt: skip
                if values.shape != matches.distance.shape:
                    raise ConfigurationError(
                        f"value_fn.batch returned {values.size} values for {len(matches)} "
                        "matches", argument="value_fn")
            else:
                values = np.array(
                    [
                        float(
                            self.value_fn(
                                actions[s:e], matches.keys[i],
                                library[int(matches.entry_id[i])].key,
                            )
                        )
                        for i, (s, e) in enumerate(zip(matches.start, matches.end))
                    ]
                )
        if self.retention == "shortest":
            order = np.lexsort((matches.start, values, lengths, matches.entry_id))
        else:
            order = np.lexsort((matches.start, lengths, values, matches.entry_id))
        updates = 0
        ids_sorted = matches.entry_id[order]
        bounds = np.flatnonzero(np.diff(ids_sorted)) + 1
        for group in np.split(order, bounds):
            entry = library[int(matches.entry_id[group[0]])]
            tried: set[bytes] = set()
            added = 0
            for i in group:
                s, e = int(matches.start[i]), int(matches.end[i])
                seq = actions[s:e]
                sig = seq.tobytes()
                if sig in tried:
                    continue
                tried.add(sig)
                if entry.find(seq) is not None:
                    continue
                ok = library.add_from_history(
                    entry,
                    seq,
                    exposure=exposure,
                    retention=self.retention,
                    value=float(values[i]) if self.retention == "best" else None,
                    keep=self.keep,
                    created_step=first + s,
                )
                if not ok:
                    break
                added += 1
                updates += 1
                if added >= self.keep:
                    break
        return updates
