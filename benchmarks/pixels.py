#!/usr/bin/env python
"""The cost of pixel observations: env steps/s per ``obs_mode``, against state-only.

For each environment, ``obs_mode="state"`` (the baseline, run in the same
process), ``"pixels"`` and ``"state+pixels"`` at the default 96 x 96 (and
optionally other sizes), stepping with pre-drawn random actions; plus the
renderer alone (one frame of the current state) so that the cost per step of
the image can be read directly::

    ratio = steps/s in this mode / steps/s of obs_mode="state"
    render ms = 1000 / frames per second of the top-down renderer alone

    python benchmarks/pixels.py [--steps 2000] [--sizes 96,64x128]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import alice_gym  # noqa: E402,F401  (registers the ids)
from alice_gym.bodies.render import check_pixel_size  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from envs import env_rate, rate  # noqa: E402  (benchmarks/envs.py: one timing loop for both)

ENVS = ("Jabberwocky-Robots-v0", "Jabberwocky-Manipulator-v0")


def rows_for(env_id: str, steps: int, sizes: list[tuple[int, int]]
             ) -> list[tuple[str, float, float | None, float]]:
    """``(name, per second, ratio to state or None, ms)`` rows for one environment."""
    n = steps if "Robots" in env_id else max(200, steps // 4)
    state_env = gym.make(env_id, imitator_start="random").unwrapped
    base = env_rate(state_env, n)
    state_env.close()
    rows: list[tuple[str, float, float | None, float]] = [
        (f"{env_id} state (baseline)", base, 1.0, 0.0)]
    for size in sizes:
        for mode in ("pixels", "state+pixels"):
            env = gym.make(env_id, imitator_start="random", obs_mode=mode,
                           pixel_size=size).unwrapped
            r = env_rate(env, n)
            rows.append((f"{env_id} {mode} {size[0]}x{size[1]}", r, r / base,
                         1e3 / r - 1e3 / base))
            if mode == "pixels":
                poses = env.embodiment.object_poses()
                observer = env._pixels
                frames = rate(lambda o=observer, p=poses: o.frame(p), n)  # type: ignore[misc]
                rows.append((f"  renderer alone {size[0]}x{size[1]} (frames/s)", frames, None,
                             1e3 / frames))
            env.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=2000,
                        help="steps per timing on the robots (a quarter on the manipulator)")
    parser.add_argument("--sizes", default="96",
                        help="comma-separated image sizes, HxW or one side (default 96)")
    args = parser.parse_args()
    sizes = []
    for part in args.sizes.split(","):
        hw = [int(v) for v in part.lower().split("x")]
        sizes.append(check_pixel_size(hw[0] if len(hw) == 1 else tuple(hw)))
    np.set_printoptions(precision=3)
    print(f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}; best of 3 timings, random actions")
    for env_id in ENVS:
        rows = rows_for(env_id, args.steps, sizes)
        print(f"\n{env_id}")
        print(f"  {'':52s} {'per second':>11s} {'ratio':>7s} {'ms':>7s}")
        for name, value, ratio, ms in rows:
            shown = f"{ratio:7.2f}" if ratio is not None else f"{'':7s}"
            print(f"  {name:52s} {value:11.0f} {shown} {ms:7.2f}")
    print("\nratio: against obs_mode='state' in this process; ms: added per step over state "
          "(renderer rows: ms per frame)")


if __name__ == "__main__":
    main()
