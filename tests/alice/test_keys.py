"""Tests of KeyBuilder: parts, scales, angle encodings, persistence."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from alice_gym.alice.keys import KEY_PARTS, KeyBuilder
from alice_gym.alice.library import CorrespondenceLibrary
from alice_gym.core.errors import ConfigurationError

BEFORE = np.array([[0.0, 0.0, 3.1], [1.0, 1.0, 0.0]])
AFTER = np.array([[1.0, 2.0, -3.1], [1.5, 0.5, 0.5]])


def test_model_effect_sincos_values() -> None:
    kb = KeyBuilder(angle_scale=0.1)
    key = kb.build(BEFORE, AFTER)
    dtheta0 = 2 * math.pi - 6.2  # -3.1 - 3.1 wrapped
    expected = [1.0, 2.0, 0.1 * math.cos(dtheta0), 0.1 * math.sin(dtheta0),
                0.5, -0.5, 0.1 * math.cos(0.5), 0.1 * math.sin(0.5)]  # fmt: skip
    np.testing.assert_allclose(key, expected, rtol=0, atol=1e-12)
    assert key.shape == (kb.key_dim(2),) and key.dtype == np.float64
    assert len(kb.component_names(["red", "green"])) == key.shape[0]
    assert kb.component_names(["red", "green"])[:4] == [
        "model_effect.red.dx", "model_effect.red.dy",
        "model_effect.red.cos_dtheta", "model_effect.red.sin_dtheta",
    ]  # fmt: skip


def test_rotation_is_continuous_across_pi_with_sincos_but_not_wrapped() -> None:
    eps = 1e-3
    start = np.zeros((1, 3))
    plus = np.array([[0.0, 0.0, math.pi - eps]])
    minus = np.array([[0.0, 0.0, -math.pi + eps]])
    sincos = KeyBuilder(angle_scale=0.2)
    d = np.linalg.norm(sincos.build(start, plus) - sincos.build(start, minus))
    assert d == pytest.approx(0.2 * 2 * eps, rel=1e-4)  # chord ~ scale * angle difference
    wrapped = KeyBuilder(angle_scale=0.2, angle_encoding="wrapped")
    dw = np.linalg.norm(wrapped.build(start, plus) - wrapped.build(start, minus))
    assert dw == pytest.approx(0.2 * (2 * math.pi - 2 * eps))
    assert wrapped.key_dim(1) == 3 and sincos.key_dim(1) == 4


def test_scales_and_weights_make_threshold_meaningful() -> None:
    kb = KeyBuilder(length_scale=10.0, angle_scale=0.5, weights={"model_effect": 2.0},
                    angle_encoding="wrapped")  # fmt: skip
    key = kb.build(np.zeros((1, 3)), np.array([[0.1, -0.2, 0.4]]))
    np.testing.assert_allclose(key, [2.0, -4.0, 0.4], atol=1e-12)


def test_all_parts_in_order_and_batches() -> None:
    kb = KeyBuilder(
        parts=("imitator_pose", "model_effect", "model_pose", "proprioception"),
        angle_encoding="wrapped", angle_scale=1.0, proprioception_scale=0.5,
    )  # fmt: skip
    imitator = np.array([[5.0, 6.0, 0.25], [7.0, 8.0, -0.25]])
    prop = np.array([1.0, 2.0, 3.0])
    key = kb.build(BEFORE, AFTER, imitator, prop)
    assert key.shape == (kb.key_dim(2, 3),) == (6 + 6 + 6 + 3,)
    np.testing.assert_allclose(key[:6], imitator.ravel())
    np.testing.assert_allclose(key[12:18], AFTER.ravel())
    np.testing.assert_allclose(key[18:], prop * 0.5)
    batch = kb.build(np.stack([BEFORE] * 4), np.stack([AFTER] * 4), imitator, np.stack([prop] * 4))
    assert batch.shape == (4, key.shape[0])
    for row in batch:
        assert row.tobytes() == key.tobytes()


def test_unknown_and_bad_parts_are_configuration_errors() -> None:
    with pytest.raises(ConfigurationError, match="'model_effect', 'model_pose'") as info:
        KeyBuilder(parts=("model_effect", "model_speed"))
    assert info.value.argument == "parts"
    for bad in ((), ("model_pose", "model_pose")):
        with pytest.raises(ConfigurationError):
            KeyBuilder(parts=bad)
    with pytest.raises(ConfigurationError, match="'sincos' or 'wrapped'"):
        KeyBuilder(angle_encoding="degrees")
    with pytest.raises(ConfigurationError):
        KeyBuilder(weights={"nothing": 1.0})
    for bad_scale in (0.0, -1.0, float("inf")):
        with pytest.raises(ConfigurationError):
            KeyBuilder(angle_scale=bad_scale)


def test_missing_inputs_for_parts() -> None:
    with pytest.raises(ConfigurationError) as info:
        KeyBuilder(parts=("imitator_pose",)).build(BEFORE, AFTER)
    assert info.value.argument == "imitator_poses"
    with pytest.raises(ConfigurationError) as info:
        KeyBuilder(parts=("proprioception",)).build(BEFORE, AFTER, BEFORE)
    assert info.value.argument == "proprioception"
    with pytest.raises(ConfigurationError):
        KeyBuilder().build(BEFORE, AFTER[:1])
    with pytest.raises(ConfigurationError):
        KeyBuilder().build(BEFORE, np.full((2, 3), np.nan))


def test_dict_round_trip_and_library_key_config(tmp_path) -> None:
    kb = KeyBuilder(parts=("model_effect", "imitator_pose"), length_scale=2.0, angle_scale=0.05,
                    weights={"imitator_pose": 0.5})  # fmt: skip
    data = kb.to_dict()
    assert json.loads(json.dumps(data)) == data
    again = KeyBuilder.from_dict(data)
    assert again.to_dict() == data
    key = kb.build(BEFORE, AFTER, BEFORE)
    assert again.build(BEFORE, AFTER, BEFORE).tobytes() == key.tobytes()
    lib = CorrespondenceLibrary(0.01, key_config=data)
    lib.create(key, np.zeros((1, 2)))
    lib.save(tmp_path / "lib.json")
    loaded = CorrespondenceLibrary.load(tmp_path / "lib.json")
    assert KeyBuilder.from_dict(loaded.key_config).to_dict() == data
    with pytest.raises(ConfigurationError, match="unknown field"):
        KeyBuilder.from_dict({**data, "colour": "red"})
    with pytest.raises(ConfigurationError, match="version"):
        KeyBuilder.from_dict({**data, "version": 7})
    with pytest.raises(ConfigurationError, match="unknown key part"):
        KeyBuilder.from_dict({**data, "parts": ["bogus"]})


def test_history_key_fn_maps_imitator_effect_into_model_key_space() -> None:
    kb = KeyBuilder(parts=("model_effect", "imitator_pose"))
    fn = kb.history_key_fn()
    start = np.array([[0.0, 0.0, 0.1]])
    end = np.array([[0.3, 0.1, 0.2]])
    # the imitator moving its object from start to end is what the model did
    assert fn(start, end).tobytes() == kb.build(start, end, start).tobytes()
    batch = fn(np.stack([start, end]), np.stack([end, start]))
    assert batch.shape == (2, kb.key_dim(1))
    assert set(KEY_PARTS) == {"model_effect", "model_pose", "imitator_pose", "proprioception"}


@settings(max_examples=80, deadline=None)
@given(
    before=arrays(np.float64, (3, 3), elements=st.floats(-20.0, 20.0)),
    after=arrays(np.float64, (3, 3), elements=st.floats(-20.0, 20.0)),
    imitator=arrays(np.float64, (3, 3), elements=st.floats(-20.0, 20.0)),
    encoding=st.sampled_from(["sincos", "wrapped"]),
    frame=st.sampled_from(["world", "imitator"]),
    scales=st.tuples(st.floats(0.1, 10.0), st.floats(1e-6, 10.0), st.floats(0.1, 5.0)),
)
def test_effect_key_fast_path_equals_key_builder(before, after, imitator, encoding, frame, scales):
    """The loop's plain-Python effect key equals the vectorised KeyBuilder path."""
    from alice_gym.alice.loop import EffectKey

    builder = KeyBuilder(("model_effect",), length_scale=scales[0], angle_scale=scales[1],
                         angle_encoding=encoding, weights={"model_effect": scales[2]})
    keys = EffectKey(builder, frame)
    fast = keys.build(before, after, imitator)  # (EffectKey.prepare underneath)
    prepared = keys.prepare(before, after)  # once per model effect, as the loop uses it
    moved = imitator + 0.5
    fast_moved = prepared(moved)
    keys._effect_only = False  # the general path
    slow = keys.build(before, after, imitator)
    np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast_moved, keys.build(before, after, moved), rtol=1e-12,
                               atol=1e-12)
    np.testing.assert_array_equal(keys.prepare(before, after)(imitator), slow)  # the fallback


