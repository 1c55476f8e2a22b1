"""Benchmark the ALICE loop: lookup latency, history mining, and the loop's own overhead.

Prints three tables:

1. lookup latency against library size beside a brute-force scan in the same
   run (``benchmarks/alice_library.py``'s ``bench_lookup``);
2. history mining time against history length (its ``bench_history``);
3. per exposure of :func:`alice_gym.alice.run` on ``Jabberwocky-Robots-v0``:
   wall time, the time spent inside the environment (``env.step``,
   ``get_state``/``set_state``/``begin_subgoal``, ``observe`` and the embodiment's
   physics and pose reads of internal rollouts (``step``, ``rollout``,
   ``object_poses``), timed by wrapping those methods), history mining, and the rest
   (the loop's own overhead: keys, lookups, library updates, history
   appends), beside raw ``env.step`` of the same number of steps.  The timing
   wrappers' own cost per call is measured first (:func:`timer_overhead`) and
   taken off both the environment's time and the loop's, times the number of
   timed calls.

Usage::

    .venv/bin/python benchmarks/alice.py                       # everything (minutes)
    .venv/bin/python benchmarks/alice.py --max-size 1e5 --max-history 1e4 --exposures 5
    .venv/bin/python benchmarks/alice.py --skip-library        # only the loop table
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import alice_library  # noqa: E402

import alice_gym  # noqa: E402,F401  (registers the environments)
from alice_gym.alice import HistoryMechanism, generators, loop  # noqa: E402


class Timer:
    """Accumulates the time spent in wrapped callables, and counts the timed calls."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.depth = 0
        self.calls = 0

    def wrap(self, fn: Any) -> Any:
        """``fn`` timed (nested calls are counted once)."""

        def timed(*args: Any, **kwargs: Any) -> Any:
            if self.depth:
                return fn(*args, **kwargs)
            self.depth += 1
            self.calls += 1
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t
                self.depth -= 1

        return timed


def timer_overhead(calls: int = 200_000, repeats: int = 5) -> tuple[float, float]:
    """The timing wrapper's own cost per call, ``(inside, outside)`` seconds.

    ``inside`` is what a timed no-op adds to :attr:`Timer.seconds` (it inflates
    the environment's time), ``outside`` the rest of the wrapper's cost, which
    lands in whatever the caller's time is (it inflates the loop's own time).
    Medians of ``repeats`` runs of ``calls`` calls, measured in this process.
    """

    def noop() -> None:
        return None

    inside, outside = [], []
    for _ in range(repeats):
        timer = Timer()
        timed = timer.wrap(noop)
        t = time.perf_counter()
        for _ in range(calls):
            noop()
        plain = time.perf_counter() - t
        t = time.perf_counter()
        for _ in range(calls):
            timed()
        wrapped = time.perf_counter() - t
        inside.append(timer.seconds / calls)
        outside.append(max(wrapped - timer.seconds - plain, 0.0) / calls)
    return float(np.median(inside)), float(np.median(outside))


