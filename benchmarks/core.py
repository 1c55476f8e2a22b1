#!/usr/bin/env python
"""Speed of the pure core: sub-goal extraction plus solving.

Measures, in one process, extract + solve with the ``stop`` and ``plan``
policies for the bundled 3-object scenario and for generated demonstrations
of growing size (up to 10,000 frames x 20 objects), and prints how the cost
grows with frames x objects.  Aim: the 3-object scenario (extract + solve,
``stop``) under 10 ms; cost roughly linear in frames x objects.

    python benchmarks/core.py [--repeats 20] [--quick]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable

import numpy as np

import alice_gym
from alice_gym.core.demonstration import Demonstration
from alice_gym.core.workspace import Workspace


def timed(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn`` in seconds (``BEST`` collects the minimum too)."""
    fn()  # warm-up
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    BEST.append(min(samples))
    return statistics.median(samples)


BEST: list[float] = []


def generated(frames: int, objects: int, seed: int = 0) -> tuple[Demonstration, np.ndarray]:
    """A demonstration of ``objects`` 3 x 2 cm blocks on a grid, moved one after another."""
    rng = np.random.default_rng(seed)
    side = math.ceil(math.sqrt(objects))
    ws = Workspace(0.1 * side + 0.1, 0.1 * side + 0.1)
    base = np.array([[0.1 + 0.1 * (j % side), 0.1 + 0.1 * (j // side), 0.0] for j in range(objects)])
    poses = np.repeat(base[None], frames, axis=0)
    per = frames // objects
    for j in range(objects):
        lo, hi = j * per, (j + 1) * per
        s = np.linspace(0, 1, hi - lo)
        ramp = 10 * s**3 - 15 * s**4 + 6 * s**5
        d = rng.uniform(-0.03, 0.03, 2)
        poses[lo:hi, j, :2] = base[j, :2] + ramp[:, None] * d
        poses[hi:, j, :2] = base[j, :2] + d
    poses[..., :2] += rng.normal(0, 0.0008, poses[..., :2].shape)
    names = tuple(f"b{j}" for j in range(objects))
    demo = Demonstration(objects=names, times=np.arange(frames) / 240.0, poses=poses,
                         footprints=np.tile([0.03, 0.02], (objects, 1)), workspace=ws)
    start = base.copy()
    start[:, :2] += 0.01
    return demo, start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--quick", action="store_true", help="skip the largest size")
    args = parser.parse_args()

    sc = alice_gym.scenarios.load("report-run1")
    demo = sc.demonstration
    print(f"{'case':42s} {'frames x objects':>16s} {'extract':>10s} {'+solve stop':>12s} {'+solve plan':>12s}")

    def row(label: str, demo: Demonstration, start: np.ndarray, ws: Workspace, metrics: str,
            repeats: int) -> float:
        ext = timed(lambda: alice_gym.extract_subgoals(demo, granularity="fine"), repeats)
        sg = alice_gym.extract_subgoals(demo, granularity="fine")
        stop = timed(lambda: alice_gym.solve(alice_gym.extract_subgoals(demo, granularity="fine"),
                                             metrics, start, ws, on_blocked="stop"), repeats)
        plan = timed(lambda: alice_gym.solve(sg, metrics, start, ws, on_blocked="plan"),
                     max(1, repeats // 5))
        size = demo.poses.shape[0] * demo.poses.shape[1]
        print(f"{label:42s} {size:16d} {ext * 1e3:8.2f}ms {stop * 1e3:10.2f}ms {plan * 1e3:10.2f}ms"
              f"   (K={len(sg)})")
        return stop

    base = row("report-run1, relative_displacement+rotation", demo, sc.imitator_start, sc.workspace,
               "relative_displacement+rotation", args.repeats)
    sc2 = alice_gym.scenarios.load("report-run2")
    row("report-run2, " + sc2.metrics[0][:28], sc2.demonstration, sc2.imitator_start, sc2.workspace,
        sc2.metrics[0], args.repeats)
    sizes = [(1000, 5), (2500, 10), (5000, 20)] + ([] if args.quick else [(10000, 20)])
    prev = None
    for frames, objects in sizes:
        d, start = generated(frames, objects)
        t = row(f"generated {frames} frames x {objects} objects", d, start, d.workspace,
                "relative_displacement", max(3, args.repeats // 5))
        if prev is not None:
            pf, po, pt = prev
            print(f"{'':42s} growth: size x{frames * objects / (pf * po):.1f} -> time x{t / pt:.1f}")
        prev = (frames, objects, t)
    print(f"\n3-object scenario, extract + solve (stop): median {base * 1e3:.2f} ms, "
          f"best {BEST[1] * 1e3:.2f} ms (aim < 10 ms)")


if __name__ == "__main__":
    main()