def test_prepared_effect_key_checks_the_imitator_poses():
    from alice_gym.alice.loop import EffectKey

    keys = EffectKey(KeyBuilder(("model_effect",)), "imitator")
    key_of = keys.prepare(np.zeros((3, 3)), np.ones((3, 3)))
    with pytest.raises(ConfigurationError, match="imitator_poses"):
        key_of(None)
    with pytest.raises(ConfigurationError, match="imitator_poses"):
        key_of(np.zeros((2, 3)))
    world = EffectKey(KeyBuilder(("model_effect",)), "world").prepare(np.zeros((3, 3)),
                                                                       np.ones((3, 3)))
    k1 = world(None)
    k1[0] = 99.0  # each call returns a fresh array
    assert world(None)[0] == 1.0


def test_accepts_key_dim_matches_key_dim_for_some_object_count() -> None:
    for parts in (("model_effect",), ("model_effect", "model_pose"), ("proprioception",),
                  ("imitator_pose", "proprioception")):  # fmt: skip
        for encoding in ("sincos", "wrapped"):
            kb = KeyBuilder(parts, angle_encoding=encoding)
            formed = {kb.key_dim(n, p) for n in range(1, 41) for p in range(0, 41)}
            for d in range(1, 41):
                assert kb.accepts_key_dim(d) == (d in formed), (parts, encoding, d)


