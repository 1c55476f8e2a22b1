"""Sub-goal granularity: critical points of a demonstration (report 9.2.1).

The report's method: drop the frames where nothing moves, find for every
object the frames where the direction of its motion or its orientation changes
by more than a threshold (one for direction, one for rotation), then
"synchronise" them by taking the union over objects.  Real captures are noisy
(the LIBERTY's static accuracy is 0.08 cm RMS per axis and 0.15 deg RMS,
report 7.2.1), so raw frame-to-frame differences cannot be used; here:

1. **Smoothing.**  Velocities, angular velocities and smoothed angles come from
   a local linear least-squares fit over a sliding window of
   ``smoothing_window`` seconds (0.15 s, 37 frames at 240 Hz), computed with
   cumulative sums: linear in frames x objects, and correct for uneven frame
   times.
2. **Noise-aware motion detection.**  The position and angle noise of each
   object is estimated robustly from second differences (median absolute
   value), and turned into the exact noise of the fitted velocity at every
   frame.  An object translates while its fitted speed exceeds
   ``max(speed floor, 7 noise sigmas)`` (hysteresis: the interval extends while
   it exceeds half of that); likewise for rotation.  Still noise stays below
   7 sigma with probability ``1 - exp(-24.5)`` per frame, so it never makes a
   move.  Moves shorter than 2 mm (or 1 degree) are ignored.  Consequence:
   motion slower than the floors (1 cm/s, 2 deg/s) counts as still.
3. **Critical points per object**: the start and stop of every translation and
   rotation; inside a translation, every frame where the heading of the fitted
   velocity (taken only where the speed is at least half the move's peak, so
   that it is well defined) has turned by more than ``direction_threshold``
   since the last such point, placed at the slowest frame of the turn; and
   every frame where the smoothed orientation has changed by more than
   ``rotation_threshold`` since the last such point.
4. **Synchronisation**: the union over objects plus the first and last frame;
   critical frames within ``merge_window`` (50 ms) of the first frame of a
   group are merged into one (the first or last frame if the group holds it,
   else the group's last "stop" event, else its earliest frame); groups are
   not chained, so dense events (tiny thresholds) thin out rather than
   collapse.

Presets (thresholds in degrees):

======== ========= ======== ==========================================
preset   direction rotation
======== ========= ======== ==========================================
fine     15        10       every start/stop, turns and rotations
coarse   45        30       the report's run 2 used a larger direction threshold
end      -         -        the first and last frame only
======== ========= ======== ==========================================

Explicit ``direction_threshold`` / ``rotation_threshold`` override the
preset's value; the result's ``granularity`` is then ``"custom"`` whenever a
threshold differs from the preset's (so that a label never misdescribes the
thresholds actually used), and stays the preset's name when the explicit value
equals it.  ``granularity="custom"`` requires both thresholds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alice_gym.core.demonstration import Demonstration
from alice_gym.core.errors import InputError, choices_text
from alice_gym.core.types import Subgoals
from alice_gym.core.validate import check_flag, resolve_options

__all__ = [
    "extract_subgoals",
    "SubgoalOptions",
    "critical_points_per_object",
    "resolve_granularity",
    "motion_profile",
    "PRESETS",
    "GRANULARITIES",
]

#: Preset name -> (direction threshold, rotation threshold), degrees.
PRESETS: dict[str, tuple[float, float]] = {
    "fine": (15.0, 10.0),
    "coarse": (45.0, 30.0),
    "end": (math.inf, math.inf),
}
#: The granularity presets, finest first.
GRANULARITIES: tuple[str, ...] = tuple(PRESETS)

SPEED_FLOOR = 0.01  # m/s
ANGULAR_SPEED_FLOOR = math.radians(2.0)  # rad/s
NOISE_SIGMAS = 7.0
MIN_MOVE = 0.002  # m
MIN_ROTATION = math.radians(1.0)  # rad
RELIABLE_HEADING_FRACTION = 0.5

_START, _STOP, _CHANGE = 0, 1, 2


def resolve_granularity(
    granularity: str = "fine",
    direction_threshold: float | None = None,
    rotation_threshold: float | None = None,
) -> tuple[str, float, float]:
    """Validate a preset and optional thresholds; returns ``(name, direction, rotation)`` deg.

    Raises:
        InputError: unknown preset (listing the valid ones), or a negative, zero
            or NaN threshold, or thresholds combined with ``"end"``.
    """
    valid = list(PRESETS)
    if not isinstance(granularity, str) or granularity not in (*valid, "custom"):
        raise InputError(f"unknown granularity {granularity!r}; valid presets are "
                         f"{choices_text(valid)} (or 'custom' with both thresholds)",
                         argument="granularity")
    for name, value in (("direction_threshold", direction_threshold),
                        ("rotation_threshold", rotation_threshold)):
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or math.isnan(value) or value <= 0:
            raise InputError(f"must be a positive number of degrees (inf for never), got "
                             f"{value!r}", argument=name)
    if granularity == "custom":
        if direction_threshold is None or rotation_threshold is None:
            raise InputError("granularity 'custom' needs both direction_threshold and "
                             "rotation_threshold", argument="granularity")
        return "custom", float(direction_threshold), float(rotation_threshold)
    if granularity == "end":
        if direction_threshold is not None or rotation_threshold is not None:
            raise InputError("granularity 'end' keeps only the first and last frame and takes "
                             "no thresholds", argument="granularity")
        return "end", math.inf, math.inf
    d0, r0 = PRESETS[granularity]
    d = d0 if direction_threshold is None else float(direction_threshold)
    r = r0 if rotation_threshold is None else float(rotation_threshold)
    name = granularity if (d, r) == (d0, r0) else "custom"
    return name, d, r


def _window_fits(
    t: NDArray[np.float64], y: NDArray[np.float64], half: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Local linear fits over frames ``[i-half, i+half]`` (clipped) for every column of ``y``.

    Returns ``(value at t_i, slope, sqrt(sum (t - mean t)^2))``; ``y`` is ``(T, C)``.
    """
    n_t = t.shape[0]
    half = min(int(half), n_t)
    tc = t - t[0]
    yc = y - y[0]
    zero = np.zeros(1)

    def csum(a: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a, axis=0)])

    idx = np.arange(n_t)
    lo = np.clip(idx - half, 0, n_t - 1)
    hi = np.clip(idx + half, 0, n_t - 1) + 1
    n = (hi - lo).astype(np.float64)
    c1 = np.concatenate([zero, np.cumsum(tc)])
    c2 = np.concatenate([zero, np.cumsum(tc * tc)])
    s1 = c1[hi] - c1[lo]
    s2 = c2[hi] - c2[lo]
    cy = csum(yc)
    cty = csum(tc[:, None] * yc)
    sy = cy[hi] - cy[lo]
    sty = cty[hi] - cty[lo]
    sxx = np.maximum(s2 - s1 * s1 / n, 1e-300)
    sxy = sty - s1[:, None] * sy / n[:, None]
    slope = sxy / sxx[:, None]
    value = sy / n[:, None] + slope * (tc - s1 / n)[:, None] + y[0]
    return value, slope, np.sqrt(sxx)


