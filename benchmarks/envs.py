#!/usr/bin/env python
"""Environment speed against raw physics, measured side by side in one process.

For the manipulator: raw ``mujoco.mj_step`` on our model at our frame skip,
``Jabberwocky-Manipulator-v0`` steps, and Gymnasium's ``Pusher-v5`` (its own
raw ``mj_step`` too), reporting for each environment the fraction of raw
physics speed it keeps::

    fraction = env steps/s x frame_skip / raw mj_step calls/s (same model)

For the robots: raw pymunk stepping at the embodiment's substep count and
``Jabberwocky-Robots-v0`` steps.  Then vectorised throughput with 1, 2 and 4
environments (``SyncVectorEnv`` and ``AsyncVectorEnv``).

Aims: Manipulator-v0 keeps >= 0.7 (Pusher-v5 keeps about 0.45 here);
Robots-v0 >= 20,000 steps/s for one environment and >= 0.5 of raw pymunk
stepping.

    python benchmarks/envs.py [--steps 5000] [--skip-vector]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import alice_gym  # noqa: E402,F401  (registers the ids)


def rate(fn: Callable[[], None], steps: int, repeats: int = 3) -> float:
    """Best-of-``repeats`` calls per second of ``fn`` over ``steps`` calls."""
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        best = max(best, steps / (time.perf_counter() - t0))
    return best


def env_rate(env: gym.Env, steps: int, seed: int = 0) -> float:
    """Steps per second with pre-drawn random actions (resets, when an episode ends, are in
    the timed loop)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(256)]
    i = 0

    def one() -> None:
        nonlocal i
        _, _, term, trunc, _ = env.step(actions[i & 255])
        i += 1
        if term or trunc:
            env.reset()

    return rate(one, steps)


def mujoco_rows(steps: int) -> list[tuple[str, float, float]]:
    rows = []
    env = gym.make("Jabberwocky-Manipulator-v0").unwrapped
    env.reset(seed=0)
    m, d, fs = env.model, env.data, env.frame_skip
    raw = rate(lambda: mujoco.mj_step(m, d, nstep=fs), steps) * fs
    env.reset(seed=0)
    ours = env_rate(env, steps)
    wrapped = env_rate(gym.make("Jabberwocky-Manipulator-v0"), steps)
    rows.append(("raw mj_step, our model (physics steps/s)", raw, 1.0))
    rows.append((f"Jabberwocky-Manipulator-v0 unwrapped (frame_skip {fs})", ours, ours * fs / raw))
    rows.append(("Jabberwocky-Manipulator-v0 via gym.make", wrapped, wrapped * fs / raw))
    try:
        pusher = gym.make("Pusher-v5").unwrapped
    except Exception as exc:  # pragma: no cover - gymnasium's MuJoCo envs missing
        print(f"Pusher-v5 unavailable: {exc}")
        return rows
    pusher.reset(seed=0)
    pm, pd, pfs = pusher.model, pusher.data, pusher.frame_skip
    praw = rate(lambda: mujoco.mj_step(pm, pd, nstep=pfs), steps) * pfs
    pusher.reset(seed=0)
    pours = env_rate(pusher, steps)
    rows.append(("raw mj_step, Pusher model (physics steps/s)", praw, 1.0))
    rows.append((f"Pusher-v5 unwrapped (frame_skip {pfs})", pours, pours * pfs / praw))
    return rows


def robots_rows(steps: int) -> list[tuple[str, float, float]]:
    env = gym.make("Jabberwocky-Robots-v0").unwrapped
    env.reset(seed=0)
    emb = env.embodiment
    space, sub, dt = emb.space, emb.substeps, emb.control_dt / emb.substeps

    def raw_step() -> None:
        for _ in range(sub):
            space.step(dt)

    raw = rate(raw_step, steps)
    ours = env_rate(env, steps)
    wrapped = env_rate(gym.make("Jabberwocky-Robots-v0"), steps)
    emb_rate = rate(lambda: emb.step(np.zeros(2 * env.n_objects)), steps)
    return [
        (f"raw pymunk space.step x {sub} (control steps/s)", raw, 1.0),
        ("RobotsEmbodiment.step", emb_rate, emb_rate / raw),
        ("Jabberwocky-Robots-v0 unwrapped", ours, ours / raw),
        ("Jabberwocky-Robots-v0 via gym.make", wrapped, wrapped / raw),
    ]


def vector_rows(steps: int) -> list[tuple[str, float, float]]:
    rows = []
    for env_id in ("Jabberwocky-Robots-v0", "Jabberwocky-Manipulator-v0"):
        base = None
        for n in (1, 2, 4):
            for kind in ("sync", "async"):
                fns = [lambda e=env_id: gym.make(f"alice_gym:{e}", imitator_start="random")] * n
                venv = (gym.vector.SyncVectorEnv(fns) if kind == "sync"
                        else gym.vector.AsyncVectorEnv(fns, context="spawn"))
                venv.reset(seed=0)
                venv.action_space.seed(0)
                act = venv.action_space.sample()
                k = max(200, steps // (4 if "Manip" in env_id else 1) // n)
                r = rate(lambda venv=venv, act=act: venv.step(act), k, repeats=1) * n
                venv.close()
                if base is None:
                    base = r
                rows.append((f"{env_id} {kind} x{n} (env steps/s)", r, r / base))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--skip-vector", action="store_true")
    args = parser.parse_args()

    def show(title: str, rows: list[tuple[str, float, float]], ratio_name: str) -> None:
        print(f"\n{title}")
        print(f"  {'':58s} {'per second':>12s} {ratio_name:>10s}")
        for name, value, ratio in rows:
            print(f"  {name:58s} {value:12.0f} {ratio:10.2f}")

    show("MuJoCo (fraction of raw physics kept)", mujoco_rows(args.steps), "fraction")
    show("pymunk (fraction of raw stepping kept)", robots_rows(args.steps * 4), "fraction")
    if not args.skip_vector:
        show("vectorised throughput (ratio to 1 sync env)", vector_rows(args.steps), "ratio")


if __name__ == "__main__":
    main()
