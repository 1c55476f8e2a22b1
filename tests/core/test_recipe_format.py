"""Bad recipe files: every one is a RecipeError naming the file.

Table-driven bad inputs through :meth:`Recipe.from_json` (files and strings) and
:meth:`Recipe.from_dict`, and Hypothesis fuzzing: for any bytes, and for
mutations of a valid saved recipe, the result is a valid recipe or an
:class:`~alice_gym.core.errors.AliceGymError`, in bounded time and memory.
"""

from __future__ import annotations

import copy
import io
import json
import re
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from strategies import json_paths
from strategies import json_values as shared_json_values

import alice_gym
from alice_gym.core.errors import AliceGymError, RecipeError
from alice_gym.core.io import MAX_JSON_DEPTH
from alice_gym.core.recipe import Recipe


@pytest.fixture(scope="module")
def recipe() -> Recipe:
    scenario = alice_gym.scenarios.load("report-run2")
    subgoals = alice_gym.extract_subgoals(scenario.demonstration, granularity="coarse")
    return alice_gym.solve(
        subgoals, "red=absolute_displacement,green=relative_displacement,blue=relative_position",
        scenario.imitator_start, scenario.workspace, on_blocked="plan",
    )  # fmt: skip


def test_round_trips_still_work(tmp_path: Path, recipe: Recipe) -> None:
    path = tmp_path / "recipe.json"
    recipe.to_json(path)
    assert Recipe.from_json(path) == recipe
    assert Recipe.from_json(str(path)) == recipe
    assert Recipe.from_json(recipe.to_json(indent=None)) == recipe
    assert Recipe.from_dict(recipe.to_dict()) == recipe
    # order and on_blocked are optional (files of before they were written)
    doc = recipe.to_dict()
    del doc["order"], doc["on_blocked"]
    again = Recipe.from_dict(doc)
    assert again.on_blocked == "stop" and again.order == recipe.objects


def _set(value: Any, *keys: Any) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        target = doc
        for k in keys[:-1]:
            target = target[k]
        target[keys[-1]] = value

    return mutate


def _drop(*keys: Any) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        target = doc
        for k in keys[:-1]:
            target = target[k]
        del target[keys[-1]]

    return mutate


def _rename_object(doc: dict) -> None:
    doc["subgoals"][1]["targets"]["purple"] = doc["subgoals"][1]["targets"].pop("blue")


def _frames(*values: Any) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        for sub, value in zip(doc["subgoals"], values):
            sub["frame"] = value

    return mutate


def _path_detached(doc: dict) -> None:
    doc["subgoals"][1]["paths"]["red"][-1][0] += 0.05


