"""Critical-point extraction (report 9.2.1): correctness, noise robustness, speed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from alice_gym.core import scenarios
from alice_gym.core.demonstration import Demonstration
from alice_gym.core.errors import InputError
from alice_gym.core.scenarios import min_jerk
from alice_gym.core.subgoals import PRESETS, critical_points_per_object, extract_subgoals

RATE = 240.0
SIGMA = 0.0008  # m, LIBERTY static accuracy
SIGMA_TH = math.radians(0.15)
SEEDS = list(range(1, 13))  # 12 noise draws


def synth(moves, duration=2.5, start=(0.15, 0.15, 0.0), seed=None, rate=RATE, extra=None):
    """One red block (plus optional still extras); moves: (t0, dur, dx, dy, dtheta_deg)."""
    t = np.arange(0.0, duration, 1.0 / rate)
    objs = [("red", start)] + list(extra or [])
    poses = np.zeros((t.size, len(objs), 3))
    for i, (_, p) in enumerate(objs):
        poses[:, i] = p
    for t0, dur, dx, dy, dth in moves:
        s = min_jerk((t - t0) / dur)
        poses[:, 0, 0] += dx * s
        poses[:, 0, 1] += dy * s
        poses[:, 0, 2] += math.radians(dth) * s
    if seed is not None:
        rng = np.random.default_rng(seed)
        poses[..., :2] += rng.normal(0, SIGMA, poses[..., :2].shape)
        poses[..., 2] += rng.normal(0, SIGMA_TH, poses[..., 2].shape)
    names = tuple(n for n, _ in objs)
    return Demonstration(names, t, poses, [[0.10, 0.08]] + [[0.08, 0.05]] * (len(objs) - 1))


STRAIGHT = [(0.5, 0.7, 0.12, 0.0, 0.0)]
L_SHAPE = [(0.5, 0.6, 0.12, 0.0, 0.0), (1.1, 0.5, 0.0, 0.10, 0.0)]  # no pause at the corner


@pytest.mark.parametrize("seed", [None, *SEEDS])
def test_noise_on_still_objects_never_makes_critical_points(seed: int | None) -> None:
    demo = synth([], duration=4.0, seed=seed,
                 extra=[("green", (0.35, 0.35, 1.0)), ("blue", (0.35, 0.15, -2.0))])
    for g in ("fine", "coarse"):
        per = critical_points_per_object(demo, g)
        assert all(p.size == 0 for p in per)
        assert list(extract_subgoals(demo, g).frames) == [0, demo.n_frames - 1]


@pytest.mark.parametrize("seed", [None, *SEEDS[:6]])
def test_straight_move_gives_start_and_stop(seed: int | None) -> None:
    demo = synth(STRAIGHT, seed=seed, extra=[("green", (0.35, 0.35, 0.0))])
    sg = extract_subgoals(demo, "fine")
    assert len(sg) == 4
    start, stop = sg.frames[1], sg.frames[2]
    assert abs(demo.times[start] - 0.5) < 0.06
    assert abs(demo.times[stop] - 1.2) < 0.06
    # the poses at the critical points are the rest poses (up to the noise)
    tol = 1e-4 if seed is None else 4 * SIGMA
    assert np.allclose(sg.poses[1, 0, :2], [0.15, 0.15], atol=tol)
    assert np.allclose(sg.poses[2, 0, :2], [0.27, 0.15], atol=tol)
    assert [list(p) for p in critical_points_per_object(demo)] == [[start, stop], []]
    assert np.array_equal(sg.times, demo.times[sg.frames])
    raw = extract_subgoals(demo, "fine", denoise=False)
    assert np.array_equal(raw.poses, demo.poses[raw.frames])
    # denoised: an object at rest has one pose over its whole still interval, nearer
    # the truth than any single noisy frame is expected to be
    green = sg.poses[:, 1]
    assert np.all(green == green[0])
    assert np.allclose(green[0], [0.35, 0.35, 0.0], atol=tol / 4 if seed is not None else 1e-9)
    assert np.array_equal(sg.poses[0, 0], sg.poses[1, 0])
    assert np.array_equal(sg.poses[2, 0], sg.poses[3, 0])


@pytest.mark.parametrize("seed", [None, *SEEDS[:6]])
def test_l_shaped_move_has_a_corner_point(seed: int | None) -> None:
    demo = synth(L_SHAPE, seed=seed)
    fine = extract_subgoals(demo, "fine")
    assert len(fine) == 5  # first, start, corner, stop, last
    corner = fine.frames[2]
    assert abs(demo.times[corner] - 1.1) < 0.03
    assert np.allclose(fine.poses[2, 0, :2], [0.27, 0.15], atol=0.002)
    assert len(extract_subgoals(demo, "fine", direction_threshold=120.0)) == 4  # 90 < 120
    straight = synth(STRAIGHT, seed=seed)
    assert len(extract_subgoals(straight, "fine")) == 4


@pytest.mark.parametrize("seed", [None, *SEEDS[:6]])
def test_gentle_turn_only_fine(seed: int | None) -> None:
    a = math.radians(25.0)
    demo = synth([(0.5, 0.5, 0.07, 0.0, 0.0),
                  (0.8, 0.5, 0.06 * math.cos(a), 0.06 * math.sin(a), 0.0)], seed=seed)
    assert len(extract_subgoals(demo, "fine")) == 5
    assert len(extract_subgoals(demo, "coarse")) == 4


@pytest.mark.parametrize("seed", [None, *SEEDS[:6]])
def test_rotation_in_place(seed: int | None) -> None:
    demo = synth([(0.5, 0.8, 0.0, 0.0, 35.0)], start=(0.25, 0.25, 0.0), seed=seed)
    fine = extract_subgoals(demo, "fine")  # start, 10, 20, 30 degrees, stop
    assert len(fine) == 2 + 5
    # each point is just over the threshold (10 deg) past the previous one
    steps = np.diff(np.degrees(fine.poses[1:5, 0, 2]))
    assert np.all(steps > 10.0 - 0.6) and np.all(steps < 10.0 + 1.0), steps
    assert len(extract_subgoals(demo, "coarse")) == 2 + 3
    assert len(extract_subgoals(demo, "custom", direction_threshold=45,
                                rotation_threshold=40)) == 2 + 2


def test_end_preset() -> None:
    demo = scenarios.load("report-run1").demonstration
    sg = extract_subgoals(demo, "end")
    assert list(sg.frames) == [0, demo.n_frames - 1]
    assert sg.granularity == "end" and math.isinf(sg.direction_threshold)
    assert all(p.size == 0 for p in critical_points_per_object(demo, "end"))


EXPECTED = {"report-run1": {"fine": 11, "coarse": 9, "end": 2},
            "report-run2": {"fine": 11, "coarse": 10, "end": 2}}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_counts_do_not_depend_on_the_noise_draw(name: str) -> None:
    for seed in [None, scenarios.DEFAULT_SEED, *SEEDS]:
        demo = scenarios.generate(name, seed).demonstration
        counts = {g: len(extract_subgoals(demo, g)) for g in PRESETS}
        assert counts == EXPECTED[name], f"seed {seed}"


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bundled_counts_and_ordering(name: str) -> None:
    demo = scenarios.load(name).demonstration
    n = {g: len(extract_subgoals(demo, g)) for g in PRESETS}
    assert n == EXPECTED[name]
    assert n["fine"] >= n["coarse"] >= n["end"]
    previous = math.inf
    for d in (5.0, 10.0, 15.0, 30.0, 45.0, 90.0, 180.0, math.inf):
        k = len(extract_subgoals(demo, "fine", direction_threshold=d))
        assert k <= previous
        previous = k
    previous = math.inf
    for r in (2.0, 5.0, 10.0, 20.0, 40.0, math.inf):
        k = len(extract_subgoals(demo, "fine", rotation_threshold=r))
        assert k <= previous
        previous = k


def test_run1_red_rotation_points_are_spaced_by_the_threshold() -> None:
    demo = scenarios.load("report-run1").demonstration
    red = critical_points_per_object(demo, "fine")[0]
    theta = np.degrees(np.unwrap(demo.poses[red, 0, 2]))
    steps = np.diff(theta)
    assert steps.size == 4  # start, 10, 20, 30 degrees, stop (35)
    assert np.allclose(steps[:3], 10.0, atol=1.0)


def test_granularity_names_and_validation() -> None:
    demo = synth(STRAIGHT)
    assert extract_subgoals(demo).granularity == "fine"
    assert extract_subgoals(demo, "coarse", direction_threshold=45.0).granularity == "coarse"
    sg = extract_subgoals(demo, "coarse", direction_threshold=20.0)
    assert sg.granularity == "custom"
    assert (sg.direction_threshold, sg.rotation_threshold) == (20.0, PRESETS["coarse"][1])
    sg = extract_subgoals(demo, rotation_threshold=5)
    assert sg.granularity == "custom" and sg.direction_threshold == PRESETS["fine"][0]
    with pytest.raises(InputError, match=r"'fine', 'coarse' or 'end'") as info:
        extract_subgoals(demo, "medium")
    assert info.value.argument == "granularity"
    for bad in (-1.0, 0.0, math.nan):
        with pytest.raises(InputError, match="positive number of degrees"):
            extract_subgoals(demo, direction_threshold=bad)
        with pytest.raises(InputError, match="positive number of degrees"):
            extract_subgoals(demo, rotation_threshold=bad)
    with pytest.raises(InputError, match="takes no thresholds"):
        extract_subgoals(demo, "end", direction_threshold=10.0)
    with pytest.raises(InputError, match="needs both"):
        extract_subgoals(demo, "custom", direction_threshold=10.0)
    with pytest.raises(InputError, match="merge_window"):
        extract_subgoals(demo, merge_window=-1.0)
    with pytest.raises(InputError, match="speed_threshold"):
        extract_subgoals(demo, speed_threshold=0.0)


def test_explicit_speed_threshold_hides_slow_moves() -> None:
    demo = synth([(0.5, 1.5, 0.03, 0.0, 0.0)])  # peak ~3.75 cm/s
    assert len(extract_subgoals(demo)) == 4
    assert len(extract_subgoals(demo, speed_threshold=0.1)) == 2


def test_uneven_frame_times() -> None:
    base = synth(L_SHAPE, seed=5)
    rng = np.random.default_rng(0)
    times = base.times + rng.uniform(-0.3, 0.3, base.n_frames) / RATE
    demo = base.replace(times=times)
    assert len(extract_subgoals(demo, "fine")) == 5


def test_merge_window_merges_close_events() -> None:
    # red stops at 1.2 s and green starts 20 ms later: one synchronised critical point
    t = np.arange(0.0, 2.5, 1 / RATE)
    poses = np.zeros((t.size, 2, 3))
    poses[:, 0] = (0.15, 0.15, 0.0)
    poses[:, 1] = (0.35, 0.35, 0.0)
    poses[:, 0, 0] += 0.1 * min_jerk((t - 0.5) / 0.7)
    poses[:, 1, 1] -= 0.1 * min_jerk((t - 1.22) / 0.7)
    demo = Demonstration(("red", "green"), t, poses, [[0.1, 0.08], [0.08, 0.05]])
    assert len(extract_subgoals(demo)) == 5  # first, red start, red stop = green start, ...
    assert len(extract_subgoals(demo, merge_window=0.0)) == 6


def test_large_demonstration_keeps_every_objects_net_motion() -> None:
    """20 objects, 10,000 frames, noisy: the extracted end poses carry each object's net move.

    (Speed is measured by ``benchmarks/core.py``, not asserted here.)
    """
    rng = np.random.default_rng(1)
    n_t, n_obj = 10_000, 20
    t = np.arange(n_t) / RATE
    grid = np.array([(0.05 + 0.09 * (i % 5), 0.06 + 0.12 * (i // 5)) for i in range(n_obj)])
    poses = np.zeros((n_t, n_obj, 3))
    poses[..., :2] = grid[None]
    for i in range(n_obj):  # each object makes four 2 cm moves along x, net +4 cm
        for t0, sign in zip(rng.uniform(0, t[-1] - 1, 4), (1.0, -1.0, 1.0, 1.0)):
            poses[:, i, 0] += sign * 0.02 * min_jerk((t - t0) / 0.5)
    poses[..., :2] += rng.normal(0, SIGMA, poses[..., :2].shape)
    fps = np.full((n_obj, 2), [0.04, 0.04])
    big = Demonstration(tuple(f"o{i}" for i in range(n_obj)), t, poses, fps)
    fine = extract_subgoals(big, "fine")
    assert len(fine) > 2 * n_obj  # most moves separate from the others
    sg = extract_subgoals(big, "end")
    net = sg.poses[-1] - sg.poses[0]
    np.testing.assert_allclose(net[:, 0], 0.04, atol=0.002)
    np.testing.assert_allclose(net[:, 1], 0.0, atol=0.002)
