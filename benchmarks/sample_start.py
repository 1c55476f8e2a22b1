"""Benchmark and sweep :meth:`~alice_gym.bodies.task.TaskEnv.sample_start` (random imitator starts).

``timing`` (the default) resets ``Jabberwocky-Robots-v0`` and ``Jabberwocky-Manipulator-v0``
(``control="commands"``, ``imitator_start="random"``) on a few scenarios, with today's
``sample_start`` and with the loop it replaced (:func:`old_sample_start`: one
``configuration_problems`` call per uniform try, the whole target chain per
collision-free one), in the same process, and prints per row the median reset seconds
of each, their ratio old/new, whether the two starts were equal bit for bit (and the
generators left in the same state) and how often the old loop failed (it raised after
10,000 tries; its time is then the time to fail).

``sweep`` resets every family at every count its ``n_objects`` allows, on both bodies,
for ``--seeds`` seeds, and prints per row the seconds per reset, how many resets
needed the fallback (:meth:`~alice_gym.bodies.task.TaskEnv._fallback_start`) and the
errors.

Usage::

    .venv/bin/python benchmarks/sample_start.py                       # timing, 20 / 5 seeds
    .venv/bin/python benchmarks/sample_start.py timing --seeds 20 --old-seeds 20
    .venv/bin/python benchmarks/sample_start.py sweep --seeds 5
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
import types
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import alice_gym  # noqa: E402,F401
from alice_gym.core.angles import wrap_angle  # noqa: E402
from alice_gym.core.errors import ConfigurationError  # noqa: E402
from alice_gym.core.scenarios import families  # noqa: E402
from alice_gym.core.workspace import configuration_problems  # noqa: E402

BODIES = {"robots": "Jabberwocky-Robots-v0", "manipulator": "Jabberwocky-Manipulator-v0"}
#: the timing table's scenarios and granularities (None: the family's)
SCENARIOS = (("line-up:seed=5", "fine"), ("line-up:seed=5", None),
             ("line-up:seed=5,n_objects=4", None), ("line-up:seed=5,n_objects=5", None),
             ("move-one:seed=3,n_objects=6", None), ("sort:seed=0", None),
             ("place-setting:seed=0", None), ("swap:seed=0,n_objects=6", None))


def old_sample_start(env: Any) -> Any:
    """The sampler before the fast check (reference): the first of 10,000 uniform tries
    that ``configuration_problems`` finds clear and whose whole target chain is."""
    n, m, rng = env.n_objects, env.start_margin, env.np_random
    for _ in range(10_000):
        poses = np.column_stack([rng.uniform(m, env.workspace.width - m, n),
                                 rng.uniform(m, env.workspace.height - m, n),
                                 rng.uniform(-math.pi, math.pi, n)])
        poses[:, 2] = wrap_angle(poses[:, 2])
        if configuration_problems(poses, env.footprints + 2 * m, env.objects, env.workspace):
            continue
        chain = env._target_chain(poses)
        if not env.require_feasible_start or not any(
                configuration_problems(chain[k], env.footprints, env.objects, env.workspace)
                for k in range(env._n_subgoals)):
            return poses
    raise ConfigurationError("could not sample a collision-free, feasible start in 10,000 tries",
                             argument="imitator_start")


def timed_reset(env: Any, seed: int) -> tuple[float, Any, Any]:
    """``(seconds, start or None on a ConfigurationError, generator state after)``."""
    t = time.perf_counter()
    try:
        env.reset(seed=seed)
        start = env.unwrapped._start.copy()
    except ConfigurationError:
        start = None
    return time.perf_counter() - t, start, env.unwrapped.np_random.bit_generator.state


def timing_row(body: str, scenario: str, granularity: str | None, seeds: int, old_seeds: int
               ) -> str:
    """One row of the timing table."""
    extra = {} if granularity is None else {"granularity": granularity}
    env = gym.make(BODIES[body], scenario=scenario, control="commands", imitator_start="random",
                   **extra)
    base = env.unwrapped
    new = [timed_reset(env, s) for s in range(seeds)]
    base.sample_start = types.MethodType(old_sample_start, base)
    old = [timed_reset(env, s) for s in range(old_seeds)]
    del base.sample_start
    env.close()
    same = sum(o[1] is not None and np.array_equal(o[1], n[1]) and o[2] == n[2]
               for o, n in zip(old, new))
    failed = sum(o[1] is None for o in old)
    t_new = statistics.median(t for t, _, _ in new)
    t_old = statistics.median(t for t, _, _ in old)
    return (f"{body:12s} {scenario:28s} {granularity or '-':6s} {t_old:8.3f} {t_new:8.3f} {t_old / t_new:7.1f} "
            f"{same:>3d}/{len(old) - failed:<3d} {failed:>3d}/{len(old)}")


def sweep_row(body: str, family: str, n: int, seeds: int) -> str:
    """One row of the sweep: seconds per reset, fallbacks, errors."""
    env = gym.make(BODIES[body], scenario=f"{family}:seed=0,n_objects={n}",
                   control="commands", imitator_start="random")
    base = env.unwrapped
    fallbacks = 0
    original = base._fallback_start

    def counted() -> Any:
        nonlocal fallbacks
        fallbacks += 1
        return original()

    base._fallback_start = counted
    errors: list[str] = []
    t = time.perf_counter()
    for seed in range(seeds):
        try:
            env.reset(seed=seed)
        except ConfigurationError as exc:
            errors.append(f"seed {seed}: {exc}")
    per = (time.perf_counter() - t) / seeds
    env.close()
    return (f"{body:12s} {family:14s} {n:2d} {per:8.3f} {fallbacks:3d}/{seeds:<3d} "
            f"{len(errors):3d}  {'; '.join(errors)[:200]}")


def main() -> None:
    """Parse the command line and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("mode", nargs="?", default="timing", choices=("timing", "sweep"))
    parser.add_argument("--seeds", type=int, default=None, help="seeds (timing 20, sweep 5)")
    parser.add_argument("--old-seeds", type=int, default=5,
                        help="seeds of the old loop (timing; it is slow)")
    parser.add_argument("--bodies", nargs="+", default=list(BODIES), choices=list(BODIES))
    args = parser.parse_args()
    if args.mode == "timing":
        seeds = args.seeds or 20
        print(f"{'body':12s} {'scenario':28s} {'gran.':6s} {'old s':>8s} {'new s':>8s} {'old/new':>7s} "
              f"{'same':>7s} {'old failed':>10s}   (median reset seconds)")
        for body in args.bodies:
            for scenario, granularity in SCENARIOS:
                print(timing_row(body, scenario, granularity, seeds, min(args.old_seeds, seeds)),
                      flush=True)
        return
    seeds = args.seeds or 5
    print(f"{'body':12s} {'family':14s} {'n':>2s} {'s/reset':>8s} {'fallback':>7s} errors")
    for body in args.bodies:
        for name, info in families().items():
            low, high = info.n_objects
            for n in range(low, high + 1):
                print(sweep_row(body, name, n, seeds), flush=True)


if __name__ == "__main__":
    main()
