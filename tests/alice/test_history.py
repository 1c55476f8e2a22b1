"""Tests of the history and the history mechanism (report 5.4)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st

from alice_gym.alice.history import History, HistoryMechanism
from alice_gym.alice.keys import KeyBuilder
from alice_gym.alice.library import CorrespondenceLibrary
from alice_gym.core.errors import ConfigurationError

KB = KeyBuilder(angle_encoding="wrapped", angle_scale=1.0)
KEY_FN = KB.history_key_fn()


def effect_key(dx: float, dy: float = 0.0, dtheta: float = 0.0) -> np.ndarray:
    return KB.build(np.zeros((1, 3)), np.array([[dx, dy, dtheta]]))


class World:
    """One object moved by displacement actions ``(dx, dy, dtheta)``."""

    def __init__(self, history: History) -> None:
        self.pose = np.zeros((1, 3))
        self.history = history

    def step(self, action) -> None:
        action = np.asarray(action, dtype=np.float64)
        before = self.pose.copy()
        self.pose = before + action[None, :]
        self.history.append(action, before, self.pose)

    def noise(self, rng: np.random.Generator, n: int) -> None:
        # never moves in x and always moves +y: no window containing noise matches an x-effect
        for _ in range(n):
            self.step([0.0, rng.uniform(0.2, 0.5), 0.0])

    def reset(self, jump: tuple[float, float] | None = None) -> None:
        """A discontinuity: far away, or (``jump``) a small teleport."""
        if jump is None:
            self.pose = np.array([[10.0, 10.0, 0.0]])
        else:
            self.pose = self.pose + [[jump[0], jump[1], 0.0]]


def test_history_window_forgets_old_steps_and_memory_is_bounded() -> None:
    h = History(window=10)
    assert len(h) == 0 and h.nbytes == 0
    w = World(h)
    w.step([0.0, 0.0, 0.0])
    size = h.nbytes
    for i in range(1, 25):
        w.step([float(i), 0.0, 0.0])
    assert len(h) == 10 and h.total == 25 and h.first_step == 15
    assert h.actions[:, 0].tolist() == [float(i) for i in range(15, 25)]
    assert h.steps.tolist() == list(range(15, 25))
    assert h.nbytes == size
    assert h.poses.shape == (11, 1, 3)
    np.testing.assert_array_equal(h.poses[1:], h.states_after)
    assert h.segment_starts.tolist() == [0] * 10
    h.clear()
    assert len(h) == 0 and h.nbytes == size


def test_history_continuity_segments_and_validation() -> None:
    h = History(window=20)
    w = World(h)
    for _ in range(3):
        w.step([0.1, 0.0, 0.0])
    w.reset()
    for _ in range(2):
        w.step([0.1, 0.0, 0.0])
    assert h.continuous.tolist() == [False, True, True, False, True]
    assert h.segment_starts.tolist() == [0, 0, 0, 3, 3]
    with pytest.raises(ConfigurationError) as info:
        h.append([0.0, 0.0], np.zeros((1, 3)), np.zeros((1, 3)))
    assert info.value.argument == "action"
    with pytest.raises(ConfigurationError):
        h.append([0.0, 0.0, 0.0], np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ConfigurationError):
        h.append([0.0, 0.0, 0.0], np.zeros((1, 3)), np.zeros((1, 3)), context=[1.0])
    with pytest.raises(ConfigurationError):
        History(window=0)


def _planted(rng, history_window=1000, plant=((0.1, 0, 0),) * 3, before=40, after=40):
    h = History(window=history_window)
    w = World(h)
    w.noise(rng, before)
    start = len(h)
    for a in plant:
        w.step(a)
    w.noise(rng, after)
    return h, w, start


def test_mining_finds_a_planted_subsequence_amid_noise() -> None:
    rng = np.random.default_rng(0)
    h, _, start = _planted(rng)
    lib = CorrespondenceLibrary(0.01)
    entry = lib.create(effect_key(0.3), np.full((6, 3), [0.05, 0.0, 0.0]), "random")
    lib.create(effect_key(-5.0), np.zeros((1, 3)), "random")  # an entry nothing matches
    mech = HistoryMechanism(max_length=20, retention="shortest", keep=5)
    matches = mech.find_matches(h, lib, KEY_FN)
    assert list(zip(matches.start, matches.end, matches.entry_id)) == [(start, start + 3, 0)]
    assert mech.mine(h, lib, KEY_FN, exposure=9) == 1
    new = entry.sequences[-1]
    assert new.source == "history" and new.created == 9 and new.created_step == start
    np.testing.assert_array_equal(new.actions, np.full((3, 3), [0.1, 0.0, 0.0]))
    assert mech.mine(h, lib, KEY_FN) == 0  # no duplicate added on a second pass
    assert len(entry.sequences) == 2
    assert mech.find_matches(h, lib, KEY_FN, since=h.total).start.size == 0
    assert mech.find_matches(h, lib, KEY_FN, since=start + 2).start.size == 1


def test_mining_respects_max_length_and_discontinuities() -> None:
    rng = np.random.default_rng(1)
    h, _, _ = _planted(rng)
    lib = CorrespondenceLibrary(0.01)
    lib.create(effect_key(0.3), np.zeros((1, 3)))
    assert HistoryMechanism(max_length=2).mine(h, lib, KEY_FN) == 0
    assert HistoryMechanism(max_length=3, min_length=3).mine(h, lib, KEY_FN) == 1
    # a teleport in the middle: start and end poses differ by the key's effect, but the
    # two actions around the jump did not cause it, so they are no correspondence
    h2 = History(window=100)
    w = World(h2)
    w.noise(rng, 5)
    w.step([0.1, 0.0, 0.0])
    w.reset(jump=(0.1, 0.0))
    w.step([0.1, 0.0, 0.0])
    w.noise(rng, 5)
    assert HistoryMechanism().find_matches(h2, lib, KEY_FN).start.size == 0
    assert h2.segment_starts.tolist() == [0] * 6 + [6] * 6


def test_shortest_retention_keeps_the_shortest() -> None:
    rng = np.random.default_rng(2)
    h = History(window=500)
    w = World(h)
    w.noise(rng, 10)
    for _ in range(3):
        w.step([0.1, 0.0, 0.0])
    w.noise(rng, 10)
    w.step([0.15, 0.0, 0.0])
    w.step([0.15, 0.0, 0.0])
    w.noise(rng, 10)
    lib = CorrespondenceLibrary(0.01)
    entry = lib.create(effect_key(0.3), np.full((6, 3), [0.05, 0.0, 0.0]), "analytic")
    mech = HistoryMechanism(max_length=10, retention="shortest", keep=1)
    assert mech.mine(h, lib, KEY_FN) == 1
    assert len(entry.sequences) == 1
    np.testing.assert_array_equal(entry.sequences[0].actions, np.full((2, 3), [0.15, 0.0, 0.0]))
    keep2 = CorrespondenceLibrary(0.01)
    e2 = keep2.create(effect_key(0.3), np.full((6, 3), [0.05, 0.0, 0.0]), "analytic")
    assert HistoryMechanism(max_length=10, retention="shortest", keep=2).mine(h, keep2, KEY_FN) == 2
    assert sorted(s.length for s in e2.sequences) == [2, 3]


def test_best_retention_keeps_best_k_by_value() -> None:
    rng = np.random.default_rng(3)
    h = History(window=500)
    w = World(h)
    residuals = [0.008, 0.001, 0.006, 0.004]
    for r in residuals:  # one-step effects 0.3 + r, all within the 0.01 threshold
        w.noise(rng, 5)
        w.step([0.3 + r, 0.0, 0.0])
    w.noise(rng, 5)
    lib = CorrespondenceLibrary(0.01)
    entry = lib.create(effect_key(0.3), np.full((6, 3), [0.05, 0.0, 0.0]), "analytic", value=0.05)
    mech = HistoryMechanism(max_length=5, retention="best", keep=2)
    assert mech.mine(h, lib, KEY_FN) == 2
    kept = sorted(round(float(s.actions[0, 0]) - 0.3, 6) for s in entry.sequences)
    assert kept == [0.001, 0.004]
    # a custom value function: prefer the largest x step
    lib2 = CorrespondenceLibrary(0.01)
    e2 = lib2.create(effect_key(0.3), np.full((6, 3), [0.05, 0.0, 0.0]), "analytic")
    mech2 = HistoryMechanism(
        max_length=5, retention="best", keep=1, value_fn=lambda a, k, ek: -float(a[:, 0].sum())
    )
    assert mech2.mine(h, lib2, KEY_FN) == 1
    assert len(e2.sequences) == 1 and e2.sequences[0].actions[0, 0] == pytest.approx(0.308)


def test_window_forgets_planted_sequence() -> None:
    rng = np.random.default_rng(4)
    h, w, _ = _planted(rng, history_window=50, before=5, after=5)
    lib = CorrespondenceLibrary(0.01)
    lib.create(effect_key(0.3), np.zeros((1, 3)))
    mech = HistoryMechanism(max_length=10)
    assert len(mech.find_matches(h, lib, KEY_FN)) == 1
    w.noise(rng, 60)  # the plant falls out of the 50-step window
    size = h.nbytes
    assert len(h) == 50 and h.nbytes == size
    assert mech.mine(h, lib, KEY_FN) == 0


def test_key_fn_shape_is_checked_and_loop_mode_agrees() -> None:
    rng = np.random.default_rng(5)
    h, _, start = _planted(rng, before=8, after=8)
    lib = CorrespondenceLibrary(0.01)
    lib.create(effect_key(0.3), np.zeros((1, 3)))
    with pytest.raises(ConfigurationError) as info:
        HistoryMechanism().find_matches(h, lib, lambda a, b: np.zeros((3, 2)))
    assert info.value.argument == "key_fn"
    loop = HistoryMechanism(max_length=10, vectorized=False).find_matches(h, lib, KEY_FN)
    assert list(zip(loop.start, loop.end)) == [(start, start + 3)]
    with pytest.raises(ConfigurationError):
        HistoryMechanism(max_length=3, min_length=4)
    with pytest.raises(ConfigurationError, match="'shortest' or 'best'"):
        HistoryMechanism(retention="longest")


def test_context_is_passed_to_key_fn() -> None:
    kb = KeyBuilder(parts=("model_effect", "proprioception"), angle_encoding="wrapped")
    h = History(window=50)
    pose = np.zeros((1, 3))
    for i in range(6):
        after = pose + [[0.1, 0.0, 0.0]]
        h.append([0.1, 0.0, 0.0], pose, after, context=[float(i)])
        pose = after
    lib = CorrespondenceLibrary(0.01)
    lib.create(
        kb.build(np.zeros((1, 3)), np.array([[0.2, 0.0, 0.0]]), None, [3.0]), np.zeros((1, 3))
    )
    mech = HistoryMechanism(max_length=5, use_context=True)
    m = mech.find_matches(h, lib, kb.history_key_fn())
    assert list(zip(m.start, m.end)) == [(3, 5)]  # two steps starting where the context is 3


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    steps=st.lists(st.tuples(st.integers(-1, 1), st.integers(-1, 1)), min_size=5, max_size=30),
    entry_cells=st.lists(
        st.tuples(st.integers(-3, 3), st.integers(-3, 3)), min_size=5, max_size=49, unique=True
    ),  # fmt: skip
    max_length=st.integers(1, 8),
    min_length=st.integers(1, 3),
    resets=st.dictionaries(
        st.integers(1, 12), st.tuples(st.integers(-1, 1), st.integers(-1, 1)), max_size=3
    ),  # fmt: skip
    chunk_pairs=st.sampled_from([1, 7, 100000]),
)
def test_find_matches_equals_exhaustive_search(
    steps, entry_cells, max_length, min_length, resets, chunk_pairs
) -> None:
    min_length = min(min_length, max_length)
    h = History(window=25)  # also exercises forgetting
    w = World(h)
    for i, (dx, dy) in enumerate(steps):
        if i in resets:
            w.reset(jump=(0.1 * resets[i][0] + 1e-3, 0.1 * resets[i][1]))
        w.step([0.1 * dx, 0.1 * dy, 0.0])
    lib = CorrespondenceLibrary(0.01)
    for cx, cy in entry_cells:
        lib.create(effect_key(0.1 * cx, 0.1 * cy), np.zeros((1, 3)))
    mech = HistoryMechanism(max_length=max_length, min_length=min_length, chunk_pairs=chunk_pairs)
    found = mech.find_matches(h, lib, KEY_FN)
    got = sorted(zip(found.start.tolist(), found.end.tolist(), found.entry_id.tolist()))
    before, after, seg = h.states_before, h.states_after, h.segment_starts
    expected = []
    for e in range(1, len(h) + 1):
        for s in range(e - 1, -1, -1):
            if not min_length <= e - s <= max_length or s < seg[e - 1]:
                continue
            entry = lib.lookup(KEY_FN(before[s], after[e - 1]))
            if entry is not None:
                expected.append((s, e, entry.id))
    assert got == sorted(expected)
    note(f"{len(expected)} matches, segments {sorted(set(seg.tolist()))}")


def _history_arrays(h: History) -> dict[str, np.ndarray | int | None]:
    out: dict[str, np.ndarray | int | None] = {"len": len(h), "total": h.total}
    if len(h):
        out.update(actions=h.actions, before=h.states_before, after=h.states_after,
                   continuous=h.continuous, steps=h.steps, contexts=h.contexts)
    return out


@settings(max_examples=60, deadline=None)
@given(
    blocks=st.lists(
        st.tuples(st.integers(0, 9), st.booleans(), st.sampled_from([0.0, 1e-12, 0.5])),
        min_size=1, max_size=8,
    ),  # fmt: skip
    window=st.integers(1, 12),
    with_context=st.booleans(),
)
def test_extend_equals_appending_each_step(blocks, window, with_context) -> None:
    """``extend`` is exactly ``L`` appends: ring wrap-around, forgetting, continuity, contexts."""
    rng = np.random.default_rng(len(blocks) * 31 + window)
    one, bulk = History(window), History(window)
    pose = np.zeros((2, 3))
    for length, _, jump in blocks:
        pose = pose + jump  # 0: continues; 1e-12: within tolerance; 0.5: a discontinuity
        actions = rng.uniform(-1, 1, (length, 2)).astype(np.float32)
        poses = np.concatenate([pose[None], pose[None] + np.cumsum(
            rng.uniform(-0.1, 0.1, (length, 2, 3)), axis=0)])  # fmt: skip
        ctx = rng.uniform(size=(length, 4)) if with_context else None
        for t in range(length):
            one.append(actions[t], poses[t], poses[t + 1], None if ctx is None else ctx[t])
        bulk.extend(actions, poses, ctx)
        pose = poses[-1]
        a, b = _history_arrays(one), _history_arrays(bulk)
        assert a.keys() == b.keys()
        for key in a:
            if a[key] is None or isinstance(a[key], int):
                assert a[key] == b[key], key
            else:
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_extend_validates_the_whole_block_before_writing() -> None:
    h = History(10)
    h.extend(np.zeros((2, 2)), np.zeros((3, 1, 3)))
    with pytest.raises(ConfigurationError, match="poses"):
        h.extend(np.zeros((2, 2)), np.zeros((2, 1, 3)))  # one pose row short
    bad = np.zeros((3, 1, 3))
    bad[2, 0, 0] = np.nan
    with pytest.raises(ConfigurationError, match="NaN"):
        h.extend(np.zeros((2, 2)), bad)
    with pytest.raises(ConfigurationError, match="actions"):
        h.extend(np.zeros((2, 3)), np.zeros((3, 1, 3)))  # 3 action components, 2 stored
    with pytest.raises(ConfigurationError, match="contexts"):
        h.extend(np.zeros((2, 2)), np.zeros((3, 1, 3)), np.zeros((2, 4)))  # none before
    assert len(h) == 2 and h.total == 2  # nothing half-written