def bench_loop(args: argparse.Namespace) -> None:
    """Table 3: the loop's overhead beside the environment's time, per exposure."""
    inside, outside = timer_overhead()
    print(f"\nLoop: Jabberwocky-Robots-v0 ({args.granularity}), {args.exposures} exposures per "
          "row, mean per exposure")  # fmt: skip
    print(f"(timing wrapper: {1e6 * inside:.2f} us inside and {1e6 * outside:.2f} us outside the "
          "timed span per call, measured now and taken off env ms and loop ms)")
    header = (f"{'generator':>13} {'history':>7} {'wall ms':>8} {'env ms':>8} {'mine ms':>8} "
              f"{'gen ms':>7} {'loop ms':>8} {'loop/env':>8} {'steps':>6} {'raw env ms':>10} "
              f"{'metric':>7}")  # fmt: skip
    print(header)
    print("-" * len(header))
    for gen in args.generators:
        for history in (False, True):
            env = gym.make("Jabberwocky-Robots-v0", granularity=args.granularity).unwrapped
            env_timer, mine_timer = Timer(), Timer()
            env.step = env_timer.wrap(env.step)
            env.get_state = env_timer.wrap(env.get_state)
            env.set_state = env_timer.wrap(env.set_state)
            env.begin_subgoal = env_timer.wrap(env.begin_subgoal)
            env.reset = env_timer.wrap(env.reset)
            emb = env.embodiment
            emb.step = env_timer.wrap(emb.step)
            emb.rollout = env_timer.wrap(emb.rollout)
            emb.fault = env_timer.wrap(emb.fault)
            emb.object_poses = env_timer.wrap(emb.object_poses)
            emb.proprioception = env_timer.wrap(emb.proprioception)
            env.observe = env_timer.wrap(env.observe)
            mech = HistoryMechanism(max_length=args.max_steps, retention="best", keep=5)
            mech.mine = mine_timer.wrap(mech.mine)  # type: ignore[method-assign]
            # the loop's own value_fn is what run() installs by default: reproduce it
            keys = loop.EffectKey(loop.default_key_builder(env), "imitator")
            mech.value_fn = keys.effect_value_fn(env.n_objects)
            mechanism = generators.get(gen)
            gen_own = [0.0]  # the mechanism's own compute (its env calls excluded)
            propose = mechanism.propose

            def timed_propose(e: Any, sit: Any, _p: Any = propose, _t: Any = env_timer,
                              _acc: list[float] = gen_own) -> Any:
                env_before, t = _t.seconds, time.perf_counter()
                try:
                    return _p(e, sit)
                finally:
                    _acc[0] += (time.perf_counter() - t) - (_t.seconds - env_before)

            mechanism.propose = timed_propose  # type: ignore[method-assign]
            t0 = time.perf_counter()
            rec = loop.run(env, mechanism, exposures=args.exposures, history=history, seed=args.seed,
                           history_mechanism=mech, max_steps_per_subgoal=args.max_steps,
                           progress=False)  # fmt: skip
            wall = time.perf_counter() - t0
            n = args.exposures
            steps = int(sum(rec.column("env_steps")))
            raw_env = gym.make("Jabberwocky-Robots-v0", granularity=args.granularity).unwrapped
            raw_env.reset(seed=0)
            acts = np.random.default_rng(0).uniform(-1, 1, (steps, 6)).astype(np.float32)
            t = time.perf_counter()
            for a in acts:
                raw_env.step(a)
            raw = time.perf_counter() - t
            # the wrappers' own cost is a measuring artefact: off both sides
            calls = env_timer.calls + mine_timer.calls
            env_s = env_timer.seconds - env_timer.calls * inside
            mine_s = mine_timer.seconds - mine_timer.calls * inside
            gen_s = gen_own[0]
            own = wall - env_s - mine_s - gen_s - calls * (inside + outside)
            metric = float(np.mean(rec.column("mean_metric")[-3:]))
            print(f"{gen:>13} {str(history):>7} {1e3 * wall / n:8.1f} {1e3 * env_s / n:8.1f} "
                  f"{1e3 * mine_s / n:8.1f} {1e3 * gen_s / n:7.1f} {1e3 * own / n:8.1f} "
                  f"{own / env_s:8.1%} "
                  f"{steps // n:6d} {1e3 * raw / n:10.1f} {metric:7.4f}")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Parse arguments and print the tables."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--max-size", type=float, default=1e6, help="largest library (default 1e6)")
    p.add_argument("--dim", type=int, default=12, help="key dimension (default 12)")
    p.add_argument("--threshold", type=float, default=0.05, help="similarity threshold")
    p.add_argument("--queries", type=int, default=1000, help="lookups per size")
    p.add_argument("--max-history", type=float, default=1e5, help="longest history")
    p.add_argument("--mine-max-length", type=int, default=200, help="HistoryMechanism max_length")
    p.add_argument("--mine-entries", type=int, default=100, help="library entries when mining")
    p.add_argument("--mine-threshold", type=float, default=0.01, help="threshold when mining")
    p.add_argument("--skip-library", action="store_true", help="only the loop table")
    p.add_argument("--exposures", type=int, default=10, help="exposures per loop row")
    p.add_argument("--granularity", default="fine", choices=("fine", "coarse", "end"))
    p.add_argument("--max-steps", type=int, default=40, help="max_steps_per_subgoal")
    p.add_argument("--generators", nargs="+", default=["random", "analytic"])
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if not args.skip_library:
        alice_library.bench_lookup(args)
        alice_library.bench_history(args)
    bench_loop(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
