"""The correspondence library of the ALICE framework (report section 5.1).

The library is a list of *entries*, each identified by a *key* (a vector of
perceived model actions, states and/or effects and, optionally, the imitator's
proprioception) and holding one or more imitator *action sequences* that, when
performed as the key is next observed, should achieve corresponding states
and/or effects.  The library supports the report's four procedures:

* **create** a new entry when a key matches no existing entry key
  (:meth:`CorrespondenceLibrary.create`);
* **use** an entry: choose one of its sequences by a criterion
  (:meth:`CorrespondenceLibrary.use`);
* **modify** an entry when the generating mechanism produces a better
  sequence (:meth:`CorrespondenceLibrary.modify`);
* **update** an entry from the history mechanism
  (:meth:`CorrespondenceLibrary.add_from_history`).

Matching uses a *similarity threshold*: a key matches the entry whose key is
nearest to it, provided that distance is ``<= threshold`` (``threshold=0``
asks for a perfect match).  Ties are broken by the lowest entry id.  Lookups
are sublinear: the keys are indexed by a :class:`scipy.spatial.cKDTree` that is
rebuilt (lazily, at the next lookup) when a small buffer of recently added,
unindexed keys grows past ``max(256, sqrt(n))``; the buffer is scanned by
brute force.  The tree only proposes candidates: every candidate's distance is
recomputed with the library's own formula (:meth:`CorrespondenceLibrary.distances`),
so a lookup returns exactly what a brute-force scan with that formula returns.

Following the report, no metric value is part of an entry's identity (a
metric value depends on the imitator's context).  Each sequence carries only
usage statistics (number of uses and successes and a short window of recent
metric values) that the criteria for choosing and retaining sequences use.

Libraries are saved as JSON (``.json``) or numpy ``.npz`` files, never pickle,
with a ``format`` and ``version`` field, by an atomic write.  The round trip is
exact: keys and actions come back bit for bit (JSON numbers are written with
Python's shortest round-tripping ``repr``; float32 actions keep their dtype).
Loading is bounded and strict: files larger than :data:`MAX_LIBRARY_BYTES` (or
npz archives whose members or ``.npy`` headers declare more), JSON nested more
than :data:`alice_gym.core.io.MAX_JSON_DEPTH` deep, and any inconsistent field
(counters, provenance, array shapes, the key dimension against a key-builder
``key_config``) are a :class:`~alice_gym.core.errors.LibraryFileError` naming the file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from alice_gym.alice.keys import KEY_BUILDER_FORMAT, KeyBuilder
from alice_gym.core.errors import ConfigurationError, LibraryFileError, choices_text
from alice_gym.core.io import (
    atomic_write,
    atomic_write_text,
    load_json_file,
    parse_json_text,
    read_npz,
)
from alice_gym.core.validate import check_finite, check_int_bounds

__all__ = [
    "ActionSequence",
    "Entry",
    "CorrespondenceLibrary",
    "LIBRARY_FORMAT",
    "LIBRARY_VERSION",
    "METRICS",
    "SELECTION_CRITERIA",
    "RETENTION_RULES",
    "RECENT_VALUES",
    "MAX_LIBRARY_BYTES",
    "MAX_KEY_DIM",
    "MAX_KEY_VALUE",
]

LIBRARY_FORMAT = "alice-gym/library"
LIBRARY_VERSION = 1

#: Key distance metrics, mapped to the Minkowski ``p`` of :class:`cKDTree`.
METRICS: dict[str, float] = {"euclidean": 2.0, "manhattan": 1.0, "chebyshev": math.inf}
#: Criteria for choosing one sequence of an entry (:meth:`CorrespondenceLibrary.use`).
SELECTION_CRITERIA = ("shortest", "best_recent", "most_used", "random")
#: Rules for which sequences an entry keeps when it is full.
RETENTION_RULES = ("shortest", "best")
#: How many recent metric values each sequence remembers.
RECENT_VALUES = 5
#: The default bound of :meth:`CorrespondenceLibrary.load`: the most bytes of a
#: JSON file, of an npz file and of the uncompressed arrays an npz file declares.
MAX_LIBRARY_BYTES = 1 << 30
#: The largest key dimension ``D`` (``key_dim``) a library accepts.
MAX_KEY_DIM = 2**31 - 1
#: The largest magnitude of a key component (keys are effects in metres and scaled
#: angles; beyond this, distances would overflow).
MAX_KEY_VALUE = 1e9

_SUFFIXES = (".json", ".npz")
#: The arrays of a library npz file and the dtype kinds each may have.
_NPZ_KINDS = {"meta": "U", "keys": "f", "actions_float32": "f", "actions_float64": "f"}
_ACTION_DTYPES = {"float32": np.float32, "float64": np.float64}
# Relative slack by which KD-tree distances may differ from the library's own
# formula (both are sums of the same non-negative terms in another order, so
# they differ by a few ulps); candidates are taken generously and then
# filtered exactly.
_SLACK = 1e-9
_TINY = 1e-150  # its square (cKDTree compares squared distances) must not underflow


def _inflate(x: float) -> float:
    return x * (1.0 + _SLACK) + _TINY


# --------------------------------------------------------------------------- data


@dataclass(eq=False)
class ActionSequence:
    """One imitator action sequence stored in a library entry.

    Attributes:
        actions: ``(L, A)`` low-level imitator actions (float32 or float64,
            read-only), ``L >= 1``.
        source: provenance: the generating mechanism's name (``"analytic"``,
            ``"random"``, ``"random_search"``, ``"sb3"``, ...) or ``"history"``.
        created: exposure index (or counter) at which the sequence was added.
        created_step: optional finer time stamp (e.g. the global step).
        uses: how many times the sequence was used (:meth:`CorrespondenceLibrary.record_use`).
        successes: how many of those uses were successful.
        recent_values: the last :data:`RECENT_VALUES` metric values observed when
            the sequence was used (lower is better).  These are statistics for
            choosing among sequences, not part of the sequence's identity.

    Equality is identity (``eq=False``); :meth:`same_actions` compares contents.
    """

    actions: NDArray[np.floating[Any]]
    source: str
    created: int
    created_step: int | None = None
    uses: int = 0
    successes: int = 0
    recent_values: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.actions = _check_actions(self.actions)
        if not isinstance(self.source, str) or not self.source:
            raise ConfigurationError("must be a non-empty string", argument="source")
        self.created = check_int_bounds(self.created, "created")
        if self.created_step is not None:
            self.created_step = check_int_bounds(self.created_step, "created_step")
        self.uses = check_int_bounds(self.uses, "uses", minimum=0)
        self.successes = check_int_bounds(self.successes, "successes", minimum=0)
        if self.successes > self.uses:
            raise ConfigurationError(
                f"{self.successes} exceeds uses {self.uses}", argument="successes"
            )
        values = [check_finite(v, "recent_values") for v in self.recent_values]
        self.recent_values = values[-RECENT_VALUES:]

    @property
    def length(self) -> int:
        """The number of actions ``L``."""
        return int(self.actions.shape[0])

    @property
    def mean_recent(self) -> float | None:
        """Mean of :attr:`recent_values`, or ``None`` if the sequence has no values."""
        if not self.recent_values:
            return None
        return float(np.mean(self.recent_values))

    def same_actions(self, other: ActionSequence | ArrayLike) -> bool:
        """Whether ``other`` holds exactly the same actions (same shape, equal values)."""
        arr = other.actions if isinstance(other, ActionSequence) else np.asarray(other)
        return arr.shape == self.actions.shape and bool(np.array_equal(arr, self.actions))

    def add_value(self, value: float) -> None:
        """Remember a metric value, keeping only the last :data:`RECENT_VALUES`."""
        self.recent_values.append(check_finite(value, "value"))
        del self.recent_values[:-RECENT_VALUES]


@dataclass(eq=False)
class Entry:
    """One entry of the correspondence library.

    Attributes:
        key: ``(D,)`` float64 entry key (read-only).
        sequences: the entry's imitator action sequences, in insertion order
            (never empty).
        id: the entry's index in its library, ``0, 1, 2, ...`` in creation order.
    """

    key: NDArray[np.float64]
    sequences: list[ActionSequence]
    id: int

    def index_of(self, sequence: ActionSequence) -> int:
        """The position of ``sequence`` (by identity) in :attr:`sequences`."""
        for i, seq in enumerate(self.sequences):
            if seq is sequence:
                return i
        raise ConfigurationError("is not a sequence of this entry", argument="sequence")

    def find(self, actions: ActionSequence | ArrayLike) -> int | None:
        """The position of a sequence with exactly these actions, or ``None``."""
        for i, seq in enumerate(self.sequences):
            if seq.same_actions(actions):
                return i
        return None


# ------------------------------------------------------------------ validation



def _check_actions(actions: Any, name: str = "actions") -> NDArray[np.floating[Any]]:
    if isinstance(actions, ActionSequence):
        actions = actions.actions
    arr = np.asarray(actions)
    if arr.dtype not in (np.float32, np.float64):
        try:
            arr = np.asarray(arr, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(
                f"must be numeric, got {actions!r:.60}", argument=name
            ) from exc
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ConfigurationError(
            f"must have shape (L, A) with L, A >= 1, got {arr.shape}", argument=name
        )
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError("contains NaN or infinity", argument=name)
    arr = np.array(arr, copy=True, order="C")
    arr.setflags(write=False)
    return arr


# --------------------------------------------------------------------- library


class CorrespondenceLibrary:
    """The ALICE correspondence library (report 5.1).

    Args:
        threshold: similarity threshold: a key matches an entry key at distance
            ``<= threshold``; finite and ``>= 0`` (``0``: perfect match only).
        metric: key distance, ``"euclidean"``, ``"manhattan"`` or ``"chebyshev"``.
        key_dim: the key dimension ``D``; ``None`` takes it from the first key.
        max_sequences: the most sequences an entry holds (``>= 1``).
        selection: the default criterion of :meth:`use` (see :data:`SELECTION_CRITERIA`).
        retention: which sequences :meth:`modify` keeps when an entry is full,
            ``"best"`` (lowest mean recent value) or ``"shortest"``.
        key_config: free-form, JSON-serialisable description of what forms the
            key (e.g. :meth:`alice_gym.alice.keys.KeyBuilder.to_dict`); saved with
            the library.
    """

    #: The unindexed buffer is scanned by brute force and folded into the
    #: KD-tree once it holds more than ``max(_BUFFER_MIN, sqrt(n))`` keys.
    _BUFFER_MIN = 256
    #: Below this many entries a scan is faster than a KD-tree query: no tree.
    _TREE_MIN = 1024
    #: Threads for batch queries (:meth:`nearest_ids`); ``-1``: all cores.
    workers = -1

    def __init__(
        self,
        threshold: float = 0.01,
        *,
        metric: str = "euclidean",
        key_dim: int | None = None,
        max_sequences: int = 5,
        selection: str = "shortest",
        retention: str = "best",
        key_config: dict[str, Any] | None = None,
    ) -> None:
        try:
            thr = float(threshold)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ConfigurationError(
                f"must be a number, got {threshold!r:.60}", argument="threshold"
            ) from exc
        if not math.isfinite(thr) or thr < 0:
            raise ConfigurationError(
                f"must be finite and >= 0, got {threshold!r}", argument="threshold"
            )
        if metric not in METRICS:
            raise ConfigurationError(
                f"unknown metric {metric!r}; expected {choices_text(METRICS)}", argument="metric"
            )
        if key_dim is not None:
            key_dim = check_int_bounds(key_dim, "key_dim", minimum=1, maximum=MAX_KEY_DIM)
        self._threshold = thr
        self._metric = metric
        self._p = METRICS[metric]
        self._key_dim: int | None = key_dim
        self.max_sequences = check_int_bounds(max_sequences, "max_sequences", minimum=1)
        self.selection = self._check_criterion(selection, "selection")
        if retention not in RETENTION_RULES:
            raise ConfigurationError(
                f"unknown retention rule {retention!r}; expected {choices_text(RETENTION_RULES)}",
                argument="retention",
            )
        self.retention = retention
        if key_config is not None:
            if not isinstance(key_config, dict):
                raise ConfigurationError("must be a dict or None", argument="key_config")
            try:
                key_config = json.loads(json.dumps(key_config, allow_nan=False))
            except (TypeError, ValueError, RecursionError) as exc:
                raise ConfigurationError(
                    f"must be JSON-serialisable: {exc}", argument="key_config"
                ) from None
        self.key_config: dict[str, Any] | None = key_config
        #: the file :meth:`load` read the library from (None for a library built in memory)
        self.source: Path | None = None
        self._action_dim: int | None = None
        self._entries: list[Entry] = []
        self._keys = np.empty((0, key_dim or 0), dtype=np.float64)  # capacity buffer
        self._n_tree = 0
        self._tree: cKDTree | None = None

    # ------------------------------------------------------------ properties

    @property
    def threshold(self) -> float:
        """The similarity threshold (distance ``<= threshold`` matches); settable (finite,
        ``>= 0``), e.g. to look a saved library up with another threshold."""
        return self._threshold

    @threshold.setter
    def threshold(self, value: float) -> None:
        thr = check_finite(value, "threshold")
        if thr < 0:
            raise ConfigurationError(f"must be finite and >= 0, got {value!r}",
                                     argument="threshold")
        self._threshold = thr

    @property
    def metric(self) -> str:
        """The key distance metric's name."""
        return self._metric

    @property
    def key_dim(self) -> int | None:
        """The key dimension ``D`` (``None`` until the first key is seen)."""
        return self._key_dim

    @property
    def action_dim(self) -> int | None:
        """The imitator's action dimension ``A`` (``None`` until the first sequence)."""
        return self._action_dim

    @property
    def entries(self) -> Sequence[Entry]:
        """The entries in id order (a read-only view, not a copy)."""
        return _EntriesView(self._entries)

    def __len__(self) -> int:
        """The number of entries."""
        return len(self._entries)

    def __iter__(self) -> Iterator[Entry]:
        """Iterate over the entries in id order (entries created meanwhile are included)."""
        return iter(_EntriesView(self._entries))

    def __getitem__(self, entry_id: int) -> Entry:
        """The entry with this id."""
        return self._entries[entry_id]

    def keys(self) -> NDArray[np.float64]:
        """All entry keys as a read-only ``(M, D)`` array, row ``i`` for entry id ``i``."""
        view = self._keys[: len(self._entries)]
        view.setflags(write=False)
        return view

    def __repr__(self) -> str:
        return (
            f"CorrespondenceLibrary({len(self)} entries, threshold={self._threshold!r}, "
            f"metric={self._metric!r}, key_dim={self._key_dim})"
        )

    # ------------------------------------------------------------ validation

    @staticmethod
    def _check_criterion(criterion: str, name: str) -> str:
        if criterion not in SELECTION_CRITERIA:
            raise ConfigurationError(
                f"unknown criterion {criterion!r}; expected {choices_text(SELECTION_CRITERIA)}",
                argument=name,
            )
        return criterion

    def _check_key(self, key: Any, name: str = "key") -> NDArray[np.float64]:
        try:
            arr = np.array(key, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"must be numeric, got {key!r:.60}", argument=name) from exc
        if arr.ndim != 1 or arr.shape[0] < 1:
            raise ConfigurationError(
                f"must be a non-empty 1-D vector, got {arr.shape}", argument=name
            )
        if not np.isfinite(arr).all():
            raise ConfigurationError("contains NaN or infinity", argument=name)
        if np.abs(arr).max() > MAX_KEY_VALUE:
            raise ConfigurationError(f"has a component beyond +-{MAX_KEY_VALUE:g} (keys are "
                                     "effects in metres and scaled angles)", argument=name)
        if self._key_dim is not None and arr.shape[0] != self._key_dim:
            raise ConfigurationError(
                f"has dimension {arr.shape[0]}, expected {self._key_dim}", argument=name
            )
        return arr

    def _check_keys(self, keys: Any, name: str = "keys") -> NDArray[np.float64]:
        try:
            arr = np.array(keys, dtype=np.float64, ndmin=2)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"must be numeric, got {keys!r:.60}", argument=name) from exc
        if arr.ndim != 2:
            raise ConfigurationError(f"must have shape (Q, D), got {arr.shape}", argument=name)
        if not np.all(np.isfinite(arr)):
            raise ConfigurationError("contains NaN or infinity", argument=name)
        if self._key_dim is not None and arr.shape[1] != self._key_dim and arr.shape[0] > 0:
            raise ConfigurationError(
                f"has dimension {arr.shape[1]}, expected {self._key_dim}", argument=name
            )
        return np.ascontiguousarray(arr)

    def _make_sequence(
        self,
        actions: Any,
        source: str,
        exposure: int,
        value: float | None,
        created_step: int | None = None,
    ) -> ActionSequence:
        seq = ActionSequence(
            actions=_check_actions(actions, "action_sequence"),
            source=source,
            created=check_int_bounds(exposure, "exposure"),
            created_step=created_step,
            recent_values=[] if value is None else [check_finite(value, "value")],
        )
        a = seq.actions.shape[1]
        if self._action_dim is not None and a != self._action_dim:
            raise ConfigurationError(
                f"has action dimension {a}, expected {self._action_dim}",
                argument="action_sequence",
            )
        return seq

    def _own(self, entry: Entry) -> Entry:
        if (
            not isinstance(entry, Entry)
            or not 0 <= entry.id < len(self._entries)
            or self._entries[entry.id] is not entry
        ):
            raise ConfigurationError("is not an entry of this library", argument="entry")
        return entry

    # -------------------------------------------------------------- distances

    def distances(self, keys: ArrayLike, key: ArrayLike) -> NDArray[np.float64]:
        """The library's key distance between each row of ``keys`` (M, D) and ``key`` (D,).

        This formula defines matching: lookups return what a brute-force scan
        with it returns (``keys`` and ``key`` may also broadcast, e.g. (Q, M, D)
        against (Q, 1, D)).
        """
        return self._dist(np.asarray(keys, dtype=np.float64), np.asarray(key, dtype=np.float64))

    def _dist(self, k: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
        diff = k - q  # a new C-contiguous array: each row is reduced alike
        if self._p == 2.0:
            diff *= diff
            return np.sqrt(np.add.reduce(diff, axis=-1))
        np.abs(diff, out=diff)
        if self._p == 1.0:
            return np.add.reduce(diff, axis=-1)
        return np.maximum.reduce(diff, axis=-1)

    def distance(self, a: ArrayLike, b: ArrayLike) -> float:
        """The key distance between two keys ``a`` and ``b`` (D,)."""
        return float(self.distances(np.asarray(a, dtype=np.float64)[None, :], b)[0])

    # ---------------------------------------------------------------- indexing

    def _append_key(self, key: NDArray[np.float64]) -> None:
        n = len(self._entries)
        if self._keys.shape[1] != key.shape[0]:  # first key fixes the dimension
            self._keys = np.empty((0, key.shape[0]), dtype=np.float64)
        if n >= self._keys.shape[0]:
            grown = np.empty((max(16, 2 * self._keys.shape[0]), key.shape[0]), dtype=np.float64)
            grown[:n] = self._keys[:n]
            self._keys = grown
        self._keys[n] = key

    def _buffer_limit(self, n: int) -> int:
        return max(self._BUFFER_MIN, math.isqrt(n))

    def _refresh_index(self) -> None:
        n = len(self._entries)
        if n >= self._TREE_MIN and n - self._n_tree > self._buffer_limit(n):
            self.rebuild_index()

    def rebuild_index(self) -> None:
        """Index every key in the KD-tree now (lookups otherwise do it lazily).

        Libraries with fewer than ``_TREE_MIN`` entries are scanned instead.
        """
        self._build_tree(len(self._entries) >= self._TREE_MIN)

    def _build_tree(self, build: bool = True) -> None:
        n = len(self._entries)
        if n and build:
            self._tree = cKDTree(
                self._keys[:n].copy(), leafsize=16, balanced_tree=False, compact_nodes=False
            )
            self._n_tree = n
        else:
            self._tree = None
            self._n_tree = 0

    def nearest_ids(self, keys: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Batch lookup by id: for each row of ``keys`` (Q, D), the matching entry.

        Returns:
            ``(ids, dists)``: ``ids[i]`` is the id of the entry nearest to
            ``keys[i]`` within the threshold (ties: lowest id) or ``-1``;
            ``dists[i]`` its distance (``inf`` for no match).
        """
        q = self._check_keys(keys)
        nq = q.shape[0]
        ids = np.full(nq, -1, dtype=np.int64)
        best = np.full(nq, np.inf)
        n = len(self._entries)
        if nq == 0 or n == 0:
            return ids, best
        self._refresh_index()
        if (n - self._n_tree) * nq * q.shape[1] > 128 * n:
            self._build_tree()  # scanning this batch would cost more than indexing
        thr = self._threshold
        nt = self._n_tree
        if self._tree is not None and nt > 0:
            k = 2 if nt >= 2 else 1
            dd, ii = self._tree.query(
                q, k=k, p=self._p, distance_upper_bound=_inflate(thr), workers=self.workers
            )
            dd = np.asarray(dd).reshape(nq, k)
            ii = np.asarray(ii).reshape(nq, k)
            found = ii[:, 0] < nt
            if k == 2:
                tied = found & (ii[:, 1] < nt) & (dd[:, 1] <= dd[:, 0] * (1 + _SLACK) + _TINY)
            else:
                tied = np.zeros(nq, dtype=bool)
            single = np.flatnonzero(found & ~tied)
            if single.size:
                cand = ii[single, 0]
                d = self._dist(self._keys[cand], q[single])
                ok = d <= thr
                ids[single[ok]] = cand[ok]
                best[single[ok]] = d[ok]
            for row in np.flatnonzero(tied):
                cand = np.asarray(
                    self._tree.query_ball_point(q[row], _inflate(float(dd[row, 0])), p=self._p),
                    dtype=np.int64,
                )
                d = self._dist(self._keys[cand], q[row])
                ok = d <= thr
                if np.any(ok):
                    dmin = d[ok].min()
                    ids[row] = cand[ok & (d == dmin)].min()
                    best[row] = dmin
        if n > nt:  # brute-force scan of the unindexed buffer (ids nt..n-1, ascending)
            buf = self._keys[nt:n]
            chunk = max(1, 2_000_000 // max(1, buf.size))
            for lo in range(0, nq, chunk):
                hi = min(nq, lo + chunk)
                d = self._dist(buf[None, :, :], q[lo:hi, None, :])
                d[d > thr] = np.inf
                j = np.argmin(d, axis=1)  # first minimum: lowest id among ties
                dj = d[np.arange(hi - lo), j]
                # tree ids are all lower than buffer ids, so a tie keeps the tree's
                better = dj < best[lo:hi]
                rows = np.flatnonzero(better) + lo
                ids[rows] = j[better] + nt
                best[rows] = dj[better]
        return ids, best

    def lookup(self, key: ArrayLike) -> Entry | None:
        """The entry whose key is nearest to ``key`` within the threshold, or ``None``.

        Distances are :meth:`distances`; a match needs distance ``<= threshold``;
        ties are broken by the lowest entry id.
        """
        i, _ = self._nearest_one(self._check_key(key))
        return None if i < 0 else self._entries[i]

    def _nearest_one(self, q: NDArray[np.float64]) -> tuple[int, float]:
        """Single-key fast path of :meth:`nearest_ids` (same result)."""
        n = len(self._entries)
        if n == 0:
            return -1, math.inf
        self._refresh_index()
        thr = self._threshold
        nt = self._n_tree if n >= self._TREE_MIN else 0  # small: a scan is faster
        best_i, best_d = -1, math.inf
        if self._tree is not None and nt > 0:
            k = 2 if nt >= 2 else 1
            dd, ii = self._tree.query(q, k=k, p=self._p, distance_upper_bound=_inflate(thr))
            dd = np.atleast_1d(dd)
            ii = np.atleast_1d(ii)
            i0 = int(ii[0])
            if i0 < nt:
                d0 = float(dd[0])
                if k == 2 and int(ii[1]) < nt and float(dd[1]) <= d0 * (1 + _SLACK) + _TINY:
                    cand = np.asarray(
                        self._tree.query_ball_point(q, _inflate(d0), p=self._p), dtype=np.int64
                    )
                else:
                    cand = np.array([i0], dtype=np.int64)
                d = self._dist(self._keys[cand], q)
                ok = d <= thr
                if np.any(ok):
                    best_d = float(d[ok].min())
                    best_i = int(cand[ok & (d == best_d)].min())
        if n > nt:
            d = self._dist(self._keys[nt:n], q)
            j = int(d.argmin())  # first minimum: lowest id among ties
            dj = float(d[j])
            if dj <= thr and dj < best_d:  # a tie keeps the (lower) tree id
                best_i, best_d = nt + j, dj
        return best_i, best_d

    def nearest(self, key: ArrayLike, radius: float) -> tuple[Entry | None, float]:
        """The entry nearest ``key`` within ``radius`` (any radius, not the threshold) and its
        distance, or ``(None, inf)``; ties: the lowest id.  For warm starts from neighbours."""
        found = self.neighbours(key, radius, 1)
        return found[0] if found else (None, math.inf)

    def neighbours(self, key: ArrayLike, radius: float, k: int) -> list[tuple[Entry, float]]:
        """The (at most) ``k`` entries nearest ``key`` within ``radius``, nearest first
        (ties: the lower id), with their distances."""
        q = self._check_key(key)
        r = check_finite(radius, "radius")
        k = check_int_bounds(k, "k", minimum=1)
        n = len(self._entries)
        if n == 0 or r < 0:
            return []
        self._refresh_index()
        cand = np.arange(self._n_tree, n)
        if self._tree is not None and self._n_tree:
            near = self._tree.query_ball_point(q, _inflate(r), p=self._p)
            cand = np.concatenate([np.asarray(near, dtype=np.int64), cand])
        if not len(cand):
            return []
        d = self._dist(self._keys[cand], q)
        ok = d <= r
        cand, d = cand[ok], d[ok]
        order = np.lexsort((cand, d))[:k]
        return [(self._entries[int(cand[i])], float(d[i])) for i in order]

    def _renumber(self, entries: list[Entry]) -> None:
        """Keep ``entries`` (in this order) as the library: new ids ``0..M-1``, keys re-indexed."""
        self._entries = []
        self._keys = np.empty((0, self._key_dim or 0), dtype=np.float64)
        for new_id, entry in enumerate(entries):
            self._append_key(entry.key)
            entry.id = new_id
            self._entries.append(entry)
        self._tree, self._n_tree = None, 0
        self._refresh_index()

    def merge_duplicates(self, radius: float | None = None) -> int:
        """Merge near-duplicate entries: each entry within ``radius`` (default: half the
        threshold) of an earlier one's key joins it; the earlier key stays, the sequences
        are pooled (identical actions once, their uses and values pooled) and cut to
        ``max_sequences`` by the retention rule, which always keeps the best one.

        Returns the number of entries merged away (ids are renumbered ``0..M-1``).
        """
        r = self._threshold / 2 if radius is None else check_finite(radius, "radius")
        if r < 0 or len(self._entries) < 2:
            return 0
        kept: list[Entry] = []
        for entry in self._entries:
            home = None
            if kept:
                d = self._dist(np.array([k.key for k in kept]), entry.key)
                j = int(np.argmin(d))
                home = kept[j] if d[j] <= r else None
            if home is None:
                kept.append(entry)
                continue
            for seq in entry.sequences:
                self._pool(home, seq)
            self._evict(home, self.max_sequences, None, self.retention)
        merged = len(self._entries) - len(kept)
        if merged:
            self._renumber(kept)
        return merged

    @staticmethod
    def _pool(entry: Entry, seq: ActionSequence) -> None:
        """Add ``seq`` to ``entry``; a sequence with the same actions takes its statistics."""
        i = entry.find(seq)
        if i is None:
            entry.sequences.append(seq)
            return
        own = entry.sequences[i]
        own.uses += seq.uses
        own.successes += seq.successes
        for v in seq.recent_values:
            own.add_value(v)

    @staticmethod
    def usefulness(entry: Entry) -> tuple[int, int, int]:
        """How useful an entry has been: ``(successes, uses, newest sequence's exposure)``
        over its sequences, compared lexicographically (higher is more useful)."""
        return (sum(s.successes for s in entry.sequences), sum(s.uses for s in entry.sequences),
                max(s.created for s in entry.sequences))  # fmt: skip

    def evict(self, max_entries: int) -> int:
        """Cap the library at ``max_entries``: the least useful entries go (:meth:`usefulness`;
        ties: the older id goes).  Returns the number evicted (ids are renumbered)."""
        cap = check_int_bounds(max_entries, "max_entries", minimum=1)
        n = len(self._entries)
        if n <= cap:
            return 0
        order = sorted(range(n), key=lambda i: (self.usefulness(self._entries[i]), i), reverse=True)
        keep = sorted(order[:cap])
        self._renumber([self._entries[i] for i in keep])
        return n - cap

    def lookup_many(self, keys: ArrayLike) -> list[Entry | None]:
        """:meth:`lookup` for each row of ``keys`` (Q, D), vectorised."""
        ids, _ = self.nearest_ids(keys)
        return [None if i < 0 else self._entries[int(i)] for i in ids]

    # ------------------------------------------------------------- procedures

    def create(
        self,
        key: ArrayLike,
        action_sequence: ArrayLike | ActionSequence,
        source: str = "generator",
        *,
        exposure: int = 0,
        value: float | None = None,
        created_step: int | None = None,
    ) -> Entry:
        """Create a new entry (report 5.1, *create a new entry*).

        The caller decides that ``key`` matched no entry (see :meth:`lookup`);
        the library does not refuse a key near an existing one.

        Args:
            key: the ``(D,)`` entry key.
            action_sequence: ``(L, A)`` actions found by the generating mechanism.
            source: the generating mechanism's name.
            exposure: the exposure index at which it was found.
            value: optional metric value of the sequence's first use.
            created_step: optional finer time stamp.
        """
        k = self._check_key(key)
        seq = self._make_sequence(action_sequence, source, exposure, value, created_step)
        self._append_key(k)
        k = self._keys[len(self._entries)].copy()
        k.setflags(write=False)
        entry = Entry(key=k, sequences=[seq], id=len(self._entries))
        self._entries.append(entry)
        self._key_dim = int(k.shape[0])
        self._action_dim = seq.actions.shape[1]
        return entry

    def use(
        self,
        entry: Entry,
        criterion: str | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> ActionSequence:
        """Choose one of the entry's sequences (report 5.1, *use the entry*).

        Criteria (default: the library's ``selection``):

        * ``"shortest"``: fewest actions; ties: the oldest (lowest ``created``,
          then earliest added).
        * ``"best_recent"``: lowest mean of the recent metric values.  Sequences
          never valued come first, so that each gets tried once; ties: shortest,
          then oldest.
        * ``"most_used"``: most uses; ties: most successes, then oldest.
        * ``"random"``: uniformly at random with ``rng`` (a Generator or seed).

        This does not record a use; call :meth:`record_use` with the outcome.
        """
        self._own(entry)
        crit = self._check_criterion(
            self.selection if criterion is None else criterion, "criterion"
        )
        seqs = entry.sequences
        order = range(len(seqs))
        if crit == "random":
            gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
            return seqs[int(gen.integers(len(seqs)))]
        if crit == "shortest":
            i = min(order, key=lambda j: (seqs[j].length, seqs[j].created, j))
        elif crit == "best_recent":

            def rank(j: int) -> tuple[float, int, int, int]:
                m = seqs[j].mean_recent
                return (-math.inf if m is None else m, seqs[j].length, seqs[j].created, j)

            i = min(order, key=rank)
        else:  # most_used
            i = min(order, key=lambda j: (-seqs[j].uses, -seqs[j].successes, seqs[j].created, j))
        return seqs[i]

    def record_use(
        self,
        entry: Entry,
        sequence_index: int | ActionSequence,
        value: float,
        success: bool,
    ) -> None:
        """Record the outcome of using one of the entry's sequences.

        Args:
            entry: the entry.
            sequence_index: the sequence's position in ``entry.sequences`` (or the
                sequence itself).
            value: the metric value achieved (lower is better).
            success: whether the use counted as a success.
        """
        self._own(entry)
        if isinstance(sequence_index, ActionSequence):
            idx = entry.index_of(sequence_index)
        else:
            idx = check_int_bounds(sequence_index, "sequence_index")
            if not 0 <= idx < len(entry.sequences):
                raise ConfigurationError(
                    f"must be in [0, {len(entry.sequences)}), got {idx}", argument="sequence_index"
                )
        seq = entry.sequences[idx]
        seq.add_value(value)
        seq.uses += 1
        seq.successes += bool(success)

    @staticmethod
    def _retention_rank(seq: ActionSequence, position: int, rule: str) -> tuple[float, ...]:
        """Sort key: lower ranks are kept first; full ties go to the earlier-added sequence."""
        m = seq.mean_recent
        mval = math.inf if m is None else m
        if rule == "shortest":
            return (seq.length, mval, position)
        return (mval, seq.length, position)

    def _evict(self, entry: Entry, keep: int, protect: ActionSequence | None, rule: str) -> None:
        seqs = entry.sequences
        while len(seqs) > keep:
            ranked = sorted(
                (j for j in range(len(seqs)) if seqs[j] is not protect),
                key=lambda j: self._retention_rank(seqs[j], j, rule),
            )
            del seqs[ranked[-1]]

    def modify(
        self,
        entry: Entry,
        action_sequence: ArrayLike | ActionSequence,
        source: str,
        *,
        exposure: int = 0,
        value: float | None = None,
        incumbent_value: float | None = None,
        created_step: int | None = None,
    ) -> bool:
        """Add a better sequence from the generating mechanism (report 5.1, *modify the entry*).

        If both ``value`` (the new sequence's metric value) and
        ``incumbent_value`` (that of the sequence it competes with) are given,
        the entry is modified only if ``value < incumbent_value``; otherwise the
        caller has judged the sequence better.  An exact duplicate of a stored
        sequence is not added.  The new sequence is always kept; if the entry
        then holds more than ``max_sequences``, the others are dropped by the
        library's ``retention`` rule (``"best"``: highest mean recent value
        first, never-valued ones before valued ones; ``"shortest"``: longest
        first).

        Returns:
            Whether the entry was modified.
        """
        self._own(entry)
        seq = self._make_sequence(action_sequence, source, exposure, value, created_step)
        if value is not None and incumbent_value is not None:
            if not value < check_finite(incumbent_value, "incumbent_value"):
                return False
        if entry.find(seq) is not None:
            return False
        entry.sequences.append(seq)
        self._evict(entry, self.max_sequences, seq, self.retention)
        return True

    def add_from_history(
        self,
        entry: Entry,
        action_sequence: ArrayLike | ActionSequence,
        *,
        exposure: int = 0,
        retention: str = "shortest",
        value: float | None = None,
        keep: int | None = None,
        created_step: int | None = None,
    ) -> bool:
        """Update an entry with a sequence found in the history (report 5.4).

        The entry keeps at most ``keep`` (default and at most ``max_sequences``)
        sequences, ranked by ``retention``:

        * ``"shortest"``: fewer actions first (ties: lower mean recent value,
          never-valued ones last, then earlier added);
        * ``"best"``: lower value first (``value`` is required; stored
          sequences rank by their mean recent value, never-valued ones last;
          ties: shorter, then earlier added).

        A candidate that ties a stored sequence on every criterion ranks after it.

        The sequence is added only if it is not an exact duplicate of a stored
        one and it ranks among the ``keep`` best; the lowest-ranked sequences
        are then dropped to ``keep``.

        Returns:
            Whether the entry was modified.
        """
        self._own(entry)
        if retention not in RETENTION_RULES:
            raise ConfigurationError(
                f"unknown retention rule {retention!r}; expected {choices_text(RETENTION_RULES)}",
                argument="retention",
            )
        if retention == "best" and value is None:
            raise ConfigurationError("is required with retention 'best'", argument="value")
        cap = self.max_sequences if keep is None else check_int_bounds(keep, "keep", minimum=1)
        cap = min(cap, self.max_sequences)
        seq = self._make_sequence(action_sequence, "history", exposure, value, created_step)
        if entry.find(seq) is not None:
            return False
        seqs = entry.sequences
        ranks = sorted(self._retention_rank(s, j, retention) for j, s in enumerate(seqs))
        mine = self._retention_rank(seq, len(seqs), retention)
        position = sum(1 for r in ranks if r < mine)
        if position >= cap:
            return False
        seqs.append(seq)
        self._evict(entry, cap, seq, retention)
        return True

    # ------------------------------------------------------------- persistence

    def _meta(self) -> dict[str, Any]:
        return {
            "format": LIBRARY_FORMAT,
            "version": LIBRARY_VERSION,
            "threshold": self._threshold,
            "metric": self._metric,
            "key_dim": self._key_dim,
            "action_dim": self._action_dim,
            "max_sequences": self.max_sequences,
            "selection": self.selection,
            "retention": self.retention,
            "key_config": self.key_config,
        }

    @staticmethod
    def _seq_meta(seq: ActionSequence) -> dict[str, Any]:
        return {
            "source": seq.source,
            "created": seq.created,
            "created_step": seq.created_step,
            "uses": seq.uses,
            "successes": seq.successes,
            "recent_values": list(seq.recent_values),
            "dtype": str(seq.actions.dtype),
            "length": seq.length,
        }

    def save(self, path: str | PathLike[str]) -> None:
        """Save to ``path``: JSON if it ends in ``.json``, numpy npz if ``.npz``.

        The write is atomic: a failure leaves any existing file untouched.
        """
        target = Path(path)
        suffix = target.suffix.lower()
        if suffix not in _SUFFIXES:
            raise ConfigurationError(
                f"unknown library file suffix {target.suffix!r}; expected {choices_text(_SUFFIXES)}",
                argument="path",
            )
        meta = self._meta()
        if suffix == ".json":
            entries = []
            for e in self._entries:
                seqs = []
                for s in e.sequences:
                    d = self._seq_meta(s)
                    d["actions"] = s.actions.tolist()
                    seqs.append(d)
                entries.append({"id": e.id, "key": e.key.tolist(), "sequences": seqs})
            meta["entries"] = entries
            atomic_write_text(target, json.dumps(meta, allow_nan=False, indent=1) + "\n")
            return
        arrays = self._npz_arrays(meta)
        atomic_write(target, lambda handle: np.savez(handle, **arrays))  # type: ignore[arg-type]

    def _npz_arrays(self, meta: dict[str, Any]) -> dict[str, NDArray[Any]]:
        a = self._action_dim or 0
        chunks: dict[str, list[NDArray[Any]]] = {"float32": [], "float64": []}
        meta["entries"] = []
        for e in self._entries:
            seqs = []
            for s in e.sequences:
                seqs.append(self._seq_meta(s))
                chunks[str(s.actions.dtype)].append(s.actions)
            meta["entries"].append({"id": e.id, "sequences": seqs})
        out: dict[str, NDArray[Any]] = {
            "meta": np.array(json.dumps(meta, allow_nan=False)),
            "keys": np.array(self.keys(), dtype=np.float64).reshape(len(self), self._key_dim or 0),
        }
        for name, dtype in _ACTION_DTYPES.items():
            parts = chunks[name]
            out[f"actions_{name}"] = (
                np.concatenate(parts, axis=0) if parts else np.empty((0, a), dtype=dtype)
            )
        return out

    @classmethod
    def load(
        cls, path: str | PathLike[str], *, max_bytes: int = MAX_LIBRARY_BYTES
    ) -> CorrespondenceLibrary:
        """Load a library saved by :meth:`save` (JSON or npz, by suffix).

        The file is bounded before it is parsed: a JSON file of more than
        ``max_bytes`` bytes (default :data:`MAX_LIBRARY_BYTES`, 1 GiB) or nested
        more than :data:`alice_gym.core.io.MAX_JSON_DEPTH` deep is refused, and an
        npz archive is refused if the file, or the uncompressed size its zip
        members and ``.npy`` headers declare, exceeds ``max_bytes``; nothing is
        ever unpickled.

        Raises:
            LibraryFileError: naming the file, if it does not exist, is a
                directory, is too large, is corrupt, truncated, of another
                format (a ``.npy`` array or a JSON file renamed ``.npz``, an npz
                archive renamed ``.json``) or version, or has missing,
                non-finite or inconsistent fields (counters, array shapes, key
                dimension against ``key_config``).
        """
        target = Path(path)
        suffix = target.suffix.lower()
        if suffix not in _SUFFIXES:
            raise LibraryFileError(
                f"unknown library file suffix {target.suffix!r}; expected {choices_text(_SUFFIXES)}",
                path=target,
            )
        try:
            if suffix == ".json":
                doc = load_json_file(
                    target, error=LibraryFileError, max_bytes=max_bytes, what="library JSON file"
                )
                lib = cls._from_document(doc, None)
                lib.source = target
                return lib
            arrays = read_npz(
                target, kinds=_NPZ_KINDS, max_bytes=max_bytes, error=LibraryFileError,
                what="library .npz file",
            )  # fmt: skip
            meta_arr = arrays["meta"]
            if meta_arr.shape != () or meta_arr.dtype.kind != "U":
                raise _Corrupt("'meta' must be a 0-d string array")
            doc = parse_json_text(
                str(meta_arr), error=LibraryFileError, path=target, what="library 'meta' document"
            )
            lib = cls._from_document(doc, arrays)
            lib.source = target
            return lib
        except LibraryFileError:
            raise
        except _Corrupt as exc:
            raise LibraryFileError(str(exc), path=target) from None
        except ConfigurationError as exc:
            raise LibraryFileError(f"invalid field: {exc}", path=target) from None
        except (ValueError, TypeError, KeyError, IndexError, OverflowError) as exc:
            # a safety net: every check above should have named the field already
            raise LibraryFileError(
                f"inconsistent library file ({type(exc).__name__}: {str(exc):.200})", path=target
            ) from None

    @classmethod
    def _from_document(
        cls, doc: Any, arrays: dict[str, NDArray[Any]] | None
    ) -> CorrespondenceLibrary:
        _check_header(doc)
        lib = cls(
            doc["threshold"],
            metric=doc["metric"],
            key_dim=doc["key_dim"],
            max_sequences=doc["max_sequences"],
            selection=doc["selection"],
            retention=doc["retention"],
            key_config=doc["key_config"],
        )
        action_dim = doc["action_dim"]
        if action_dim is not None:
            action_dim = check_int_bounds(action_dim, "action_dim", minimum=1)
        _check_key_config(lib.key_config, lib.key_dim)
        entries = doc["entries"]
        if not isinstance(entries, list):
            raise _Corrupt("'entries' must be a list")
        if entries and (lib.key_dim is None or action_dim is None):
            raise _Corrupt("'key_dim' and 'action_dim' must be set when there are entries")
        if arrays is not None:
            _check_npz_shapes(arrays, len(entries), lib.key_dim or 0, action_dim or 0)
        offsets = {"float32": 0, "float64": 0}
        for position, raw in enumerate(entries):
            lib._load_entry(raw, position, arrays, offsets, action_dim or 0)
        if arrays is not None:
            for name in _ACTION_DTYPES:
                if offsets[name] != arrays[f"actions_{name}"].shape[0]:
                    raise _Corrupt(f"'actions_{name}' has rows no sequence refers to")
        if action_dim is not None:
            lib._action_dim = action_dim
        lib.rebuild_index()
        return lib

    def _load_entry(
        self,
        raw: Any,
        position: int,
        arrays: dict[str, NDArray[Any]] | None,
        offsets: dict[str, int],
        action_dim: int,
    ) -> None:
        """Check one saved entry and append it (``_from_document``)."""
        where = f"entry {position}"
        if not isinstance(raw, dict):
            raise _Corrupt(f"{where} must be an object")
        need = ("id", "sequences") if arrays is not None else ("id", "key", "sequences")
        gone = [f for f in need if f not in raw]
        if gone:
            raise _Corrupt(f"{where}: missing field(s) {', '.join(map(repr, gone))}")
        _check_unknown(raw, need, where)
        if raw["id"] != position or not isinstance(raw["id"], int) or isinstance(raw["id"], bool):
            raise _Corrupt(f"{where}: id {raw['id']!r:.60}, expected {position}")
        if arrays is not None:
            key = arrays["keys"][position]
        else:
            key = _json_floats(raw["key"], f"{where} key")
        if not isinstance(raw["sequences"], list) or not raw["sequences"]:
            raise _Corrupt(f"{where}: 'sequences' must be a non-empty list")
        if len(raw["sequences"]) > self.max_sequences:
            raise _Corrupt(
                f"{where}: {len(raw['sequences'])} sequences exceed max_sequences "
                f"{self.max_sequences}"
            )
        seqs: list[ActionSequence] = []
        for j, sraw in enumerate(raw["sequences"]):
            seq = _sequence_from(sraw, f"{where} sequence {j}", arrays, offsets)
            if seq.actions.shape[1] != action_dim:
                raise _Corrupt(
                    f"{where} sequence {j}: actions have width {seq.actions.shape[1]}, "
                    f"'action_dim' is {action_dim}"
                )
            same = next((i for i, s in enumerate(seqs) if s.same_actions(seq)), None)
            if same is not None:
                raise _Corrupt(f"{where}: sequences {same} and {j} hold the same actions")
            seqs.append(seq)
        try:
            entry = self.create(key, seqs[0], seqs[0].source, exposure=seqs[0].created)
        except ConfigurationError as exc:
            raise _Corrupt(f"{where}: {exc}") from None
        entry.sequences[:] = seqs


class _EntriesView(Sequence[Entry]):
    """A read-only view of a library's entry list."""

    __slots__ = ("_items",)

    def __init__(self, items: list[Entry]) -> None:
        self._items = items

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, slice):
            return tuple(self._items[index])
        return self._items[index]

    def __eq__(self, other: object) -> bool:
        if isinstance(other, _EntriesView):
            other = other._items
        if isinstance(other, (list, tuple)):
            return len(other) == len(self._items) and all(
                a is b for a, b in zip(self._items, other)
            )
        return NotImplemented

    def __hash__(self) -> int:
        return id(self)

    def __repr__(self) -> str:
        return f"<{len(self._items)} library entries>"


class _Corrupt(Exception):
    """Internal: a library document is inconsistent (turned into LibraryFileError)."""


#: Header fields of a library document (JSON file or npz ``meta``), all required.
_FIELDS = (
    "threshold", "metric", "key_dim", "action_dim", "max_sequences",
    "selection", "retention", "key_config", "entries",
)  # fmt: skip
#: Fields of a saved sequence (JSON files add ``actions``).
_SEQ_FIELDS = (
    "source", "created", "created_step", "uses", "successes", "recent_values", "dtype",
    "length",
)  # fmt: skip
_MAX_COUNT = 2**63 - 1  # counters and time stamps fit an int64


def _check_unknown(raw: dict[str, Any], valid: tuple[str, ...], where: str) -> None:
    """No fields beyond ``valid`` (a misspelt field is never silently ignored)."""
    unknown = [f for f in raw if f not in valid]
    if unknown:
        shown = ", ".join(f"{str(f)!r:.40}" for f in unknown[:5])
        raise _Corrupt(f"{where}: unknown field(s) {shown}; valid: {choices_text(valid)}")


def _check_header(doc: Any) -> None:
    """The document's format, version and the presence and type of its fields."""
    if not isinstance(doc, dict):
        raise _Corrupt("top level must be a JSON object")
    if doc.get("format") != LIBRARY_FORMAT:
        raise _Corrupt(f"format {doc.get('format')!r:.80}, expected {LIBRARY_FORMAT!r}")
    version = doc.get("version")
    if version != LIBRARY_VERSION or not isinstance(version, int) or isinstance(version, bool):
        raise _Corrupt(f"unsupported version {version!r:.80}, expected {LIBRARY_VERSION}")
    missing = [f for f in _FIELDS if f not in doc]
    if missing:
        raise _Corrupt(f"missing field(s) {', '.join(map(repr, missing))}")
    _check_unknown(doc, ("format", "version", *_FIELDS), "the top level")
    if isinstance(doc["threshold"], bool) or not isinstance(doc["threshold"], (int, float)):
        raise _Corrupt("'threshold' must be a number")
    for name in ("metric", "selection", "retention"):
        if not isinstance(doc[name], str):
            raise _Corrupt(f"'{name}' must be a string, got {doc[name]!r:.60}")
    if doc["key_config"] is not None and not isinstance(doc["key_config"], dict):
        raise _Corrupt("'key_config' must be an object or null")


def _check_key_config(config: dict[str, Any] | None, key_dim: int | None) -> None:
    """A key-builder ``key_config`` must be valid and able to form keys of ``key_dim``."""
    if not config or config.get("format") != KEY_BUILDER_FORMAT:
        return  # free-form: nothing to check against
    try:
        builder = KeyBuilder.from_key_config(config)
    except ConfigurationError as exc:
        raise _Corrupt(f"'key_config': {exc}") from None
    if key_dim is not None and not builder.accepts_key_dim(key_dim):
        raise _Corrupt(
            f"'key_dim' {key_dim} cannot be formed by 'key_config' (parts "
            f"{list(builder.parts)}, angle encoding {builder.angle_encoding!r})"
        )


def _check_npz_shapes(
    arrays: dict[str, NDArray[Any]], n_entries: int, key_dim: int, action_dim: int
) -> None:
    """The npz ``keys`` and ``actions_*`` arrays' dtypes and shapes against the meta."""
    keys = arrays["keys"]
    if keys.dtype != np.float64 or keys.shape != (n_entries, key_dim):
        raise _Corrupt(
            f"'keys' array has shape {keys.shape} and dtype {keys.dtype}, expected "
            f"({n_entries}, {key_dim}) float64"
        )
    for name, dtype in _ACTION_DTYPES.items():
        arr = arrays[f"actions_{name}"]
        if arr.dtype != dtype or arr.ndim != 2 or arr.shape[1] != action_dim:
            raise _Corrupt(
                f"'actions_{name}' array has shape {arr.shape} and dtype {arr.dtype}, "
                f"expected (*, {action_dim}) {name}"
            )


def _count(value: Any, where: str, name: str, *, minimum: int = 0) -> int:
    """A saved counter or time stamp: an integer in ``[minimum, 2**63)``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise _Corrupt(f"{where}: {name!r} must be an integer, got {value!r:.60}")
    if not minimum <= value <= _MAX_COUNT:
        raise _Corrupt(f"{where}: {name!r} must be in [{minimum}, 2**63), got {value!r:.30}")
    return int(value)


def _json_floats(value: Any, where: str) -> NDArray[np.float64]:
    if not isinstance(value, list) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    ):
        raise _Corrupt(f"{where} must be a list of numbers")
    try:
        out = np.array(value, dtype=np.float64)
    except OverflowError:  # an integer beyond the float range
        raise _Corrupt(f"{where}: a number is out of the float64 range") from None
    if not np.all(np.isfinite(out)):  # e.g. 1e999
        raise _Corrupt(f"{where}: numbers must be finite")
    return out


def _sequence_from(
    raw: Any,
    where: str,
    arrays: dict[str, NDArray[Any]] | None,
    offsets: dict[str, int],
) -> ActionSequence:
    if not isinstance(raw, dict):
        raise _Corrupt(f"{where} must be an object")
    need = _SEQ_FIELDS if arrays is not None else (*_SEQ_FIELDS, "actions")
    gone = [f for f in need if f not in raw]
    if gone:
        raise _Corrupt(f"{where}: missing field(s) {', '.join(map(repr, gone))}")
    _check_unknown(raw, need, where)
    dtype_name = raw["dtype"]
    if not isinstance(dtype_name, str) or dtype_name not in _ACTION_DTYPES:
        raise _Corrupt(
            f"{where}: dtype {dtype_name!r:.60}, expected {choices_text(_ACTION_DTYPES)}"
        )
    length = _count(raw["length"], where, "length", minimum=1)
    if arrays is None:
        actions = _json_actions(raw["actions"], where, dtype_name)
    else:
        arr = arrays[f"actions_{dtype_name}"]
        start = offsets[dtype_name]
        if start + length > arr.shape[0]:
            raise _Corrupt(f"{where}: 'actions_{dtype_name}' array too short")
        actions = arr[start : start + length]
        offsets[dtype_name] = start + length
    if actions.shape[0] != length:
        raise _Corrupt(f"{where}: {actions.shape[0]} actions, 'length' says {length}")
    if not isinstance(raw["source"], str) or not raw["source"]:
        raise _Corrupt(f"{where}: 'source' must be a non-empty string")
    created = _count(raw["created"], where, "created")
    step = raw["created_step"]
    step = None if step is None else _count(step, where, "created_step")
    uses = _count(raw["uses"], where, "uses")
    successes = _count(raw["successes"], where, "successes")
    if successes > uses:
        raise _Corrupt(f"{where}: 'successes' {successes} exceeds 'uses' {uses}")
    values = raw["recent_values"]
    if not isinstance(values, list) or len(values) > RECENT_VALUES:
        raise _Corrupt(f"{where}: 'recent_values' must be a list of at most {RECENT_VALUES}")
    recent = _json_floats(values, f"{where} recent_values")
    if not np.all(np.isfinite(recent)):
        raise _Corrupt(f"{where}: 'recent_values' must be finite")
    try:
        return ActionSequence(
            actions=actions, source=raw["source"], created=created, created_step=step,
            uses=uses, successes=successes, recent_values=[float(v) for v in values],
        )  # fmt: skip
    except ConfigurationError as exc:
        raise _Corrupt(f"{where}: {exc}") from None


def _json_actions(rows: Any, where: str, dtype_name: str) -> NDArray[np.floating[Any]]:
    """A JSON sequence's ``actions``: a rectangular list of rows, exact in ``dtype_name``."""
    if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
        raise _Corrupt(f"{where}: 'actions' must be a list of lists")
    flat = [_json_floats(r, f"{where} actions") for r in rows]
    if len({r.shape for r in flat}) > 1:
        raise _Corrupt(f"{where}: ragged 'actions'")
    wide = np.array(flat, dtype=np.float64)
    if not np.all(np.isfinite(wide)):
        raise _Corrupt(f"{where}: 'actions' must be finite")
    with np.errstate(over="ignore", invalid="ignore"):
        actions = wide.astype(_ACTION_DTYPES[dtype_name])
        if np.any(actions.astype(np.float64) != wide):
            raise _Corrupt(f"{where}: 'actions' not representable as {dtype_name}")
    return actions
