"""Bad library files: every one is a LibraryFileError naming the file.

Table-driven bad inputs through :meth:`CorrespondenceLibrary.load` for the JSON
and the npz format, bounded reading (huge headers, zip bombs) and Hypothesis
fuzzing: for any bytes, and for mutations of a valid saved file, the result is a
valid library or an :class:`~alice_gym.core.errors.AliceGymError`, in bounded time
and memory.
"""

from __future__ import annotations

import copy
import io
import json
import math
import re
import struct
import time
import tracemalloc
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import json_paths
from strategies import json_values as shared_json_values

from alice_gym.alice.keys import KeyBuilder
from alice_gym.alice.library import ActionSequence, CorrespondenceLibrary
from alice_gym.core.errors import AliceGymError, ConfigurationError, LibraryFileError
from alice_gym.core.io import MAX_JSON_DEPTH

# ------------------------------------------------------------------ fixtures


def _library() -> CorrespondenceLibrary:
    """A small library with every feature: two dtypes, counters, a key-builder config."""
    config = {**KeyBuilder(("model_effect",), angle_scale=0.05).to_dict(), "effect_frame": "world"}
    lib = CorrespondenceLibrary(0.25, metric="manhattan", max_sequences=3, key_config=config)
    rng = np.random.default_rng(3)
    for i in range(3):
        e = lib.create(rng.standard_normal(8), rng.standard_normal((2 + i, 2)), "analytic",
                       exposure=i, value=0.5 * i, created_step=10 * i)  # fmt: skip
        lib.modify(e, rng.standard_normal((1, 2)).astype(np.float32), "sb3", exposure=i + 1)
        lib.record_use(e, 0, 0.125, True)
        lib.record_use(e, 0, 0.25, False)
    return lib


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """The bytes of the small library saved in each format."""
    folder = tmp_path_factory.mktemp("saved")
    out = {}
    for suffix in (".json", ".npz"):
        _library().save(folder / f"lib{suffix}")
        out[suffix] = (folder / f"lib{suffix}").read_bytes()
    return out


def _doc(saved: dict[str, bytes]) -> dict[str, Any]:
    return json.loads(saved[".json"])


def _npz_members(saved: dict[str, bytes]) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(saved[".npz"]), allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _load_error(path: Path) -> LibraryFileError:
    with pytest.raises(LibraryFileError) as info:
        CorrespondenceLibrary.load(path)
    assert info.value.path == str(path) and str(path) in str(info.value)
    assert "\n" not in str(info.value)
    return info.value


def test_round_trip_of_the_fixture_still_works(tmp_path: Path, saved) -> None:
    for suffix, data in saved.items():
        path = tmp_path / f"again{suffix}"
        path.write_bytes(data)
        lib = CorrespondenceLibrary.load(path)
        assert len(lib) == 3 and lib.key_dim == 8 and lib.action_dim == 2
        assert [s.uses for s in lib[2].sequences] == [2, 0]
        assert lib.key_config["effect_frame"] == "world"


# ------------------------------------------------------- JSON: bad inputs


def _set(value: Any, *keys: Any) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        target = doc
        for k in keys[:-1]:
            target = target[k]
        target[keys[-1]] = value

    return mutate