S1 = ("subgoals", 1)
DOC_CASES: list[tuple[str, Callable[[dict], None], str]] = [
    ("no objects", _set([], "objects"), "'objects' must be a non-empty list"),
    ("a subset of objects", _set(["red", "green"], "objects"), "'metrics'"),
    ("a subset of objects and metrics", lambda d: d.update(objects=["red"], metrics="rotation",
                                                           order=["red"]),
     "unknown 'green' or 'blue'"),
    ("object twice", _set(["red", "red", "blue"], "objects"), "names an object twice"),
    ("object not a string", _set(["red", 5, "blue"], "objects"), "object names"),
    ("non-integer frame", _set(1.5, *S1, "frame"), r"subgoals\[1\].frame must be a non-negative"),
    ("integral float frame", _set(10.0, *S1, "frame"), "non-negative integer"),
    ("string frame", _set("10", *S1, "frame"), "non-negative integer"),
    ("bool frame", _set(True, *S1, "frame"), "non-negative integer"),
    ("negative frame", _set(-1, "subgoals", 0, "frame"), "non-negative integer"),
    ("huge frame", _set(10**30, *S1, "frame"), "non-negative integer"),
    ("frames not increasing", _frames(0, 5, 5), r"subgoals\[2\].frame 5 does not follow"),
    ("frames decreasing", _frames(10, 5), "frames must increase"),
    ("unknown metric name", _set("red=absolute_displacment,*=rotation", "metrics"),
     "unknown metric 'absolute_displacment'"),
    ("metrics not a string", _set(["rotation"], "metrics"), "'metrics' must be a spec string"),
    ("unknown granularity", _set("medium", "granularity"),
     "unknown granularity 'medium'; valid: 'fine', 'coarse', 'end' or 'custom'"),
    ("granularity not a string", _set(["fine"], "granularity"), "unknown granularity"),
    ("unknown on_blocked", _set("fly", "on_blocked"), "'stop', 'clamp' or 'plan'"),
    ("order a subset", _set(["red", "green"], "order"), "'order'"),
    ("order unknown object", _set(["red", "green", "pink"], "order"), "'order'"),
    ("unknown object in targets", _rename_object, "unknown 'purple'"),
    ("missing object in achieved", _drop(*S1, "achieved", "green"), "missing 'green'"),
    ("extra object in start", _set([0.1, 0.1, 0.0], "start", "pink"), "start: unknown 'pink'"),
    ("negative residual", _set(-0.5, *S1, "residuals", "red"), "must be >= 0"),
    ("residual string", _set("0", *S1, "residuals", "red"), "residuals.red must be"),
    ("residual huge int", _set(10**400, *S1, "residuals", "red"), "finite"),
    ("pose of two numbers", _set([0.1, 0.2], *S1, "targets", "red"), r"must be \[x, y, theta\]"),
    ("pose with a bool", _set([0.1, 0.2, True], "start", "red"), r"\[x, y, theta\]"),
    ("pose huge", _set([1e308, 1e308, 10**400], "start", "red"), "finite"),
    ("empty path", _set([], *S1, "paths", "blue"), "non-empty list"),
    ("path of bad points", _set([[0.0, 0.0]], *S1, "paths", "blue"), r"paths.blue\[0\]"),
    ("path detached", _path_detached, r"subgoals\[1\].paths.red does not end at"),
    ("path from elsewhere", lambda d: d["subgoals"][0]["paths"]["green"].insert(0, [9, 9, 0]),
     "does not begin at start.green"),
    ("no subgoals", _set([], "subgoals"), "'subgoals' must be a non-empty list"),
    ("subgoal not an object", _set(3, *S1), r"subgoals\[1\] must be an object"),
    ("subgoal unknown field", _set(1, *S1, "speed"), r"subgoals\[1\]: unknown field\(s\) 'speed'"),
    ("subgoal missing field", _drop(*S1, "paths"), r"subgoals\[1\]: missing field\(s\) 'paths'"),
    ("missing start", _drop("start"), "missing field(s) 'start'"),
    ("unknown top field", _set(1, "colour"), "unknown field(s) 'colour'"),
    ("version true", _set(True, "version"), "unsupported version True"),
    ("version string", _set("1", "version"), "unsupported version '1'"),
    ("format missing", _drop("format"), "'format' must be 'alice-gym/recipe'"),
]  # fmt: skip


@pytest.mark.parametrize(
    "mutate, message", [c[1:] for c in DOC_CASES], ids=[c[0] for c in DOC_CASES]
)
def test_inconsistent_recipe_is_rejected(tmp_path: Path, recipe, mutate, message) -> None:
    doc = recipe.to_dict()
    mutate(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(RecipeError) as info:
        Recipe.from_json(path)
    text = str(info.value)
    assert info.value.path == str(path) and text.startswith(f"{path}: ") and "\n" not in text
    assert re.search(message, text) or message in text, text
    # the same through from_dict and from a JSON string
    with pytest.raises(RecipeError, match=re.escape(str(info.value.reason))):
        Recipe.from_dict(copy.deepcopy(doc), source="doc")
    with pytest.raises(RecipeError, match="^<recipe>: "):
        Recipe.from_json(json.dumps(doc))


def _npz_bytes() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, a=np.zeros(3))
    return buf.getvalue()


def _npy_bytes() -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.zeros(3))
    return buf.getvalue()


