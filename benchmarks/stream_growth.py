"""Benchmark a library carried over a stream of demonstrations against a fresh one.

For each body and stream seed, :func:`alice_gym.alice.stream.run_stream` runs the
same shuffled stream (by default 20 demonstrations: ``move-one``, ``rotate-all``,
``swap`` and ``triangle``, scenario seeds 101-105, none of which the tests use)
under the four conditions (carried or fresh library, with or without the history
mechanism), one exposure per demonstration, key mode ``object`` with adaptation,
exactly as ``alice-gym alice stream --compare`` runs it.  It prints, per body and
condition, over the last five demonstrations of each stream:

* the share of sub-goals needing action served from the library on the first
  exposure (and how many of those with adapted parts);
* the mechanism's own search cost (low-level steps of its rollouts) and the
  loop's verification rollouts of library parts, and the fresh/carried ratio;
* success, and the library entries added in the first and the last five
  demonstrations (growth slowing down).

Then report-run1's library (manipulator and robots, command level, object keys)
on report-run2's first exposure: its hits.

Usage::

    .venv/bin/python benchmarks/stream_growth.py                    # 2 bodies x 3 seeds
    .venv/bin/python benchmarks/stream_growth.py --bodies robots --seeds 1 --generator analytic
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from tqdm.auto import tqdm

from alice_gym.alice.loop import LoopConfig, run
from alice_gym.alice.stream import CONDITIONS, StreamConfig, parse_scenarios, run_stream, shuffled
from alice_gym.core.io import atomic_write_text
from alice_gym.suite.imitate import make_env

STREAM = "move-one:seed=101..105,rotate-all:seed=101..105,swap:seed=101..105,triangle:seed=101..105"
#: Environment arguments per body (the robots turn on the spot, so rotate-all asks for action).
ENV_KWARGS: dict[str, dict[str, Any]] = {"manipulator": {}, "robots": {"match_orientation": True}}


def tail_figures(rows: list[dict[str, Any]], last: int) -> dict[str, float]:
    """The figures of one condition's rows over its last ``last`` demonstrations."""
    tail = rows[-last:]
    need = sum(r["needing_first"] for r in tail)
    return {
        "served": sum(r["served_first"] for r in tail) / need if need else float("nan"),
        "adapted": sum(r["served_adapted_first"] for r in tail) / need if need else float("nan"),
        "search": float(sum(r["search_sim_steps"] for r in tail)),
        "library": float(sum(r["library_sim_steps"] for r in tail)),
        "success": sum(r["success_first"] for r in tail) / len(tail),
        "added_first": float(sum(r["entries_added"] for r in rows[:last])),
        "added_last": float(sum(r["entries_added"] for r in tail)),
    }


def run_body(body: str, seeds: list[int], args: argparse.Namespace) -> dict[str, list[dict]]:
    """Every condition's rows of every stream seed on one body."""
    out: dict[str, list[dict]] = {c: [] for c in CONDITIONS}
    specs = parse_scenarios(args.scenarios)
    bar = tqdm(total=len(seeds) * len(CONDITIONS) * len(specs), desc=body, unit="demo")
    for seed in seeds:
        cfg = StreamConfig(LoopConfig(exposures=1, seed=seed, key_mode="object",
                                      warm_radius=0.1, adapt=True, progress=False),
                           CONDITIONS)  # fmt: skip
        record = run_stream(
            shuffled(specs, seed),
            lambda s: make_env(body, scenario=s, control="commands", **ENV_KWARGS[body]),
            args.generator, cfg, progress=lambda row: bar.update(1))
        for c in CONDITIONS:
            out[c].append([r for r in record.rows if r["condition"] == c])
    bar.close()
    return out