SEQ = ("entries", 0, "sequences", 0)
JSON_DOC_CASES: list[tuple[str, Callable[[dict], None], str]] = [
    ("successes over uses", _set(9, *SEQ, "successes"), "'successes' 9 exceeds 'uses' 2"),
    ("negative successes", _set(-1, *SEQ, "successes"), "'successes' must be in"),
    ("float uses", _set(1.5, *SEQ, "uses"), "'uses' must be an integer"),
    ("bool uses", _set(True, *SEQ, "uses"), "'uses' must be an integer"),
    ("huge uses", _set(10**30, *SEQ, "uses"), r"'uses' must be in \[0, 2\*\*63\)"),
    ("negative created", _set(-3, *SEQ, "created"), "'created' must be in"),
    ("negative created_step", _set(-1, *SEQ, "created_step"), "'created_step' must be in"),
    ("string created_step", _set("7", *SEQ, "created_step"), "'created_step' must be an integer"),
    ("recent value string", _set(["0.5"], *SEQ, "recent_values"), "recent_values must be a list"),
    ("recent value huge int", _set([10**400], *SEQ, "recent_values"), "float64 range"),
    ("too many recent values", _set([0.0] * 6, *SEQ, "recent_values"), "at most 5"),
    ("recent values not list", _set(0.5, *SEQ, "recent_values"), "'recent_values' must be a list"),
    ("empty source", _set("", *SEQ, "source"), "'source' must be a non-empty string"),
    ("zero length", _set(0, *SEQ, "length"), "'length' must be in"),
    ("dtype not string", _set(["float32"], *SEQ, "dtype"), "dtype"),
    ("action width differs", _set([[1.0, 2.0, 3.0]] * 4, "entries", 2, "sequences", 0, "actions"),
     "width 3"),
    ("actions wider than float32", _set([[1e300, 0.0]], "entries", 0, "sequences", 1, "actions"),
     "not representable as float32"),
    ("duplicate sequences", lambda d: d["entries"][1]["sequences"].append(
        copy.deepcopy(d["entries"][1]["sequences"][0])), "hold the same actions"),
    ("too many sequences", lambda d: d["entries"][1]["sequences"].extend(
        [dict(d["entries"][1]["sequences"][0], actions=[[float(i), 0.5]], length=1)
         for i in range(3)]), "exceed max_sequences 3"),
    ("key wrong length", _set([0.0] * 3, "entries", 1, "key"), "entry 1: argument 'key'"),
    ("key huge int", _set([10**400] * 8, "entries", 1, "key"), "float64 range"),
    ("version true", _set(True, "version"), "unsupported version True"),
    ("threshold huge int", _set(10**400, "threshold"), "threshold"),
    ("threshold string", _set("0.1", "threshold"), "'threshold' must be a number"),
    ("metric list", _set(["euclidean"], "metric"), "'metric' must be a string"),
    ("key_dim float", _set(8.0, "key_dim"), "key_dim"),
    ("key_dim beyond limit", _set(2**40, "key_dim"), "key_dim"),
    ("key_config list", _set([1], "key_config"), "'key_config' must be an object"),
    ("key_dim against key_config", lambda d: (d.update(key_dim=6), [
        e.update(key=e["key"][:6]) for e in d["entries"]]), "'key_dim' 6 cannot be formed"),
    ("key_config unknown part", _set(["bogus"], "key_config", "parts"), "unknown key part"),
    ("key_config bad effect frame", _set("auto", "key_config", "effect_frame"),
     "unknown effect_frame 'auto'"),
    ("key_config weights list", _set([2.0], "key_config", "weights"), "weights"),
    ("key_config scale bool", _set(True, "key_config", "angle_scale"), "angle_scale"),
    ("selection unknown", _set("best", "selection"), "unknown criterion 'best'"),
    # a misspelt or foreign field is never silently ignored; versions and ids are integers
    ("unknown top-level field", lambda d: d.update(treshold=0.5), "unknown field.*'treshold'"),
    ("unknown entry field", lambda d: d["entries"][0].update(hits=3),
     "entry 0: unknown field.*'hits'"),
    ("unknown sequence field", lambda d: d["entries"][0]["sequences"][0].update(use=3),
     "entry 0 sequence 0: unknown field.*'use'"),
    ("version float", _set(1.0, "version"), "unsupported version 1.0"),
    ("id float", _set(0.0, "entries", 0, "id"), "entry 0: id 0.0, expected 0"),
]  # fmt: skip


