"""Tests of the correspondence library (report 5.1): lookup, the four procedures, files."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from alice_gym.alice.library import (
    LIBRARY_FORMAT,
    RECENT_VALUES,
    ActionSequence,
    CorrespondenceLibrary,
)
from alice_gym.core.errors import ConfigurationError, InputError, LibraryFileError

METRIC_NAMES = ("euclidean", "manhattan", "chebyshev")


def brute_force(keys: list[np.ndarray], q: np.ndarray, threshold: float, metric: str) -> int | None:
    """Reference: scan every key; nearest within threshold, ties -> lowest id."""
    best, best_d = None, math.inf
    for i, k in enumerate(keys):
        diff = np.asarray(k, dtype=np.float64) - q
        if metric == "euclidean":
            d = float(np.sqrt(np.sum(diff * diff)))
        elif metric == "manhattan":
            d = float(np.sum(np.abs(diff)))
        else:
            d = float(np.max(np.abs(diff)))
        if d <= threshold and d < best_d:
            best, best_d = i, d
    return best


def brute_force_many(keys: np.ndarray, queries: np.ndarray, threshold: float, metric: str):
    """Vectorised reference (same per-row formula as :func:`brute_force`)."""
    out = []
    for q in queries:
        diff = keys - q
        if metric == "euclidean":
            d = np.sqrt(np.sum(diff * diff, axis=1))
        elif metric == "manhattan":
            d = np.sum(np.abs(diff), axis=1)
        else:
            d = np.max(np.abs(diff), axis=1)
        ok = np.flatnonzero(d <= threshold)
        out.append(None if ok.size == 0 else int(ok[d[ok] == d[ok].min()].min()))
    return out


class SmallBufferLibrary(CorrespondenceLibrary):
    """Rebuilds its KD-tree after very few inserts, to exercise tree + buffer."""

    _BUFFER_MIN = 2
    _TREE_MIN = 0


def act(*rows: float | list[float]) -> np.ndarray:
    return np.array([r if isinstance(r, list) else [r, 0.0] for r in rows], dtype=np.float64)


# ------------------------------------------------------------------ lookup


grid_value = st.integers(-3, 3).map(lambda i: i * 0.5)


@st.composite
def lookup_scenarios(draw: st.DrawFn) -> tuple[int, str, float, list[tuple[str, np.ndarray]]]:
    dim = draw(st.integers(1, 4))
    metric = draw(st.sampled_from(METRIC_NAMES))
    grid = draw(st.booleans())
    if grid:  # many exact ties and exact boundary distances
        coord = grid_value
        threshold = draw(st.sampled_from([0.0, 0.5, 0.75, 1.0, 1.5]))
    else:
        coord = st.floats(-2, 2, allow_nan=False, allow_infinity=False)
        threshold = draw(st.floats(0, 2, allow_nan=False, allow_infinity=False))
    vec = st.lists(coord, min_size=dim, max_size=dim).map(np.array)
    ops = draw(
        st.lists(st.tuples(st.sampled_from(["insert", "insert", "lookup"]), vec), max_size=60)
    )
    return dim, metric, threshold, ops


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lookup_scenarios(), st.booleans())
def test_lookup_equals_brute_force_with_interleaved_inserts(scenario, small_buffer) -> None:
    dim, metric, threshold, ops = scenario
    cls = SmallBufferLibrary if small_buffer else CorrespondenceLibrary
    lib = cls(threshold, metric=metric)
    keys: list[np.ndarray] = []
    for op, key in ops:
        if op == "insert":
            entry = lib.create(key, act(0.0))
            assert entry.id == len(keys)
            keys.append(key)
        else:
            expected = brute_force(keys, key, threshold, metric)
            got = lib.lookup(key)
            assert (None if got is None else got.id) == expected
    # and a final batch lookup of every key and some shifted ones
    if keys:
        queries = np.array(keys + [k + 0.25 for k in keys])
        many = lib.lookup_many(queries)
        ids, dists = lib.nearest_ids(queries)
        for q, entry, i in zip(queries, many, ids):
            expected = brute_force(keys, q, threshold, metric)
            assert (None if entry is None else entry.id) == expected
            assert (-1 if expected is None else expected) == i
        assert np.all(np.isfinite(dists[ids >= 0])) and np.all(np.isinf(dists[ids < 0]))


@pytest.mark.parametrize("metric", METRIC_NAMES)
def test_lookup_equals_brute_force_large_random_12d(metric: str) -> None:
    rng = np.random.default_rng(1)
    keys = rng.random((1500, 12))
    lib = CorrespondenceLibrary(0.35, metric=metric)
    for k in keys[:1000]:
        lib.create(k, act(0.0))
    queries = np.concatenate([keys[rng.integers(0, 1000, 150)] + rng.normal(0, 0.03, (150, 12)),
                              rng.random((150, 12))])  # fmt: skip
    exp_first = brute_force_many(keys[:1000], queries, 0.35, metric)
    assert [None if e is None else e.id for e in map(lib.lookup, queries)] == exp_first
    for q, exp in zip(queries[:20], exp_first):  # the two references agree
        assert brute_force(list(keys[:1000]), q, 0.35, metric) == exp
    for k in keys[1000:]:  # now the tree is built and 500 keys wait in the buffer or not
        lib.create(k, act(0.0))
    ids, _ = lib.nearest_ids(queries)
    exp_ids = brute_force_many(keys, queries, 0.35, metric)
    assert [None if e is None else e.id for e in map(lib.lookup, queries)] == exp_ids
    assert [None if i < 0 else int(i) for i in ids] == exp_ids
    assert sum(e is not None for e in exp_ids) > 50  # the test exercises hits


def test_ties_break_to_lowest_id_and_threshold_is_inclusive() -> None:
    lib = SmallBufferLibrary(0.5)
    lib.create([1.0, 0.0], act(0.0))  # id 0
    lib.create([-1.0, 0.0], act(0.0))  # id 1
    lib.create([0.0, 0.0], act(0.0))  # id 2
    lib.create([0.0, 0.0], act(1.0))  # id 3, duplicate key of id 2
    assert lib.lookup([0.0, 0.0]).id == 2
    assert lib.lookup([0.5, 0.0]).id == 0 or lib.lookup([0.5, 0.0]).id == 2
    # 0.5 is equidistant from ids 0 and 2 (both exactly 0.5): lowest id wins
    assert lib.lookup([0.5, 0.0]).id == 0
    assert lib.lookup([0.0, 0.5]).id == 2  # exactly at the threshold matches
    assert lib.lookup([0.0, 0.5000001]) is None
    exact = CorrespondenceLibrary(0.0)
    exact.create([0.25, 0.5], act(0.0))
    assert exact.lookup([0.25, 0.5]).id == 0
    assert exact.lookup([0.25, np.nextafter(0.5, 1.0)]) is None


def test_lookup_on_empty_library_and_key_dimension_fixed_by_first_key() -> None:
    lib = CorrespondenceLibrary(0.1)
    assert lib.lookup([0.0, 0.0, 0.0]) is None
    assert lib.lookup_many(np.zeros((2, 3))) == [None, None]
    lib.create([0.0, 0.0, 0.0], act(0.0))
    assert lib.key_dim == 3
    with pytest.raises(ConfigurationError, match="dimension 2, expected 3") as info:
        lib.lookup([0.0, 0.0])
    assert info.value.argument == "key"
    with pytest.raises(ConfigurationError):
        lib.create([0.0, 0.0], act(0.0))


@pytest.mark.parametrize(
    "bad, message",
    [
        ([[0.0, 1.0]], "1-D"),
        ([], "1-D"),
        ([0.0, float("nan")], "NaN"),
        ([0.0, float("inf")], "NaN or infinity"),
        (["a", "b"], "numeric"),
    ],
)
def test_invalid_keys_are_rejected_naming_the_argument(bad, message) -> None:
    lib = CorrespondenceLibrary(0.1, key_dim=2)
    with pytest.raises(InputError, match=message) as info:
        lib.lookup(bad)
    assert info.value.argument == "key"
    with pytest.raises(ConfigurationError, match=message):
        lib.create(bad, act(0.0))


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        ({"threshold": -0.1}, "threshold"),
        ({"threshold": float("inf")}, "threshold"),
        ({"threshold": float("nan")}, "threshold"),
        ({"metric": "cosine"}, "metric"),
        ({"selection": "longest"}, "selection"),
        ({"retention": "newest"}, "retention"),
        ({"max_sequences": 0}, "max_sequences"),
        ({"key_dim": 0}, "key_dim"),
        ({"key_config": {"x": object()}}, "key_config"),
    ],
)
def test_invalid_constructor_arguments(kwargs, argument) -> None:
    with pytest.raises(ConfigurationError) as info:
        CorrespondenceLibrary(**kwargs)
    assert info.value.argument == argument


def test_unknown_metric_lists_choices() -> None:
    with pytest.raises(ConfigurationError, match="'euclidean', 'manhattan' or 'chebyshev'"):
        CorrespondenceLibrary(metric="cosine")


# -------------------------------------------------------------- procedures


def test_create_copies_inputs_and_records_provenance() -> None:
    lib = CorrespondenceLibrary(0.1)
    key = np.array([0.1, 0.2])
    actions = np.array([[1.0, 2.0], [3.0, 4.0]], dtype=np.float32)
    entry = lib.create(key, actions, "analytic", exposure=7)
    key[0] = 99.0
    actions[0, 0] = 99.0
    assert entry.key.tolist() == [0.1, 0.2] and lib.keys()[0].tolist() == [0.1, 0.2]
    seq = entry.sequences[0]
    assert seq.actions.dtype == np.float32 and seq.actions[0, 0] == 1.0
    assert (seq.source, seq.created, seq.uses, seq.successes, seq.recent_values) == (
        "analytic", 7, 0, 0, []
    )  # fmt: skip
    assert not seq.actions.flags.writeable and not entry.key.flags.writeable
    assert len(lib) == 1 and list(lib) == [entry] and lib.entries == (entry,)
    assert not hasattr(lib.entries, "append") and lib.entries[0] is entry
    assert lib.lookup([0.1, 0.2]) is entry
    assert lib.action_dim == 2
    with pytest.raises(ConfigurationError) as info:
        lib.create([0.5, 0.5], np.zeros((1, 3)))
    assert info.value.argument == "action_sequence"
    for bad in (np.zeros((0, 2)), np.zeros(2), np.array([[np.nan, 0.0]])):
        with pytest.raises(ConfigurationError):
            lib.create([0.5, 0.5], bad)


def _entry_with_sequences(lib: CorrespondenceLibrary) -> object:
    entry = lib.create([0.0], act(1.0, 1.0, 1.0), "analytic", exposure=0)  # 3 actions
    lib.modify(entry, act(2.0, 2.0), "random", exposure=1)  # 2 actions
    lib.modify(entry, act(3.0, 3.0), "random", exposure=2)  # 2 actions, newer
    lib.modify(entry, act(4.0, 4.0, 4.0, 4.0), "random", exposure=3)  # 4 actions
    return entry


def test_use_shortest_breaks_ties_by_oldest() -> None:
    lib = CorrespondenceLibrary(0.1)
    entry = _entry_with_sequences(lib)
    chosen = lib.use(entry, "shortest")
    assert chosen is entry.sequences[1] and chosen.created == 1
    assert lib.use(entry) is chosen  # the library default is "shortest"


def test_use_best_recent_tries_unvalued_first_then_lowest_mean() -> None:
    lib = CorrespondenceLibrary(0.1)
    entry = _entry_with_sequences(lib)
    s = entry.sequences
    lib.record_use(entry, 0, 0.5, True)
    lib.record_use(entry, 1, 0.2, True)
    lib.record_use(entry, 1, 0.4, True)  # mean 0.3
    lib.record_use(entry, 2, 0.9, False)
    assert lib.use(entry, "best_recent") is s[3]  # never valued: tried first
    lib.record_use(entry, 3, 0.35, True)
    assert lib.use(entry, "best_recent") is s[1]  # lowest mean 0.3
    lib.record_use(entry, s[0], 0.0, True)  # seq 0 mean 0.25 now
    assert lib.use(entry, "best_recent") is s[0]


def test_use_most_used_and_random() -> None:
    lib = CorrespondenceLibrary(0.1)
    entry = _entry_with_sequences(lib)
    s = entry.sequences
    assert lib.use(entry, "most_used") is s[0]  # nobody used: oldest
    for _ in range(3):
        lib.record_use(entry, 2, 0.1, False)
    lib.record_use(entry, 1, 0.1, True)
    assert lib.use(entry, "most_used") is s[2]
    picks = [lib.use(entry, "random", rng=np.random.default_rng(seed)) for seed in range(60)]
    assert {id(p) for p in picks} == {id(x) for x in s}
    again = [lib.use(entry, "random", rng=np.random.default_rng(seed)) for seed in range(60)]
    assert [id(p) for p in picks] == [id(p) for p in again]
    assert lib.use(entry, "random", rng=3) is lib.use(entry, "random", rng=3)


def test_use_unknown_criterion_lists_choices() -> None:
    lib = CorrespondenceLibrary(0.1)
    entry = lib.create([0.0], act(0.0))
    with pytest.raises(ConfigurationError, match="'shortest', 'best_recent', 'most_used' or") as i:
        lib.use(entry, "longest")
    assert i.value.argument == "criterion"
    other = CorrespondenceLibrary(0.1).create([0.0], act(0.0))
    with pytest.raises(ConfigurationError, match="not an entry of this library"):
        lib.use(other)


def test_record_use_statistics_are_bounded() -> None:
    lib = CorrespondenceLibrary(0.1)
    entry = lib.create([0.0], act(0.0))
    for i in range(RECENT_VALUES + 3):
        lib.record_use(entry, 0, float(i), i % 2 == 0)
    seq = entry.sequences[0]
    assert seq.uses == RECENT_VALUES + 3 and seq.successes == (RECENT_VALUES + 4) // 2
    assert seq.recent_values == [float(i) for i in range(3, RECENT_VALUES + 3)]
    with pytest.raises(ConfigurationError):
        lib.record_use(entry, 1, 0.0, True)
    with pytest.raises(ConfigurationError):
        lib.record_use(entry, 0, float("nan"), True)


def test_modify_needs_a_better_value_and_rejects_duplicates() -> None:
    lib = CorrespondenceLibrary(0.1)
    entry = lib.create([0.0], act(1.0), "random", value=0.5)
    assert not lib.modify(entry, act(2.0), "random_search", value=0.5, incumbent_value=0.5)
    assert not lib.modify(entry, act(2.0), "random_search", value=0.7, incumbent_value=0.5)
    assert len(entry.sequences) == 1
    assert lib.modify(entry, act(2.0), "random_search", exposure=4, value=0.3, incumbent_value=0.5)
    new = entry.sequences[-1]
    assert (new.source, new.created, new.recent_values) == ("random_search", 4, [0.3])
    assert not lib.modify(entry, act(2.0), "sb3")  # exact duplicate
    assert lib.modify(entry, act(2.0, 2.0), "sb3")  # no values: the caller judged it better
    assert len(entry.sequences) == 3


def test_modify_keeps_new_sequence_and_drops_worst_when_full() -> None:
    lib = CorrespondenceLibrary(0.1, max_sequences=3, retention="best")
    entry = lib.create([0.0], act(1.0), value=0.5)
    lib.modify(entry, act(2.0), "g", value=0.2)
    lib.modify(entry, act(3.0), "g", value=0.9)
    assert lib.modify(entry, act(4.0, 4.0), "g", value=0.95)  # kept although worst by value
    firsts = sorted(float(s.actions[0, 0]) for s in entry.sequences)
    assert firsts == [1.0, 2.0, 4.0]  # the 0.9 one was dropped
    short = CorrespondenceLibrary(0.1, max_sequences=2, retention="shortest")
    e2 = short.create([0.0], act(1.0, 1.0, 1.0))
    short.modify(e2, act(2.0), "g")
    assert short.modify(e2, act(3.0, 3.0), "g")
    assert sorted(s.length for s in e2.sequences) == [1, 2]  # the 3-long one was dropped


def test_add_from_history_shortest_keeps_only_the_shortest() -> None:
    lib = CorrespondenceLibrary(0.1)
    entry = lib.create([0.0], act(1.0, 1.0, 1.0), "analytic")
    assert not lib.add_from_history(entry, act(5.0, 5.0, 5.0, 5.0), keep=1)  # longer
    assert not lib.add_from_history(entry, act(1.0, 1.0, 1.0), keep=1)  # duplicate
    assert lib.add_from_history(entry, act(6.0, 6.0), exposure=3, keep=1)
    assert len(entry.sequences) == 1
    seq = entry.sequences[0]
    assert (seq.source, seq.created, seq.length) == ("history", 3, 2)
    assert not lib.add_from_history(entry, act(7.0, 7.0), keep=1)  # equal length: no gain


def test_add_from_history_best_keeps_top_k() -> None:
    lib = CorrespondenceLibrary(0.1, max_sequences=5)
    entry = lib.create([0.0], act(0.0), "analytic", value=0.5)
    for i, v in enumerate([0.9, 0.1, 0.4, 0.8, 0.3, 0.2]):
        lib.add_from_history(entry, act(float(i + 1)), retention="best", value=v, keep=3)
    values = sorted(s.recent_values[0] for s in entry.sequences)
    assert values == [0.1, 0.2, 0.3]
    assert not lib.add_from_history(entry, act(9.0), retention="best", value=0.3, keep=3)
    with pytest.raises(ConfigurationError, match="required"):
        lib.add_from_history(entry, act(9.0), retention="best")
    with pytest.raises(ConfigurationError, match="'shortest' or 'best'"):
        lib.add_from_history(entry, act(9.0), retention="newest")


# ------------------------------------------------------------- persistence


def _rich_library() -> CorrespondenceLibrary:
    lib = CorrespondenceLibrary(
        0.1 + 0.2, metric="chebyshev", max_sequences=4, selection="best_recent",
        key_config={"parts": ["model_effect"], "angle_scale": 0.05},
    )  # fmt: skip
    # (the largest key component allowed, MAX_KEY_VALUE; beyond it distances could overflow)
    special = [0.0, -0.0, 5e-324, 1 / 3, 1e9, -2.5e-310, math.pi]
    e0 = lib.create(special, np.array([[0.1, 1 / 3], [-0.0, 5e-324]]), "analytic", exposure=2)
    lib.modify(e0, np.array([[0.1, 0.7]], dtype=np.float32), "sb3", exposure=3, value=0.25)
    lib.record_use(e0, 1, 1 / 7, True)
    rng = np.random.default_rng(5)
    for i in range(30):
        e = lib.create(rng.standard_normal(7), rng.standard_normal((3, 2)), "random", exposure=i)
        lib.add_from_history(e, rng.standard_normal((1, 2)).astype(np.float32), exposure=i)
    return lib


def _assert_identical(a: CorrespondenceLibrary, b: CorrespondenceLibrary) -> None:
    assert (a.threshold, a.metric, a.key_dim, a.action_dim, a.max_sequences) == (
        b.threshold, b.metric, b.key_dim, b.action_dim, b.max_sequences
    )  # fmt: skip
    assert (a.selection, a.retention, a.key_config) == (b.selection, b.retention, b.key_config)
    assert a.keys().tobytes() == b.keys().tobytes()
    assert len(a) == len(b)
    for ea, eb in zip(a, b):
        assert ea.id == eb.id and ea.key.tobytes() == eb.key.tobytes()
        assert len(ea.sequences) == len(eb.sequences)
        for sa, sb in zip(ea.sequences, eb.sequences):
            assert sa.actions.dtype == sb.actions.dtype and sa.actions.shape == sb.actions.shape
            assert sa.actions.tobytes() == sb.actions.tobytes()
            assert (sa.source, sa.created, sa.created_step, sa.uses, sa.successes) == (
                sb.source, sb.created, sb.created_step, sb.uses, sb.successes
            )  # fmt: skip
            assert np.array(sa.recent_values).tobytes() == np.array(sb.recent_values).tobytes()


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_round_trip_is_exact(tmp_path: Path, suffix: str) -> None:
    lib = _rich_library()
    path = tmp_path / f"lib{suffix}"
    lib.save(path)
    loaded = CorrespondenceLibrary.load(path)
    _assert_identical(lib, loaded)
    assert math.copysign(1.0, loaded[0].key[1]) == -1.0  # -0.0 survived
    for e in lib:
        assert loaded.lookup(e.key).id == lib.lookup(e.key).id
    # and a second round trip through the other format
    other = tmp_path / ("again.npz" if suffix == ".json" else "again.json")
    loaded.save(other)
    _assert_identical(lib, CorrespondenceLibrary.load(other))


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_round_trip_of_empty_library(tmp_path: Path, suffix: str) -> None:
    lib = CorrespondenceLibrary(0.2, key_dim=4)
    lib.save(tmp_path / f"e{suffix}")
    loaded = CorrespondenceLibrary.load(tmp_path / f"e{suffix}")
    assert len(loaded) == 0 and loaded.key_dim == 4 and loaded.threshold == 0.2


def test_json_file_has_format_and_version(tmp_path: Path) -> None:
    path = tmp_path / "lib.json"
    _rich_library().save(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == LIBRARY_FORMAT and doc["version"] == 1
    assert doc["key_config"]["angle_scale"] == 0.05 and doc["metric"] == "chebyshev"


def test_save_rejects_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="'.json' or '.npz'"):
        CorrespondenceLibrary().save(tmp_path / "lib.pkl")
    with pytest.raises(LibraryFileError, match="lib.pkl"):
        CorrespondenceLibrary.load(tmp_path / "lib.pkl")


def _json_doc(tmp_path: Path) -> dict:
    path = tmp_path / "src.json"
    _rich_library().save(path)
    return json.loads(path.read_text())


def _mutations() -> list[tuple[str, object]]:
    def drop(*keys):
        def f(doc):
            target = doc
            for k in keys[:-1]:
                target = target[k]
            del target[keys[-1]]

        return f

    def setv(value, *keys):
        def f(doc):
            target = doc
            for k in keys[:-1]:
                target = target[k]
            target[keys[-1]] = value

        return f

    return [
        ("wrong format", setv("alice-gym/recipe", "format")),
        ("version mismatch", setv(2, "version")),
        ("version missing", drop("version")),
        ("missing threshold", drop("threshold")),
        ("missing entries", drop("entries")),
        ("missing key", drop("entries", 0, "key")),
        ("missing actions", drop("entries", 0, "sequences", 0, "actions")),
        ("wrong id", setv(5, "entries", 1, "id")),
        ("bad threshold", setv(-1.0, "threshold")),
        ("bad metric", setv("cosine", "metric")),
        ("key wrong length", setv([0.0], "entries", 0, "key")),
        ("key not numbers", setv(["a"] * 7, "entries", 0, "key")),
        ("ragged actions", setv([[0.0, 1.0], [2.0]], "entries", 0, "sequences", 0, "actions")),
        ("length mismatch", setv(9, "entries", 0, "sequences", 0, "length")),
        ("bad dtype", setv("int8", "entries", 0, "sequences", 0, "dtype")),
        ("empty sequences", setv([], "entries", 0, "sequences")),
        ("negative uses", setv(-1, "entries", 0, "sequences", 0, "uses")),
    ]


@pytest.mark.parametrize("name, mutate", _mutations(), ids=[m[0] for m in _mutations()])
def test_corrupt_json_fields_raise_library_file_error(tmp_path: Path, name, mutate) -> None:
    doc = _json_doc(tmp_path)
    mutate(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(LibraryFileError) as info:
        CorrespondenceLibrary.load(path)
    assert info.value.path == str(path) and str(path) in str(info.value)


@pytest.mark.parametrize(
    "content",
    [b"", b"{", b'{"format": "alice-gym/library", "vers', b"not json", b"[1, 2]", b"\xff\xfe\x00"],
    ids=["empty", "brace", "truncated", "garbage", "list", "binary"],
)
def test_invalid_json_raises_library_file_error(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(LibraryFileError, match="bad.json"):
        CorrespondenceLibrary.load(path)


def test_truncated_files_raise_library_file_error(tmp_path: Path) -> None:
    for suffix in (".json", ".npz"):
        good = tmp_path / f"good{suffix}"
        _rich_library().save(good)
        data = good.read_bytes()
        for cut in (len(data) // 3, len(data) - 10):
            bad = tmp_path / f"cut{suffix}"
            bad.write_bytes(data[:cut])
            with pytest.raises(LibraryFileError, match=f"cut{suffix}"):
                CorrespondenceLibrary.load(bad)


def test_missing_file_raises_library_file_error(tmp_path: Path) -> None:
    for suffix in (".json", ".npz"):
        with pytest.raises(LibraryFileError, match="no such file") as info:
            CorrespondenceLibrary.load(tmp_path / f"absent{suffix}")
        assert info.value.path.endswith(f"absent{suffix}")


def _npz_arrays(tmp_path: Path) -> dict[str, np.ndarray]:
    path = tmp_path / "src.npz"
    _rich_library().save(path)
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize(
    "edit",
    ["drop_keys", "extra_array", "keys_float32", "keys_wrong_shape", "actions_short",
     "actions_extra_rows", "actions_wrong_width", "meta_not_string", "meta_bad_json",
     "meta_wrong_format", "meta_version"],
)  # fmt: skip
def test_npz_with_wrong_arrays_raises_library_file_error(tmp_path: Path, edit: str) -> None:
    arrays = _npz_arrays(tmp_path)
    meta = json.loads(str(arrays["meta"]))
    if edit == "drop_keys":
        del arrays["keys"]
    elif edit == "extra_array":
        arrays["junk"] = np.zeros(3)
    elif edit == "keys_float32":
        with np.errstate(over="ignore"):
            arrays["keys"] = arrays["keys"].astype(np.float32)
    elif edit == "keys_wrong_shape":
        arrays["keys"] = arrays["keys"][:-1]
    elif edit == "actions_short":
        arrays["actions_float64"] = arrays["actions_float64"][:-2]
    elif edit == "actions_extra_rows":
        arrays["actions_float32"] = np.concatenate([arrays["actions_float32"]] * 2)
    elif edit == "actions_wrong_width":
        arrays["actions_float64"] = np.zeros((arrays["actions_float64"].shape[0], 3))
    elif edit == "meta_not_string":
        arrays["meta"] = np.zeros(2)
    elif edit == "meta_bad_json":
        arrays["meta"] = np.array(str(arrays["meta"])[:-5])
    elif edit == "meta_wrong_format":
        meta["format"] = "something-else"
        arrays["meta"] = np.array(json.dumps(meta))
    elif edit == "meta_version":
        meta["version"] = 99
        arrays["meta"] = np.array(json.dumps(meta))
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(LibraryFileError, match="bad.npz"):
        CorrespondenceLibrary.load(path)


def test_npz_with_object_array_is_not_unpickled(tmp_path: Path) -> None:
    arrays = _npz_arrays(tmp_path)
    arrays["meta"] = np.array([{"format": LIBRARY_FORMAT}], dtype=object)
    path = tmp_path / "pickled.npz"
    np.savez(path, **arrays)
    with pytest.raises(LibraryFileError, match="pickled.npz"):
        CorrespondenceLibrary.load(path)


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_failed_save_leaves_existing_file_intact(tmp_path, monkeypatch, suffix) -> None:
    path = tmp_path / f"lib{suffix}"
    small = CorrespondenceLibrary(0.1)
    small.create([1.0], act(1.0))
    small.save(path)
    before = path.read_bytes()

    import alice_gym.core.io

    def failing_replace(*args, **kwargs):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(alice_gym.core.io.os, "replace", failing_replace)
    with pytest.raises(OSError, match="simulated"):
        _rich_library().save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == [path.name]  # no temporary file left behind
    assert len(CorrespondenceLibrary.load(path)) == 1


def test_failed_npz_write_midway_leaves_existing_file_intact(tmp_path, monkeypatch) -> None:
    path = tmp_path / "lib.npz"
    small = CorrespondenceLibrary(0.1)
    small.create([1.0], act(1.0))
    small.save(path)
    before = path.read_bytes()

    def half_savez(handle, **arrays):
        handle.write(b"PK\x03\x04 partial zip")
        raise RuntimeError("crash while writing (simulated)")

    monkeypatch.setattr(np, "savez", half_savez)
    with pytest.raises(RuntimeError, match="simulated"):
        _rich_library().save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == [path.name]


def test_action_sequence_validation_and_same_actions() -> None:
    seq = ActionSequence(np.array([[1.0, 2.0]]), "random", 0)
    assert seq.same_actions(np.array([[1.0, 2.0]], dtype=np.float32))
    assert not seq.same_actions(np.array([[1.0, 2.0], [1.0, 2.0]]))
    assert seq.length == 1 and seq.mean_recent is None
    with pytest.raises(ConfigurationError):
        ActionSequence(np.array([[1.0]]), "", 0)
    with pytest.raises(ConfigurationError):
        ActionSequence(np.array([[1.0]]), "x", 0, uses=-1)


def test_keys_beyond_max_key_value_are_refused(tmp_path: Path) -> None:
    lib = CorrespondenceLibrary(0.1)
    with pytest.raises(ConfigurationError, match="beyond"):
        lib.create([1e308, 0.0], [[0.0]])
    good = CorrespondenceLibrary(0.1)
    good.create([1.0, 0.0], [[0.0]])
    path = tmp_path / "lib.json"
    good.save(path)
    doc = json.loads(path.read_text())
    doc["entries"][0]["key"] = [1e308, 0.0]
    path.write_text(json.dumps(doc))
    with pytest.raises(LibraryFileError, match="beyond") as info:
        CorrespondenceLibrary.load(path)
    assert "lib.json" in str(info.value)