def print_body(body: str, runs: dict[str, list[list[dict]]], last: int,
               md: list[str]) -> None:
    """One table per body: each condition's figures averaged over the stream seeds (printed,
    and as markdown rows into ``md``)."""
    print(f"\n{body}: last {last} demonstrations of {len(runs['carried'])} streams")
    head = (f"{'condition':<20} {'served':>7} {'adapted':>8} {'search':>9} {'ratio':>6} "
            f"{'verify':>8} {'success':>8} {'added 1st':>9} {'added last':>10}")
    print(head)
    print("-" * len(head))
    md += [f"\n### {body} (last {last} of 20 demonstrations, mean of {len(runs['carried'])} "
           "streams)\n", "| condition | served | of them adapted | search sim steps | fresh / "
           "this | verification sim steps | success | entries added, first 5 | last 5 |",
           "|---|---|---|---|---|---|---|---|---|"]
    figures = {}
    for c, streams in runs.items():
        per = [tail_figures(rows, last) for rows in streams]
        figures[c] = {k: sum(p[k] for p in per) / len(per) for k in per[0]}
    for c, f in figures.items():
        base = figures["fresh" if "no-history" not in c else "fresh-no-history"]["search"]
        ratio = base / f["search"] if f["search"] else float("inf")
        print(f"{c:<20} {f['served']:>7.0%} {f['adapted']:>8.0%} {f['search']:>9.0f} "
              f"{ratio:>5.1f}x {f['library']:>8.0f} {f['success']:>8.0%} "
              f"{f['added_first']:>9.1f} {f['added_last']:>10.1f}")
        md.append(f"| {c} | {f['served']:.0%} | {f['adapted']:.0%} | {f['search']:.0f} | "
                  f"{ratio:.1f}x | {f['library']:.0f} | {f['success']:.0%} | "
                  f"{f['added_first']:.1f} | {f['added_last']:.1f} |")


def report_runs(generator: str, md: list[str]) -> None:
    """report-run1's library on report-run2's first exposure: its hits, per body."""
    print("\nreport-run1's library on report-run2 (first exposure, object keys)")
    md += ["\n### report-run1's library on report-run2's first exposure (object keys)\n",
           "| body | entries from report-run1 | hits | sub-goals served |", "|---|---|---|---|"]
    for body in ("manipulator", "robots"):
        env = make_env(body, scenario="report-run1", control="commands")
        first = run(env, generator, exposures=1, key_mode="object", progress=False)
        env.close()
        env = make_env(body, scenario="report-run2", control="commands")
        second = run(env, generator, exposures=1, key_mode="object", library=first.library,
                     progress=False)
        env.close()
        row = second.rows[0]
        print(f"  {body:<12} {len(first.library or [])} entries from report-run1: "
              f"{row['hits']} hits, {row['served']}/{row['needing_action']} sub-goals served")
        md.append(f"| {body} | {len(first.library or [])} | {row['hits']} | "
                  f"{row['served']}/{row['needing_action']} |")


def main() -> None:
    """Parse the options and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bodies", default="manipulator,robots")
    ap.add_argument("--seeds", default="1,2,3", help="stream (shuffle and loop) seeds")
    ap.add_argument("--scenarios", default=STREAM)
    ap.add_argument("--generator", default="random_search")
    ap.add_argument("--last", type=int, default=5)
    ap.add_argument("--markdown", default=None, metavar="FILE",
                    help="also write the tables as markdown (agents/STREAM_BENCHMARK.md)")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    md = ["# A library carried over a stream of demonstrations", "",
          "Generated by `python benchmarks/stream_growth.py " + " ".join(sys.argv[1:]) + "` "
          f"({args.generator}, command level, key mode object with adaptation, one exposure "
          "per demonstration; stream: `" + args.scenarios + "`, shuffled by each seed "
          f"{args.seeds}). `docs/library.md` says what the columns mean."]
    for body in args.bodies.split(","):
        print_body(body, run_body(body, seeds, args), args.last, md)
    report_runs(args.generator, md)
    if args.markdown:
        atomic_write_text(args.markdown, "\n".join(md) + "\n")
        print(f"wrote {args.markdown}")


if __name__ == "__main__":
    main()
