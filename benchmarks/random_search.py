"""Benchmark ``random_search`` over the suite's grid at command level from random starts.

For each family and body, :func:`alice_gym.evaluate` runs ``random_search`` (its default
:class:`~alice_gym.alice.generators.SearchOptions`) for ``--episodes`` episodes from
``--seed`` (``control="commands"``, ``imitator_start="random"``) and a baseline on the same
episodes in the same process, and prints per row: episodes, successes, wall seconds per
episode, rollouts per episode (the proposals' environment steps: one per command rolled
out), and the ratio of seconds per episode to the baseline's.  The baselines:

``cem``       ``random_search`` with ``newton_steps=0``: the cross-entropy method alone
              at every command, the algorithm before the local model (slow on the
              manipulator: minutes per episode)
``analytic``  the analytic mechanism (the scripted controller; no rollouts)
``none``      no baseline (no ratio column)

Usage::

    .venv/bin/python benchmarks/random_search.py                        # all, 3 episodes
    .venv/bin/python benchmarks/random_search.py --bodies manipulator --families line-up sort
    .venv/bin/python benchmarks/random_search.py --baseline cem --families debug --episodes 2
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import alice_gym  # noqa: E402
from alice_gym.alice.generators import RandomSearchMechanism  # noqa: E402
from alice_gym.core.scenarios import families  # noqa: E402

BODIES = ("robots", "manipulator")
BASELINES = ("cem", "analytic", "none")


def run(agent: Any, body: str, family: str, episodes: int, seed: int) -> dict[str, float]:
    """Successes, seconds per episode and rollouts per episode of ``agent`` on one cell."""
    t0 = time.perf_counter()
    report = alice_gym.evaluate(agent, body, scenario=family, episodes=episodes, seed=seed,
                                control="commands", imitator_start="random")
    wall = time.perf_counter() - t0
    eps = report.episodes
    return {"success": sum(bool(e.success) for e in eps), "s": wall / len(eps),
            "rollouts": sum(e.proposal_env_steps for e in eps) / len(eps)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--families", nargs="+", default=list(families()),
                        choices=list(families()), metavar="FAMILY")
    parser.add_argument("--bodies", nargs="+", default=list(BODIES), choices=BODIES)
    parser.add_argument("--seed", type=int, default=70000)
    parser.add_argument("--baseline", default="analytic", choices=BASELINES)
    args = parser.parse_args(argv)

    print(f"random_search, command level, random starts, {args.episodes} episodes from seed "
          f"{args.seed}; baseline: {args.baseline}")
    header = (f"{'body':>11} {'family':>13} {'eps':>4} {'success':>7} {'s/ep':>7} "
              f"{'rollouts/ep':>11}")
    if args.baseline != "none":
        header += f" {'base succ':>9} {'base s/ep':>9} {'s/ep ratio':>10}"
    print(header)
    print("-" * len(header))
    totals = {"success": 0, "episodes": 0, "worst_s": 0.0}
    for body in args.bodies:
        for family in args.families:
            row = run(RandomSearchMechanism(), body, family, args.episodes, args.seed)
            line = (f"{body:>11} {family:>13} {args.episodes:>4} {row['success']:>7} "
                    f"{row['s']:>7.2f} {row['rollouts']:>11.0f}")
            if args.baseline != "none":
                agent: Any = (RandomSearchMechanism(newton_steps=0) if args.baseline == "cem"
                              else "analytic")
                base = run(agent, body, family, args.episodes, args.seed)
                line += (f" {base['success']:>9} {base['s']:>9.2f} "
                         f"{row['s'] / max(base['s'], 1e-9):>10.2f}")
            print(line, flush=True)
            totals["success"] += row["success"]
            totals["episodes"] += args.episodes
            totals["worst_s"] = max(totals["worst_s"], row["s"])
    print(f"\nrandom_search: {totals['success']}/{totals['episodes']} episodes succeeded; "
          f"slowest cell {totals['worst_s']:.2f} s per episode")


if __name__ == "__main__":
    main()