BYTES_CASES: list[tuple[str, Callable[[str], bytes], str]] = [
    ("nested 200000 deep", lambda good: b"[" * 200_000 + b"]" * 200_000,
     f"nested 200000 deep, more than the limit of {MAX_JSON_DEPTH}"),
    ("deep inside a valid recipe", lambda good: good.replace(
        '"granularity": "coarse"', '"granularity": ' + "[" * 5000 + "]" * 5000).encode(),
     "nested 5001 deep"),
    ("NaN residual", lambda good: re.sub(r'"residuals": \{"red": [^,]*', '"residuals": {"red": NaN',
                                         good, count=1).encode(), "NaN is not a JSON number"),
    ("1e999 pose", lambda good: re.sub(r'("start": \{"red": \[)[^,]*', r"\g<1>1e999", good)
     .encode(), r"start.red must be finite numbers, got \[inf, "),
    ("empty", lambda good: b"", "is empty"),
    ("white space", lambda good: b"\n  \n", "is empty"),
    ("truncated", lambda good: good[: len(good) // 2].encode(), r"invalid JSON"),
    ("npz renamed json", lambda good: _npz_bytes(), "is a zip archive"),
    ("npy renamed json", lambda good: _npy_bytes(), "is a numpy .npy array file"),
    ("binary", lambda good: b"\x00\xff\xfe\x80", "is not UTF-8 text"),
    ("a list", lambda good: b"[1, 2, 3]", "top level must be a JSON object"),
]  # fmt: skip


@pytest.mark.parametrize(
    "make, message", [c[1:] for c in BYTES_CASES], ids=[c[0] for c in BYTES_CASES]
)
def test_bad_recipe_bytes_are_rejected(tmp_path: Path, recipe, make, message) -> None:
    path = tmp_path / "bad.json"
    path.write_bytes(make(recipe.to_json(indent=None)))
    with pytest.raises(RecipeError) as info:
        Recipe.from_json(path)
    assert info.value.path == str(path) and "\n" not in str(info.value)
    assert re.search(message, str(info.value)), str(info.value)


def test_recipe_paths_that_are_not_files(tmp_path: Path, recipe) -> None:
    with pytest.raises(RecipeError, match="is a directory"):
        Recipe.from_json(tmp_path)
    with pytest.raises(RecipeError, match="no such file"):
        Recipe.from_json(tmp_path / "absent.json")
    with pytest.raises(RecipeError, match="empty path"):
        Recipe.from_json("")
    path = tmp_path / "recipe.json"
    recipe.to_json(path)
    with pytest.raises(RecipeError, match="larger than the 1000 bytes limit"):
        Recipe.from_json(path, max_bytes=1000)
    with pytest.raises(RecipeError, match="expected JSON text or a file path"):
        Recipe.from_json(5)  # type: ignore[arg-type]


def test_an_unbounded_stream_is_cut_off() -> None:
    began = time.perf_counter()
    with pytest.raises(RecipeError, match="/dev/zero: is larger than the 1 MiB limit"):
        Recipe.from_json("/dev/zero", max_bytes=1 << 20)
    assert time.perf_counter() - began < 5


# ------------------------------------------------------------------ fuzzing

FUZZ_SECONDS = 2.0
FUZZ_PEAK_BYTES = 32 << 20
FUZZ = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])  # fmt: skip


def _check_outcome(load: Callable[[], Recipe]) -> None:
    """``load()`` gives a recipe or an AliceGymError, within the time and memory budget."""
    began = time.perf_counter()
    tracemalloc.start()
    try:
        result = load()
        assert isinstance(result, Recipe)
    except AliceGymError as exc:
        assert isinstance(exc, RecipeError) and "\n" not in str(exc), repr(exc)
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert time.perf_counter() - began < FUZZ_SECONDS and peak < FUZZ_PEAK_BYTES


@FUZZ
@given(data=st.binary(max_size=2000))
def test_fuzz_any_bytes(tmp_path: Path, data: bytes) -> None:
    path = tmp_path / "fuzz.json"
    path.write_bytes(data)
    _check_outcome(lambda: Recipe.from_json(path))


@FUZZ
@given(
    flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)),
                   max_size=8),
    cut=st.none() | st.floats(0, 1),
)  # fmt: skip
def test_fuzz_byte_flips_and_truncations(tmp_path: Path, recipe, flips, cut) -> None:
    data = bytearray(recipe.to_json().encode())
    for where, value in flips:
        data[int(where * len(data))] = value
    if cut is not None:
        data = data[: int(cut * len(data))]
    path = tmp_path / "flipped.json"
    path.write_bytes(bytes(data))
    _check_outcome(lambda: Recipe.from_json(path))


json_values = shared_json_values(
    [0, -1, 2**63, 10**400, 1e308, "red", "fine", "rotation", [0.1, 0.1, 0.0]])


@FUZZ
@given(data=st.data())
def test_fuzz_document_field_edits(recipe, data) -> None:
    doc = recipe.to_dict()
    for _ in range(data.draw(st.integers(1, 3))):
        where = data.draw(st.sampled_from(json_paths(doc)[1:]))
        parent = doc
        for k in where[:-1]:
            parent = parent[k]
        if data.draw(st.booleans()):
            del parent[where[-1]]
        else:
            parent[where[-1]] = data.draw(json_values)
        if not json_paths(doc)[1:]:
            break
    text = json.dumps(doc)
    _check_outcome(lambda: Recipe.from_json(text))
    _check_outcome(lambda: Recipe.from_dict(json.loads(text)))
