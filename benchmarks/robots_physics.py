"""Speed of the robots embodiment against raw pymunk stepping.

Prints, for one 3-robot embodiment:

* the raw rate of ``space.step`` on the embodiment's own space, counted per
  control step (``substeps`` calls of ``space.step(control_dt / substeps)``),
  through pymunk's public API and through the C entry point the embodiment uses;
* the rate of :meth:`RobotsEmbodiment.step` with random wheel speeds (robots
  bump into edges and each other) and with the scripted controller's actions;
* the ratios embodiment / raw.

Run: ``.venv/bin/python benchmarks/robots_physics.py [--steps N]``.  The
numbers depend on the machine and its load; the ratios are the point.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from alice_gym.bodies.robots.embodiment import RobotsEmbodiment
from alice_gym.core.recipe import Recipe

START = np.array([[0.10, 0.10, 0.0], [0.25, 0.25, 1.5], [0.40, 0.40, 3.0]])


def best_of(fn, repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls (least disturbed by other load)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    """Run the benchmark and print rates and ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="control steps per timing")
    parser.add_argument("--repeats", type=int, default=3, help="timings; the best is reported")
    args = parser.parse_args()
    n = args.steps

    emb = RobotsEmbodiment()
    h = emb.control_dt / emb.substeps
    sub = emb.substeps
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, size=(n, 2 * len(emb.objects))).astype(np.float32)

    def raw_public() -> None:
        emb.reset(START)
        for body, v in zip(emb.bodies, ((0.1, 0.02), (-0.05, 0.1), (0.0, -0.12))):
            body.velocity = v
            body.angular_velocity = 1.0
        space = emb.space
        for _ in range(n):
            for _ in range(sub):
                space.step(h)

    def raw_c() -> None:
        emb.reset(START)
        for body, v in zip(emb.bodies, ((0.1, 0.02), (-0.05, 0.1), (0.0, -0.12))):
            body.velocity = v
            body.angular_velocity = 1.0
        step, sp = emb._f_step, emb._sp
        for _ in range(n):
            for _ in range(sub):
                step(sp, h)

    def embodiment_random() -> None:
        emb.reset(START)
        for a in actions:
            emb.step(a)

    # scripted controller actions: record one execution of a small tour, replay it
    tour = np.array([[0.4, 0.1], [0.1, 0.4], [0.25, 0.25]])
    emb.reset(START)
    scripted: list[np.ndarray] = []
    k = 0
    while len(scripted) < n:
        goal = tour[(np.arange(3) + k) % 3]
        _scripted_leg(emb, goal, scripted)
        k += 1
    scripted_actions = np.array(scripted[:n], dtype=np.float32)

    def embodiment_scripted() -> None:
        emb.reset(START)
        for a in scripted_actions:
            emb.step(a)

    t_pub = best_of(raw_public, args.repeats)
    t_c = best_of(raw_c, args.repeats)
    t_rand = best_of(embodiment_random, args.repeats)
    t_script = best_of(embodiment_scripted, args.repeats)
    print(f"robots embodiment: {len(emb.objects)} robots, {sub} substeps of {h * 1e3:g} ms "
          f"per control step, {n} control steps, best of {args.repeats}")
    print(f"raw pymunk space.step x{sub} (public API) : {n / t_pub:10.0f} control steps/s")
    print(f"raw pymunk cpSpaceStep x{sub} (C entry)   : {n / t_c:10.0f} control steps/s")
    print(f"RobotsEmbodiment.step, random wheels    : {n / t_rand:10.0f} steps/s")
    print(f"RobotsEmbodiment.step, scripted actions : {n / t_script:10.0f} steps/s")
    print(f"ratio embodiment(random) / raw public   : {t_pub / t_rand:10.3f}")
    print(f"ratio embodiment(random) / raw C entry  : {t_c / t_rand:10.3f}")
    print(f"ratio embodiment(scripted) / raw public : {t_pub / t_script:10.3f}")


def _scripted_leg(emb: RobotsEmbodiment, goals: np.ndarray, out: list[np.ndarray]) -> None:
    """Drive every robot to ``goals`` with the scripted controller, appending its actions."""
    start = emb.object_poses()
    achieved = np.concatenate([goals, start[:, 2:]], axis=1)[None]
    recipe = Recipe(
        objects=emb.objects,
        metrics="absolute_displacement",
        granularity="fine",
        frames=np.zeros(1, dtype=np.int64),
        start=start,
        targets=achieved.copy(),
        achieved=achieved,
        paths=(tuple(np.stack([start[i], achieved[0, i]]) for i in range(len(emb.objects))),),
        residuals=np.zeros((1, len(emb.objects))),
    )
    controller = emb.controller(emb.commands(recipe))
    while (a := controller.act(emb)) is not None:
        emb.step(a)
        out.append(a)


if __name__ == "__main__":
    main()