def _noise_sigma(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Robust per-column noise sigma from second differences ``(T, C) -> (C,)``."""
    if a.shape[0] < 3:
        return np.zeros(a.shape[1:])
    d2 = np.abs(np.diff(a, n=2, axis=0))
    return np.asarray(np.median(d2, axis=0) / 0.6745 / math.sqrt(6.0))


def motion_profile(
    demo: Demonstration, smoothing_window: float = 0.15
) -> dict[str, NDArray[np.float64]]:
    """Smoothed motion of every object: the detector's raw material.

    Returns a dict of ``(T, N)`` arrays: ``speed`` (m/s), ``vx``, ``vy``,
    ``angular_speed`` (rad/s, signed ``omega`` too), ``theta`` (smoothed,
    unwrapped, rad) and the 1-sigma noise of the fitted ``speed_noise`` /
    ``angular_noise`` at every frame.
    """
    _check_demo(demo)
    _check_windows(smoothing_window, 0.0)
    t = np.asarray(demo.times, dtype=np.float64)
    n_t, n_obj = demo.n_frames, demo.n_objects
    dt = float(np.median(np.diff(t)))
    # at most the whole demonstration (a huge window over tiny steps must not overflow)
    half = max(1, int(round(min(float(n_t), smoothing_window / dt / 2.0))))
    theta = np.unwrap(demo.poses[..., 2], axis=0)
    cols = np.concatenate([demo.poses[..., 0], demo.poses[..., 1], theta], axis=1)
    value, slope, spread = _window_fits(t, cols, half)
    vx, vy, om = slope[:, :n_obj], slope[:, n_obj:2 * n_obj], slope[:, 2 * n_obj:]
    sig_pos = np.maximum(_noise_sigma(demo.poses[..., 0]), _noise_sigma(demo.poses[..., 1]))
    sig_th = _noise_sigma(theta)
    return {
        "speed": np.hypot(vx, vy),
        "vx": vx,
        "vy": vy,
        "omega": om,
        "angular_speed": np.abs(om),
        "theta": value[:, 2 * n_obj:],
        "speed_noise": sig_pos[None, :] / spread[:, None] * np.ones((n_t, n_obj)),
        "angular_noise": sig_th[None, :] / spread[:, None] * np.ones((n_t, n_obj)),
    }


def _segments(
    rate: NDArray[np.float64], threshold: NDArray[np.float64], times: NDArray[np.float64],
    merge_window: float,
) -> list[tuple[int, int]]:
    """Hysteresis segments ``[(start, stop)]`` (inclusive) of one object's ``rate``."""
    low = rate > threshold / 2.0
    high = rate > threshold
    if not np.any(high):
        return []
    padded = np.concatenate([[False], low, [False]])
    edges = np.diff(padded.astype(np.int8))
    starts = np.nonzero(edges == 1)[0]
    stops = np.nonzero(edges == -1)[0] - 1
    ch = np.concatenate([[0], np.cumsum(high)])
    keep = (ch[stops + 1] - ch[starts]) > 0
    segs = [(int(a), int(b)) for a, b in zip(starts[keep], stops[keep])]
    merged: list[tuple[int, int]] = []
    for a, b in segs:
        if merged and times[a] - times[merged[-1][1]] < merge_window:
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    return merged


def _scan(values: NDArray[np.float64], threshold: float) -> list[int]:
    """Indices where ``values`` has moved by more than ``threshold`` since the last index."""
    out: list[int] = []
    if not math.isfinite(threshold) or values.size == 0:
        return out
    ref = values[0]
    start = 1
    while start < values.size:
        hits = np.nonzero(np.abs(values[start:] - ref) > threshold)[0]
        if hits.size == 0:
            break
        j = start + int(hits[0])
        out.append(j)
        ref = values[j]
        start = j + 1
    return out


@dataclass(frozen=True)
class _Thresholds:
    """The thresholds of the event search: direction and rotation changes (degrees), speeds
    (``None``: from the estimated noise) and the merge window (seconds)."""

    direction: float
    rotation: float
    speed: float | None
    angular_speed: float | None
    merge_window: float


def _object_events(
    demo: Demonstration,
    prof: dict[str, NDArray[np.float64]],
    i: int,
    thresholds: _Thresholds,
    moving: list[tuple[int, int]] | None = None,
) -> list[tuple[int, int]]:
    """``(frame, kind)`` critical events of object ``i``.

    The accepted translation and rotation segments (inclusive frame ranges)
    are appended to ``moving`` when it is given.
    """
    direction, rotation = thresholds.direction, thresholds.rotation
    speed_threshold, angular_speed_threshold = thresholds.speed, thresholds.angular_speed
    merge_window = thresholds.merge_window
    times = demo.times
    events: list[tuple[int, int]] = []
    speed = prof["speed"][:, i]
    if speed_threshold is None:
        thr = np.maximum(SPEED_FLOOR, NOISE_SIGMAS * prof["speed_noise"][:, i])
    else:
        thr = np.full(speed.shape, float(speed_threshold))
    xy = demo.poses[:, i, :2]
    for a, b in _segments(speed, thr, times, merge_window):
        steps = np.hypot(*np.diff(xy[a:b + 1], axis=0).T) if b > a else np.zeros(1)
        net = float(np.hypot(*(xy[b] - xy[a])))
        if max(net, float(np.sum(steps)) / 4.0) < MIN_MOVE:
            continue
        events += [(a, _START), (b, _STOP)]
        if moving is not None:
            moving.append((a, b))
        if math.isfinite(direction):
            seg_speed = speed[a:b + 1]
            reliable = np.nonzero(
                seg_speed >= max(RELIABLE_HEADING_FRACTION * float(seg_speed.max()),
                                 2.0 * float(thr[a:b + 1].max())))[0]
            if reliable.size >= 2:
                frames = a + reliable
                heading = np.unwrap(np.arctan2(prof["vy"][frames, i], prof["vx"][frames, i]))
                for j in _scan(heading, math.radians(direction)):
                    lo, hi = int(frames[j - 1]), int(frames[j])
                    corner = lo + int(np.argmin(speed[lo:hi + 1]))
                    events.append((corner, _CHANGE))
    omega = prof["angular_speed"][:, i]
    if angular_speed_threshold is None:
        athr = np.maximum(ANGULAR_SPEED_FLOOR, NOISE_SIGMAS * prof["angular_noise"][:, i])
    else:
        athr = np.full(omega.shape, math.radians(float(angular_speed_threshold)))
    th = prof["theta"][:, i]
    for a, b in _segments(omega, athr, times, merge_window):
        if float(np.max(th[a:b + 1]) - np.min(th[a:b + 1])) < MIN_ROTATION:
            continue
        events += [(a, _START), (b, _STOP)]
        if moving is not None:
            moving.append((a, b))
    if math.isfinite(rotation):
        events += [(j, _CHANGE) for j in _scan(th, math.radians(rotation))]
    return events


def _merge(
    events: list[tuple[int, int]], times: NDArray[np.float64], merge_window: float,
    n_frames: int, keep_ends: bool,
) -> NDArray[np.int64]:
    """Merge critical events closer than ``merge_window`` into one frame each."""
    if keep_ends:
        events = events + [(0, _START), (n_frames - 1, _STOP)]
    if not events:
        return np.zeros(0, dtype=np.int64)
    events = sorted(set(events))
    groups: list[list[tuple[int, int]]] = [[events[0]]]
    for ev in events[1:]:
        if times[ev[0]] - times[groups[-1][0][0]] < merge_window:  # not chained
            groups[-1].append(ev)
        else:
            groups.append([ev])
    out: list[int] = []
    for g in groups:
        frames = [f for f, _ in g]
        if keep_ends and 0 in frames:
            out.append(0)
            if n_frames - 1 in frames:  # a demonstration shorter than merge_window
                out.append(n_frames - 1)
        elif keep_ends and n_frames - 1 in frames:
            out.append(n_frames - 1)
        else:
            stops = [f for f, k in g if k == _STOP]
            out.append(max(stops) if stops else min(frames))
    return np.array(sorted(set(out)), dtype=np.int64)


def _check_demo(demo: object) -> None:
    """Raise :class:`InputError` (argument ``demo``) unless ``demo`` is a Demonstration."""
    if not isinstance(demo, Demonstration):
        raise InputError(f"must be an alice_gym.Demonstration (e.g. from Demonstration.load), "
                         f"got {type(demo).__name__} {demo!r:.40}", argument="demo")


def _check_windows(smoothing_window: float, merge_window: float) -> None:
    for name, value in (("smoothing_window", smoothing_window), ("merge_window", merge_window)):
        if isinstance(value, bool) or not (isinstance(value, (int, float)) and
                                           math.isfinite(value) and value >= 0):
            raise InputError(f"must be a non-negative number of seconds, got {value!r}",
                             argument=name)


def _check_rate_threshold(name: str, value: float | None) -> None:
    if value is not None and (isinstance(value, bool) or not (
            isinstance(value, (int, float)) and math.isfinite(value) and value > 0)):
        raise InputError(f"must be a positive number, got {value!r}", argument=name)


def critical_points_per_object(
    demo: Demonstration,
    granularity: str = "fine",
    direction_threshold: float | None = None,
    rotation_threshold: float | None = None,
    *,
    speed_threshold: float | None = None,
    angular_speed_threshold: float | None = None,
    smoothing_window: float = 0.15,
    merge_window: float = 0.05,
) -> list[NDArray[np.int64]]:
    """Each object's own critical frames (before synchronisation), in object order.

    See the module docstring for the method and :func:`extract_subgoals` for
    the arguments.  The first and last frames are not added here; for
    ``"end"`` every list is empty.
    """
    _check_demo(demo)
    name, direction, rotation = resolve_granularity(granularity, direction_threshold,
                                                    rotation_threshold)
    _check_windows(smoothing_window, merge_window)
    _check_rate_threshold("speed_threshold", speed_threshold)
    _check_rate_threshold("angular_speed_threshold", angular_speed_threshold)
    if name == "end":
        return [np.zeros(0, dtype=np.int64) for _ in demo.objects]
    prof = motion_profile(demo, smoothing_window)
    return [
        _merge(_object_events(demo, prof, i, _Thresholds(direction, rotation, speed_threshold,
                                                          angular_speed_threshold, merge_window)),
               demo.times, merge_window, demo.n_frames, keep_ends=False)
        for i in range(demo.n_objects)
    ]


def _still_poses(
    demo: Demonstration,
    frames: NDArray[np.int64],
    poses: NDArray[np.float64],
    moving: list[list[tuple[int, int]]],
) -> NDArray[np.float64]:
    """Poses at ``frames`` with still objects replaced by their still-interval means."""
    out = poses.copy()
    n_t = demo.n_frames
    for i, segs in enumerate(moving):
        # padded mask of moving frames; a segment's first and last frames (the
        # critical "start" and "stop" points) belong to the rests on either side
        mask = np.zeros(n_t + 2, dtype=bool)
        for a, b in segs:
            mask[a + 2 : b + 1] = True
        still = ~mask
        still[0] = still[-1] = False
        edges = np.diff(still.astype(np.int8))
        starts = np.nonzero(edges == 1)[0]  # first still frame (unpadded index)
        stops = np.nonzero(edges == -1)[0]  # one past the last still frame
        run_of = np.full(n_t, -1, dtype=np.int64)
        for r, (a, b) in enumerate(zip(starts.tolist(), stops.tolist())):
            run_of[a:b] = r
        for k, f in enumerate(frames):
            r = int(run_of[f])
            if r < 0:
                continue
            seg = demo.poses[starts[r] : stops[r], i]
            out[k, i, 0] = float(np.mean(seg[:, 0]))
            out[k, i, 1] = float(np.mean(seg[:, 1]))
            out[k, i, 2] = float(np.angle(np.mean(np.exp(1j * seg[:, 2]))))
    return out


@dataclass(frozen=True)
class SubgoalOptions:
    """The keyword options of :func:`extract_subgoals` (see it for their meaning)."""

    speed_threshold: float | None = None
    angular_speed_threshold: float | None = None
    smoothing_window: float = 0.15
    merge_window: float = 0.05
    denoise: bool = True


def extract_subgoals(
    demo: Demonstration,
    granularity: str = "fine",
    direction_threshold: float | None = None,
    rotation_threshold: float | None = None,
    *,
    options: SubgoalOptions | None = None,
    **overrides: Any,
) -> Subgoals:
    """Synchronised critical points of ``demo`` (report 9.2.1).

    The keywords below are the fields of :class:`SubgoalOptions`: give them one by one,
    or as ``options`` (a keyword given as well overrides its field).

    Args:
        demo: the demonstration.
        granularity: ``"fine"``, ``"coarse"`` or ``"end"`` (or ``"custom"`` with both
            thresholds); see the module docstring.
        direction_threshold: degrees; overrides the preset's.
        rotation_threshold: degrees; overrides the preset's.
        speed_threshold: m/s above which an object translates (default: from the
            estimated noise, at least 1 cm/s).
        angular_speed_threshold: deg/s above which an object rotates (default: from
            the estimated noise, at least 2 deg/s).
        smoothing_window: seconds of the local fit.
        merge_window: critical frames closer than this (seconds) are merged.
        denoise: replace an object's pose at a critical frame where it is still
            (outside every accepted motion segment) by its mean pose over that
            still interval, so that an object at rest has exactly the same pose
            at all its critical points and sensor noise never asks the imitator
            for millimetre moves.  ``False`` keeps the raw captured frames.

    Returns:
        :class:`~alice_gym.core.types.Subgoals` with the demonstration's poses at the
        critical frames, always including the first and last frame.
    """
    opts = resolve_options("extract_subgoals", SubgoalOptions, options, overrides)
    _check_demo(demo)
    name, direction, rotation = resolve_granularity(granularity, direction_threshold,
                                                    rotation_threshold)
    merge_window = opts.merge_window
    _check_windows(opts.smoothing_window, merge_window)
    _check_rate_threshold("speed_threshold", opts.speed_threshold)
    _check_rate_threshold("angular_speed_threshold", opts.angular_speed_threshold)
    denoise = opts.denoise
    check_flag(denoise, "denoise", error=InputError, show_type=False)
    events: list[tuple[int, int]] = []
    prof = motion_profile(demo, opts.smoothing_window)
    moving: list[list[tuple[int, int]]] = []
    thresholds = _Thresholds(direction, rotation, opts.speed_threshold,
                             opts.angular_speed_threshold, merge_window)
    for i in range(demo.n_objects):
        segs: list[tuple[int, int]] = []
        obj_events = _object_events(demo, prof, i, thresholds, segs)
        moving.append(segs)
        if name != "end":
            events += obj_events
    frames = _merge(events, demo.times, merge_window, demo.n_frames, keep_ends=True)
    poses = np.array(demo.poses[frames])
    if denoise:
        poses = _still_poses(demo, frames, poses, moving)
    return Subgoals(
        objects=demo.objects,
        frames=frames,
        times=np.array(demo.times[frames]),
        poses=poses,
        granularity=name,
        direction_threshold=direction,
        rotation_threshold=rotation,
    )
