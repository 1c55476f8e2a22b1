"""Per-object keys, re-targeting, the library's upkeep and the stream of demonstrations."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alice_gym.alice.keys import KeyBuilder
from alice_gym.alice.library import CorrespondenceLibrary
from alice_gym.alice.loop import LoopConfig, run
from alice_gym.alice.objects import ObjectKeys, object_layer
from alice_gym.alice.stream import (
    STREAM_COLUMNS,
    StreamConfig,
    parse_scenarios,
    run_stream,
    shuffled,
)
from alice_gym.core.errors import ConfigurationError
from alice_gym.suite.imitate import make_env

DATA = Path(__file__).parent / "data"
BUILDER = KeyBuilder(("model_effect",), angle_scale=0.1)


# ----------------------------------------------------------------- keys


def test_same_object_effect_same_key_in_different_scenes() -> None:
    keys = ObjectKeys(BUILDER, "world")
    masks = (True, True, False)
    pose_a, target_a = np.array([0.1, 0.2, 0.3]), np.array([0.15, 0.17, 0.8])
    # the same object effect from elsewhere on the table
    pose_b = np.array([-0.2, 0.05, 0.3])
    target_b = pose_b + (target_a - pose_a)
    np.testing.assert_allclose(keys.required(pose_a, target_a, masks),
                               keys.required(pose_b, target_b, masks), atol=1e-12)


def test_imitator_frame_keys_turn_with_the_object() -> None:
    keys = ObjectKeys(BUILDER, "imitator")
    masks = (True, False, False)
    # forward 5 cm from heading 0 and from heading pi/2: the same key
    a = keys.required(np.array([0.0, 0.0, 0.0]), np.array([0.05, 0.0, 0.0]), masks)
    b = keys.required(np.array([0.3, 0.1, math.pi / 2]), np.array([0.3, 0.15, 1.0]), masks)
    np.testing.assert_allclose(a, b, atol=1e-12)
    # but not in the world frame
    world = ObjectKeys(BUILDER, "world")
    c = world.required(np.array([0.3, 0.1, math.pi / 2]), np.array([0.3, 0.15, 1.0]), masks)
    assert np.linalg.norm(a - c) > 0.05


def test_ignored_aspects_count_as_no_change() -> None:
    keys = ObjectKeys(BUILDER, "world")
    pose, target = np.array([0.0, 0.0, 0.0]), np.array([0.1, 0.0, 1.0])
    no_angle = keys.required(pose, target, (True, False, False))
    np.testing.assert_allclose(no_angle, keys.key(pose, np.array([0.1, 0.0, 0.0])))
    symmetric = keys.required(pose, np.array([0.0, 0.0, 3.0]), (True, True, True))
    np.testing.assert_allclose(symmetric, keys.key(pose, np.array([0.0, 0.0, 3.0 - math.pi])),
                               atol=1e-12)


def test_history_key_fn_matches_key() -> None:
    for frame in ("world", "imitator"):
        keys = ObjectKeys(BUILDER, frame)
        s, e = np.array([0.1, -0.2, 0.7]), np.array([0.16, -0.1, 1.5])
        np.testing.assert_allclose(keys.history_key_fn()(s[None], e[None]), keys.key(s, e),
                                   atol=1e-12)


def test_object_mode_needs_commands() -> None:
    env = make_env("robots", scenario="report-run1", metrics="relative_displacement")
    with pytest.raises(ConfigurationError, match="control='commands'"):
        object_layer(env)
    with pytest.raises(ConfigurationError, match="key_mode"):
        run(env, "random", exposures=1, key_mode="object", progress=False)
    env.close()


# ------------------------------------------------------------- re-targeting


@pytest.mark.parametrize("platform", ["manipulator", "robots"])
def test_split_compose_round_trip(platform: str) -> None:
    env = make_env(platform, scenario="move-one:seed=3", control="commands")
    layer = object_layer(env)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(5, layer.dim)).astype(np.float32)
    parts = layer.split(actions)
    assert len(parts) == env.n_objects
    for i, (idx, rows) in enumerate(parts):
        assert rows.shape == (len(idx), layer.object_width)
        again = layer.split(layer.compose([(i, rows)]))[i][1]
        np.testing.assert_allclose(again, rows, atol=1e-6)
    env.close()


def test_retargeted_command_moves_the_other_block_alike() -> None:
    env = make_env("manipulator", scenario="move-one:seed=3", control="commands")
    env.reset(seed=0)
    layer = object_layer(env)
    part = np.array([[0.2, -0.1, 0.1]], dtype=np.float32)  # 5 cm, -2.5 cm, 18 degrees
    effects = []
    for i in (0, 2):
        env.reset(seed=0)
        before = env.embodiment.object_poses().copy()
        layer.rollout(layer.compose([(i, part)]))
        after = env.embodiment.object_poses()
        moved = np.flatnonzero(np.linalg.norm(after[:, :2] - before[:, :2], axis=1) > 0.005)
        assert moved.tolist() == [i]
        effects.append(after[i] - before[i])
    np.testing.assert_allclose(effects[0], effects[1], atol=0.004)
    env.close()


# ------------------------------------------------------------------ library


def test_nearest_and_evict() -> None:
    lib = CorrespondenceLibrary(0.01)
    for x in (0.0, 0.1, 0.3):
        lib.create([x, 0.0], [[x]], exposure=0)
    entry, d = lib.nearest([0.12, 0.0], 0.05)
    assert entry is not None and entry.id == 1 and d == pytest.approx(0.02)
    assert lib.nearest([0.2, 0.0], 0.05) == (None, math.inf)
    lib.record_use(lib[2], 0, 0.0, True)
    assert lib.evict(1) == 2
    assert len(lib) == 1 and lib[0].key.tolist() == [0.3, 0.0] and lib[0].id == 0
    assert lib.lookup([0.3, 0.0]) is lib[0]


values = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.02, 0.02), st.lists(values, min_size=0, max_size=3)),
                min_size=2, max_size=8), st.integers(1, 3))
def test_merging_never_loses_the_better_entry(entries: list, max_sequences: int) -> None:
    lib = CorrespondenceLibrary(0.1, max_sequences=max_sequences, retention="best")
    best_actions, best_value = None, math.inf
    for j, (x, vals) in enumerate(entries):
        e = lib.create([x, 0.0], [[float(j)]], exposure=j)
        for v in vals:
            lib.record_use(e, 0, v, v < 0.5)
        if vals and float(np.mean(vals)) < best_value:
            best_actions, best_value = [[float(j)]], float(np.mean(vals))
    merged = lib.merge_duplicates(1.0)  # everything within reach: one entry
    assert merged == len(entries) - 1 and len(lib) == 1
    if best_actions is not None:
        assert lib[0].find(best_actions) is not None
    assert len(lib[0].sequences) <= max_sequences


# ----------------------------------------------------------------- the loop


def _strip_wall_time(text: str) -> str:
    rows = list(csv.reader(io.StringIO(text)))
    i = rows[0].index("wall_time")
    return "\n".join(",".join(c for j, c in enumerate(r) if j != i) for r in rows) + "\n"


@pytest.mark.parametrize("case", sorted(json.loads((DATA / "scene_records_report_run1.json")
                                                   .read_text())))  # fmt: skip
def test_scene_keys_reproduce_the_record(case: str) -> None:
    """Whole-scene keys give the record.csv of the loop before per-object keys existed
    (generated at ccb10a5 with the same calls)."""
    expected = json.loads((DATA / "scene_records_report_run1.json").read_text())[case]
    platform, control, generator, exposures, metrics = case.split("|")
    kwargs = {} if control == "low" else {"control": control}
    env = make_env(platform, scenario="report-run1", metrics=metrics, **kwargs)
    record = run(env, generator, exposures=int(exposures), seed=7, random_starts=True,
                 progress=False)
    env.close()
    assert _strip_wall_time(record.to_csv_text()) == expected


def test_object_keys_carry_to_another_demonstration() -> None:
    """A library made on one move-one demonstration serves the same move on another scene."""
    env = make_env("manipulator", scenario="move-one:seed=5", control="commands")
    first = run(env, "analytic", exposures=1, seed=0, key_mode="object", progress=False)
    env.close()
    assert first.library is not None and len(first.library) >= 1
    # the same demonstration from a random imitator start: every object effect is the same
    env = make_env("manipulator", scenario="move-one:seed=5", control="commands")
    again = run(env, "analytic", exposures=1, seed=3, random_starts=True, key_mode="object",
                library=first.library, progress=False)
    env.close()
    row = again.rows[0]
    assert row["needing_action"] >= 1
    assert row["served"] == row["needing_action"] and row["generator_calls"] == 0
    assert row["success"]


def test_scene_library_refused_in_object_mode() -> None:
    env = make_env("manipulator", scenario="move-one:seed=5", control="commands")
    scene = run(env, "analytic", exposures=1, seed=0, progress=False)
    with pytest.raises(ConfigurationError, match="keyed differently"):
        run(env, "analytic", exposures=1, key_mode="object", library=scene.library,
            progress=False)
    env.close()


# ------------------------------------------------------------------- stream


def test_parse_scenarios() -> None:
    assert parse_scenarios("move-one:seed=1..3,line-up:seed=3,n_objects=4") == [
        "move-one:seed=1", "move-one:seed=2", "move-one:seed=3", "line-up:seed=3"]
    assert parse_scenarios("swap") == ["swap"]
    assert shuffled(["a", "b", "c"], None) == ["a", "b", "c"]
    assert sorted(shuffled(["a", "b", "c"], 4)) == ["a", "b", "c"]
    for bad, match in (("", "at least one"), ("seed=3", "before any scenario"),
                       ("nope:seed=1", "nope"), ("swap:seed=5..2", "range"),
                       ("swap:colour=1", "colour")):
        with pytest.raises(ConfigurationError, match=match):
            parse_scenarios(bad)


def _tiny_stream(conditions: tuple[str, ...]) -> list[dict]:
    specs = ["move-one:seed=5", "move-one:seed=5", "rotate-all:seed=2"]
    cfg = StreamConfig(LoopConfig(exposures=1, seed=2, key_mode="object", progress=False),
                       conditions)
    record = run_stream(specs, lambda s: make_env("manipulator", scenario=s, control="commands"),
                        "analytic", cfg)
    return record.rows


def test_stream_carries_and_fresh_does_not() -> None:
    rows = _tiny_stream(("carried", "fresh"))
    carried = [r for r in rows if r["condition"] == "carried"]
    fresh = [r for r in rows if r["condition"] == "fresh"]
    assert set(rows[0]) == set(STREAM_COLUMNS)
    # fresh: nothing carried, every entry is the demonstration's own
    assert all(r["library_size"] == r["entries_added"] for r in fresh)
    # carried: the repeated demonstration is served from the library (0 mechanism calls)
    assert carried[1]["served_first"] == carried[1]["needing_first"] > 0
    assert carried[1]["generator_calls"] == 0 and carried[1]["search_sim_steps"] == 0
    assert fresh[1]["generator_calls"] > 0
    assert carried[2]["library_size"] >= carried[1]["library_size"]


def test_stream_deterministic() -> None:
    a, b = _tiny_stream(("carried",)), _tiny_stream(("carried",))
    for ra, rb in zip(a, b):
        ra.pop("wall_time"), rb.pop("wall_time")
    assert a == b


# --------------------------------------------------------------- adaptation


def _linear_library(n: int, rng: np.random.Generator) -> tuple[CorrespondenceLibrary, np.ndarray]:
    """A library whose parts are a fixed linear function of their keys."""
    m = rng.normal(size=(4, 3))
    lib = CorrespondenceLibrary(0.01)
    for _ in range(n):
        k = rng.uniform(-0.1, 0.1, 4)
        lib.create(k, (k @ m)[None], exposure=0)
    return lib, m


def test_adapted_part_recovers_a_linear_map() -> None:
    from alice_gym.alice.objects import adapted_part

    rng = np.random.default_rng(1)
    lib, m = _linear_library(30, rng)
    q = np.array([0.02, -0.03, 0.01, 0.05])
    adaptation = adapted_part(lib, q, radius=1.0, ridge=1e-9)
    assert adaptation is not None and adaptation.jt is not None
    np.testing.assert_allclose(adaptation.part, (q @ m)[None], atol=1e-5)
    # one Newton step from a wrong achieved key lands on the right part
    adaptation.part = adaptation.part + 0.05
    achieved = np.linalg.lstsq(m.T, adaptation.part[0], rcond=None)[0]
    corrected = adaptation.corrected(achieved)
    assert corrected is not None
    assert np.abs(corrected - (q @ m)[None]).max() < np.abs(adaptation.part - (q @ m)[None]).max()
    assert adapted_part(lib, np.full(4, 5.0), radius=0.1) is None


def test_adaptation_serves_a_new_move_without_the_mechanism(tmp_path) -> None:
    """Entries for a few moves let the loop serve moves it never saw, by adapted parts."""
    lib = None
    for seed in range(11, 19):
        env = make_env("manipulator", scenario=f"move-one:seed={seed}", control="commands")
        lib = run(env, "analytic", exposures=1, seed=0, key_mode="object", library=lib,
                  progress=False).library
        env.close()
    assert lib is not None
    lib.save(tmp_path / "lib.json")
    rows = {}
    for adapt in (False, True):
        served = needing = 0
        for seed in range(21, 25):
            env = make_env("manipulator", scenario=f"move-one:seed={seed}", control="commands")
            row = run(env, "analytic", exposures=1, seed=0, key_mode="object", warm_radius=0.2,
                      adapt=adapt, library=CorrespondenceLibrary.load(tmp_path / "lib.json"),
                      progress=False).rows[0]
            env.close()
            assert row["success"]
            served, needing = served + row["served"], needing + row["needing_action"]
            rows[adapt] = (served, needing, row)
    assert rows[True][0] > rows[False][0]
    assert rows[True][2]["served_adapted"] <= rows[True][2]["served"]


def test_scene_keys_refuse_a_stream_of_mixed_counts() -> None:
    cfg = StreamConfig(LoopConfig(exposures=1, key_mode="scene", progress=False))
    with pytest.raises(ConfigurationError, match="one object count"):
        run_stream(["move-one:seed=1", "line-up:seed=1"],
                   lambda s: make_env("manipulator", scenario=s, control="commands"),
                   "analytic", cfg)


def test_an_undone_try_counts_as_verification_not_as_actions(monkeypatch) -> None:
    """Carried over move-one demonstrations, adapted tries that fall short are undone: the
    record's actions are those of the kept executions alone."""
    from alice_gym.alice import loop as loop_module

    executed: list[list[int]] = []  # per execution: [its length, undone?]
    real_execute, real_rewind = loop_module._Loop._execute, loop_module._Loop._object_rewind

    def execute(self, seq, proprio, tally):
        executed.append([len(seq), 0])
        return real_execute(self, seq, proprio, tally)

    def rewind(self, sit, tally, mark):
        executed[-1][1] = 1
        return real_rewind(self, sit, tally, mark)

    monkeypatch.setattr(loop_module._Loop, "_execute", execute)
    monkeypatch.setattr(loop_module._Loop, "_object_rewind", rewind)
    lib, undone = None, 0
    for seed in range(1, 6):
        executed.clear()
        env = make_env("manipulator", scenario=f"move-one:seed={seed}", control="commands")
        rec = run(env, "analytic", exposures=1, seed=0, key_mode="object", library=lib,
                  warm_radius=0.1, adapt=True, progress=False)
        env.close()
        lib = rec.library
        assert rec.rows[0]["actions"] == sum(n for n, gone in executed if not gone)
        undone += sum(gone for _, gone in executed)
    assert undone >= 1  # (the stream does undo tries, so the check above means something)


def test_a_library_without_a_control_level_is_used_with_a_warning() -> None:
    env = make_env("robots", scenario="report-run1", metrics="relative_displacement",
                   granularity="end")
    first = run(env, "random", exposures=1, seed=0, progress=False)
    assert first.library is not None and first.library.key_config["control"] == "wheels"
    old = {k: v for k, v in first.library.key_config.items() if k != "control"}
    first.library.key_config = old  # as saved before libraries recorded it
    with pytest.warns(UserWarning, match="control level"):
        run(env, "random", exposures=1, seed=0, progress=False, library=first.library)
    env.close()
