"""Python overhead of ManipulatorEmbodiment.step versus raw ``mujoco.mj_step``.

Prints the raw ``mj_step`` rate of the same model (``nstep = frame_skip``,
replaying the same servo targets and suction welds), the
rate of ``embodiment.step`` in physics steps per second (steps/s x frame_skip)
during a scripted pick-and-place, and their ratio (1.0 = no overhead).

    MUJOCO_GL=egl .venv/bin/python benchmarks/manipulator_physics.py [--control joint]
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from alice_gym.bodies.manipulator.embodiment import ManipulatorEmbodiment  # noqa: E402
from alice_gym.core.recipe import Recipe  # noqa: E402

START = np.array([[0.12, 0.35, 0.3], [0.30, 0.12, 0.0], [0.40, 0.40, -0.5]])


def _recipe() -> Recipe:
    """One sub-goal moving and rotating all three blocks."""
    goal = START.copy()
    goal[:, 2] += math.radians(60)
    goal[0, :2] = (0.38, 0.30)
    goal[1, :2] = (0.10, 0.10)
    goal[2, :2] = (0.20, 0.42)
    paths = (tuple(np.stack([START[i], goal[i]]) for i in range(3)),)
    return Recipe(
        objects=("red", "green", "blue"), metrics="relative_displacement+rotation",
        granularity="fine", frames=np.array([0]), start=START, targets=goal[None],
        achieved=goal[None], paths=paths, residuals=np.zeros((1, 3)),
    )


def main() -> None:
    """Run the benchmark and print the rates."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--control", default="cartesian", choices=("cartesian", "joint"))
    ap.add_argument("--frame-skip", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    emb = ManipulatorEmbodiment(control=args.control, frame_skip=args.frame_skip)
    recipe = _recipe()
    emb.reset(START)
    ctl = emb.controller(emb.commands(recipe))
    actions = []
    ctrls = []
    eqs = []
    while (a := ctl.act(emb)) is not None:
        actions.append(a)
        emb.step(a)
        ctrls.append(emb.data.ctrl.copy())
        eqs.append(emb.data.eq_active.copy())
    n = len(actions)

    # embodiment.step replaying the recorded actions (controller cost excluded)
    best_env = 0.0
    for _ in range(args.repeats):
        emb.reset(START)
        t0 = time.perf_counter()
        for a in actions:
            emb.step(a)
        best_env = max(best_env, n * emb.frame_skip / (time.perf_counter() - t0))

    # raw mj_step on the same model replaying the same servo targets and welds
    # (two array copies per call are the only Python work besides mj_step)
    m, d = emb.model, emb.data
    best_raw = 0.0
    for _ in range(args.repeats):
        emb.reset(START)
        t0 = time.perf_counter()
        for c, q in zip(ctrls, eqs):
            d.ctrl[:] = c
            d.eq_active[:] = q
            mujoco.mj_step(m, d, nstep=emb.frame_skip)
        best_raw = max(best_raw, n * emb.frame_skip / (time.perf_counter() - t0))
    # raw mj_step alone with the arm holding still at home
    emb.reset(START)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d, nstep=emb.frame_skip)
    idle_raw = n * emb.frame_skip / (time.perf_counter() - t0)

    # the scripted controller too (act + step), for reference
    emb.reset(START)
    ctl.reset()
    t0 = time.perf_counter()
    while (a := ctl.act(emb)) is not None:
        emb.step(a)
    with_ctl = n * emb.frame_skip / (time.perf_counter() - t0)

    print(f"control={args.control} frame_skip={emb.frame_skip} timestep={m.opt.timestep}")
    print(f"env steps per run:            {n}")
    print(f"raw mj_step (same trajectory):{best_raw:12.0f} physics steps/s")
    print(f"raw mj_step (arm idle):       {idle_raw:12.0f} physics steps/s")
    print(f"embodiment.step:              {best_env:12.0f} physics steps/s "
          f"({best_env / emb.frame_skip:.0f} env steps/s)")
    print(f"embodiment.step + controller: {with_ctl:12.0f} physics steps/s")
    print(f"ratio (step / raw):           {best_env / best_raw:12.3f}")


if __name__ == "__main__":
    main()