@pytest.mark.parametrize(
    "mutate, message", [c[1:] for c in JSON_DOC_CASES], ids=[c[0] for c in JSON_DOC_CASES]
)
def test_inconsistent_json_library_is_rejected(tmp_path: Path, saved, mutate, message) -> None:
    doc = _doc(saved)
    mutate(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    error = _load_error(path)
    assert re.search(message, str(error)), str(error)


def _deep(n: int) -> bytes:
    return b"[" * n + b"]" * n


JSON_BYTES_CASES: list[tuple[str, Callable[[dict[str, bytes]], bytes], str]] = [
    ("nested 200000 deep", lambda s: _deep(200_000), f"more than the limit of {MAX_JSON_DEPTH}"),
    ("nested object 200000 deep", lambda s: b'{"a":' * 200_000 + b"1" + b"}" * 200_000,
     "nested 200000 deep"),
    ("deep key_config", lambda s: s[".json"].replace(
        b'"key_config": {', b'"key_config": {"x": ' + b"[" * 100 + b"]" * 100 + b", ", 1),
     "nested 10"),
    ("NaN literal", lambda s: s[".json"].replace(b'"threshold": 0.25', b'"threshold": NaN'),
     "NaN is not a JSON number"),
    ("Infinity literal", lambda s: s[".json"].replace(b'"threshold": 0.25',
                                                      b'"threshold": -Infinity'), "Infinity"),
    ("1e999", lambda s: s[".json"].replace(b'"threshold": 0.25', b'"threshold": 1e999'),
     "threshold"),
    ("5000-digit integer", lambda s: s[".json"].replace(b'"max_sequences": 3',
                                                        b'"max_sequences": ' + b"7" * 5000),
     "invalid JSON"),
    ("empty", lambda s: b"", "is empty"),
    ("white space", lambda s: b" \n\t ", "is empty"),
    ("truncated", lambda s: s[".json"][: len(s[".json"]) // 2], "invalid JSON"),
    ("npz renamed json", lambda s: s[".npz"], "is a zip archive"),
    ("npy renamed json", lambda s: _npy(np.zeros(3)), "is a numpy .npy array file"),
    ("latin-1 bytes", lambda s: b'{"format": "\xe9"}', "is not UTF-8 text"),
    ("list at top", lambda s: b"[1, 2]", "top level must be a JSON object"),
]  # fmt: skip


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


@pytest.mark.parametrize(
    "make, message", [c[1:] for c in JSON_BYTES_CASES], ids=[c[0] for c in JSON_BYTES_CASES]
)
def test_bad_json_library_bytes_are_rejected(tmp_path: Path, saved, make, message) -> None:
    path = tmp_path / "bad.json"
    path.write_bytes(make(saved))
    error = _load_error(path)
    assert message in str(error), str(error)


def test_directory_and_oversized_library_files(tmp_path: Path, saved) -> None:
    for suffix in (".json", ".npz"):
        folder = tmp_path / f"folder{suffix}"
        folder.mkdir()
        assert "is a directory" in str(_load_error(folder))
        path = tmp_path / f"lib{suffix}"
        path.write_bytes(saved[suffix])
        with pytest.raises(LibraryFileError, match=r"larger than the 100 bytes limit") as info:
            CorrespondenceLibrary.load(path, max_bytes=100)
        assert info.value.path == str(path)


# -------------------------------------------------------- npz: bad inputs


def _patch_sizes(data: bytes, size: int) -> bytes:
    """Make every member of a zip archive declare ``size`` uncompressed bytes."""
    raw = bytearray(data)
    for signature, offset in ((b"PK\x01\x02", 24), (b"PK\x03\x04", 22)):
        at = raw.find(signature)
        while at >= 0:
            raw[at + offset : at + offset + 4] = struct.pack("<I", size)
            at = raw.find(signature, at + 4)
    return bytes(raw)


def _huge_header_npz(saved: dict[str, bytes]) -> bytes:
    """A library npz whose ``keys.npy`` header claims shape (10**12, 4)."""
    arrays = _npz_members(saved)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as archive:
        for name, arr in arrays.items():
            payload = _npy(arr)
            if name == "keys":
                header = {"descr": "<f8", "fortran_order": False, "shape": (10**12, 4)}
                head = io.BytesIO()
                np.lib.format.write_array_header_1_0(head, header)
                payload = head.getvalue() + b"\0" * 64
            archive.writestr(f"{name}.npy", payload)
    return buf.getvalue()


def _extra_bytes_npz(saved: dict[str, bytes]) -> bytes:
    """A library npz whose ``keys.npy`` holds 16 bytes more than its header declares."""
    arrays = _npz_members(saved)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as archive:
        for name, arr in arrays.items():
            archive.writestr(f"{name}.npy", _npy(arr) + (b"\0" * 16 if name == "keys" else b""))
    return buf.getvalue()


def _meta_edit(edit: Callable[[dict], None]) -> Callable[[dict[str, bytes]], bytes]:
    def make(saved: dict[str, bytes]) -> bytes:
        arrays = _npz_members(saved)
        meta = json.loads(str(arrays["meta"]))
        edit(meta)
        arrays["meta"] = np.array(json.dumps(meta))
        return _npz_bytes(arrays)

    return make


def _array_edit(name: str, value: Callable[[np.ndarray], np.ndarray]) -> Callable[..., bytes]:
    def make(saved: dict[str, bytes]) -> bytes:
        arrays = _npz_members(saved)
        arrays[name] = value(arrays[name])
        return _npz_bytes(arrays)

    return make


NPZ_CASES: list[tuple[str, Callable[[dict[str, bytes]], bytes], str]] = [
    ("npy renamed npz", lambda s: _npy(np.zeros((3, 2))), "is a single numpy .npy array"),
    ("json renamed npz", lambda s: s[".json"], "is a JSON document"),
    ("empty", lambda s: b"", "is empty"),
    ("garbage", lambda s: b"hello world\n", "not a zip archive"),
    ("truncated", lambda s: s[".npz"][: len(s[".npz"]) // 2], "corrupt or truncated"),
    ("truncated end", lambda s: s[".npz"][:-10], "corrupt or truncated"),
    ("header claims 10**12 x 4", _huge_header_npz, "declares shape (1000000000000, 4)"),
    ("declares 2 GB", lambda s: _patch_sizes(s[".npz"], 2**31), "more than the 1 GiB limit"),
    ("declares fewer bytes", lambda s: _patch_sizes(s[".npz"], 200), "Bad CRC-32"),
    ("header disagrees with size", _extra_bytes_npz, "but its header declares"),
    ("object meta", _array_edit("meta", lambda a: np.array([{"x": 1}], dtype=object)),
     "dtype '|O' is not allowed"),
    ("integer keys", _array_edit("keys", lambda a: a.astype(np.int64)), "not allowed"),
    ("big-endian keys", _array_edit("keys", lambda a: a.astype(">f8")), "dtype >f8"),
    ("NaN key", _array_edit("keys", lambda a: np.where(a == a.max(), np.nan, a)),
     "contains NaN"),
    ("NaN action", _array_edit("actions_float64", lambda a: np.full_like(a, np.inf)),
     "contains NaN or infinity"),
    ("meta 2-d", _array_edit("meta", lambda a: np.array([[str(a)]])), "0-d string array"),
    ("meta deeply nested", _array_edit("meta", lambda a: np.array("[" * 100_000)),
     "more than the limit"),
    ("meta successes over uses", _meta_edit(_set(7, *SEQ, "successes")), "exceeds 'uses'"),
    ("meta NaN recent value", _meta_edit(_set([math.nan], *SEQ, "recent_values")),
     "NaN is not a JSON number"),
    ("meta key_dim against key_config", _meta_edit(_set(7, "key_dim")), "'key_dim' 7 cannot"),
    ("meta key_dim against keys", _meta_edit(_set(16, "key_dim")), "'keys' array has shape"),
]  # fmt: skip


@pytest.mark.parametrize(
    "make, message", [c[1:] for c in NPZ_CASES], ids=[c[0] for c in NPZ_CASES]
)
def test_bad_npz_library_is_rejected(tmp_path: Path, saved, make, message) -> None:
    path = tmp_path / "bad.npz"
    path.write_bytes(make(saved))
    error = _load_error(path)
    assert message in str(error), str(error)


def _peak_bytes(fn: Callable[[], Any]) -> tuple[int, BaseException | None]:
    """Run ``fn`` under tracemalloc: (peak traced bytes, the exception it raised)."""
    tracemalloc.start()
    try:
        fn()
        raised = None
    except BaseException as exc:  # noqa: BLE001 - returned to the test
        raised = exc
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return peak, raised


def test_zip_bomb_is_rejected_before_it_is_inflated(tmp_path: Path, saved) -> None:
    # 64 MiB of zeros deflate to about 64 KiB; with a 4 MiB bound it must cost
    # well under 4 MiB to reject, from the members' declared sizes alone
    arrays = _npz_members(saved)
    arrays["actions_float64"] = np.zeros((4 << 20, 2))
    path = tmp_path / "bomb.npz"
    path.write_bytes(_npz_bytes(arrays))
    assert path.stat().st_size < 1 << 20
    peak, raised = _peak_bytes(lambda: CorrespondenceLibrary.load(path, max_bytes=4 << 20))
    assert isinstance(raised, LibraryFileError) and "more than the 4 MiB limit" in str(raised)
    assert peak < 2 << 20, peak
    # a bomb that understates its size is read only as far as it claims
    lying = tmp_path / "lying.npz"
    lying.write_bytes(_patch_sizes(path.read_bytes(), 1 << 20))
    peak, raised = _peak_bytes(lambda: CorrespondenceLibrary.load(lying, max_bytes=4 << 20))
    assert isinstance(raised, LibraryFileError) and str(lying) in str(raised)
    assert peak < 6 << 20, peak


def test_huge_header_costs_no_memory(tmp_path: Path, saved) -> None:
    path = tmp_path / "huge.npz"
    path.write_bytes(_huge_header_npz(saved))
    peak, raised = _peak_bytes(lambda: CorrespondenceLibrary.load(path))
    assert isinstance(raised, LibraryFileError)
    assert "declares shape (1000000000000, 4) float64 (29.1 TiB), more than" in str(raised)
    assert peak < 4 << 20, peak  # the 1 MiB read buffer and the archive's directory


def test_action_sequence_counters_are_consistent() -> None:
    with pytest.raises(ConfigurationError, match="successes"):
        ActionSequence(np.zeros((1, 2)), "random", 0, uses=1, successes=2)
    assert ActionSequence(np.zeros((1, 2)), "random", 0, uses=2, successes=2).successes == 2


# ------------------------------------------------------------------ fuzzing

#: Budget of one load in the fuzz tests: any file of a few KiB must be decided
#: quickly and with little memory.
FUZZ_SECONDS = 2.0
FUZZ_PEAK_BYTES = 32 << 20


def _check_outcome(path: Path) -> None:
    """Loading ``path`` gives a library or an AliceGymError naming it, within budget."""
    began = time.perf_counter()
    peak, raised = _peak_bytes(lambda: CorrespondenceLibrary.load(path))
    elapsed = time.perf_counter() - began
    if raised is not None:
        assert isinstance(raised, AliceGymError), repr(raised)
        assert isinstance(raised, LibraryFileError) and raised.path == str(path), repr(raised)
    assert elapsed < FUZZ_SECONDS and peak < FUZZ_PEAK_BYTES, (elapsed, peak)


FUZZ = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])  # fmt: skip


@FUZZ
@given(data=st.binary(max_size=2000), suffix=st.sampled_from([".json", ".npz"]))
def test_fuzz_any_bytes(tmp_path: Path, data: bytes, suffix: str) -> None:
    path = tmp_path / f"fuzz{suffix}"
    path.write_bytes(data)
    _check_outcome(path)


@FUZZ
@given(
    suffix=st.sampled_from([".json", ".npz"]),
    flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)),
                   max_size=8),
    cut=st.none() | st.floats(0, 1),
)  # fmt: skip
def test_fuzz_byte_flips_and_truncations(tmp_path: Path, saved, suffix, flips, cut) -> None:
    data = bytearray(saved[suffix])
    for where, value in flips:
        data[int(where * len(data))] = value
    if cut is not None:
        data = data[: int(cut * len(data))]
    path = tmp_path / f"flipped{suffix}"
    path.write_bytes(bytes(data))
    _check_outcome(path)


json_values = shared_json_values([0, -1, 1, 2**63, 10**400, 1e308, -0.0])


@st.composite
def document_edits(draw: st.DrawFn, doc: Any) -> Any:
    """A copy of ``doc`` with a few values deleted or replaced."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        paths = json_paths(doc)[1:]
        if not paths:
            break
        where = draw(st.sampled_from(paths))
        parent = doc
        for k in where[:-1]:
            parent = parent[k]
        if draw(st.booleans()):
            del parent[where[-1]]
        else:
            parent[where[-1]] = draw(json_values)
    return doc


@FUZZ
@given(data=st.data(), suffix=st.sampled_from([".json", ".npz"]))
def test_fuzz_document_field_edits(tmp_path: Path, saved, data, suffix) -> None:
    if suffix == ".json":
        doc = data.draw(document_edits(_doc(saved)))
        payload = json.dumps(doc).encode()
    else:
        arrays = _npz_members(saved)
        meta = data.draw(document_edits(json.loads(str(arrays["meta"]))))
        arrays["meta"] = np.array(json.dumps(meta))
        payload = _npz_bytes(arrays)
    path = tmp_path / f"edited{suffix}"
    path.write_bytes(payload)
    _check_outcome(path)