def test_from_key_config_accepts_the_loops_effect_frame_and_checks_it() -> None:
    from alice_gym.alice.keys import KEY_CONFIG_EFFECT_FRAMES
    from alice_gym.alice.loop import EFFECT_FRAMES, EffectKey

    assert KEY_CONFIG_EFFECT_FRAMES == tuple(f for f in EFFECT_FRAMES if f != "auto")
    kb = KeyBuilder(("model_effect", "imitator_pose"), angle_scale=0.3)
    for frame in KEY_CONFIG_EFFECT_FRAMES:
        config = EffectKey(kb, frame).to_dict()
        assert KeyBuilder.from_key_config(config).to_dict() == kb.to_dict()
    with pytest.raises(ConfigurationError, match="unknown effect_frame 'auto'"):
        KeyBuilder.from_key_config({**kb.to_dict(), "effect_frame": "auto"})
    with pytest.raises(ConfigurationError, match="unknown field"):
        KeyBuilder.from_key_config({**kb.to_dict(), "colour": "red"})


@pytest.mark.parametrize(
    "field, value, argument",
    [("weights", [1.0], "weights"), ("weights", "model_effect", "weights"),
     ("parts", 5, "parts"), ("parts", [["model_effect"]], "parts"),
     ("angle_scale", True, "angle_scale"), ("length_scale", 10**400, "length_scale"),
     ("version", True, "key_config")],
)  # fmt: skip
def test_from_dict_rejects_wrong_types_with_the_projects_error(field, value, argument) -> None:
    with pytest.raises(ConfigurationError) as info:
        KeyBuilder.from_dict({**KeyBuilder().to_dict(), field: value})
    assert info.value.argument == argument
