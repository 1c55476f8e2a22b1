#!/usr/bin/env python
"""Reproduce the report's two experiments (section 10) into an output folder.

For both bundled runs (``report-run1``: figures 7-13; ``report-run2``:
figures 14-16) and every metric combination the report uses, this writes the
demonstration and critical-point figures, the start configurations, and each
recipe's paths, then (where the simulated platforms are installed) executes
the recipes on the manipulator and the three robots, with one video per run
and platform.  ``out/README.md`` indexes everything.

Usage::

    python demos/reproduce_report.py --out out [--platforms manipulator,robots] [--no-video]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tqdm import tqdm

from alice_gym import scenarios
from alice_gym.cli import Source
from alice_gym.errors import AliceGymError, ConfigurationError, choices_text
from alice_gym.io import atomic_write_text, check_output_path, staged_output_dir
from alice_gym.reproduce import slug, write_core_figures


def _reproduce(args: argparse.Namespace, out: Path) -> None:
    """Write every figure (and video) and the index README.md into ``out``."""
    runs = [r for r in args.runs.split(",") if r]
    platforms = [] if args.platforms == "none" else [p for p in args.platforms.split(",") if p]
    index = ["# alice-gym: the report's experiments reproduced", ""]
    t0 = time.perf_counter()
    for run in tqdm(runs, desc="runs"):
        sc = scenarios.load(run)
        src = Source(run, sc.demonstration, sc.imitator_start, sc.workspace, sc.metrics, sc.granularity)
        folder = out / run
        write_core_figures(src, folder / "analytic", metrics=sc.metrics, granularity=sc.granularity)
        index += [f"## {run}", "", sc.description, "",
                  f"![demonstration]({run}/analytic/demonstration.png)",
                  f"![start]({run}/analytic/start.png)", "",
                  "| metrics | recipe |", "|---|---|"]
        for spec in sc.metrics:
            index.append(f"| `{spec}` | ![]({run}/analytic/recipe-{slug(spec)}.png) |")
        index.append("")
        if platforms:
            try:
                from alice_gym.imitate import imitate_all
            except ImportError:
                print("simulated platforms not available: analytic figures only", file=sys.stderr)
                platforms = []
            else:
                index += imitate_all(run, sc, platforms, folder, video=not args.no_video)
    index.append(f"_generated in {time.perf_counter() - t0:.1f} s_")
    atomic_write_text(out / "README.md", "\n".join(index) + "\n")


def main(argv: list[str] | None = None) -> int:
    """Reproduce the experiments; bad input prints one line and returns 2, writing nothing."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out")
    parser.add_argument("--runs", default="report-run1,report-run2")
    parser.add_argument("--platforms", default="manipulator,robots",
                        help="comma-separated simulated platforms, or 'none'")
    parser.add_argument("--no-video", action="store_true")
    args = parser.parse_args(argv)
    try:
        check_output_path(args.out, argument="--out", kind="dir")
        for run in (r for r in args.runs.split(",") if r):
            if run not in scenarios.names():
                raise ConfigurationError(f"unknown run {run!r}; valid: "
                                         f"{choices_text(scenarios.names())}", argument="--runs")
        with staged_output_dir(args.out) as scratch:  # an error leaves no partial output
            _reproduce(args, scratch)
    except AliceGymError as exc:
        print(f"{parser.prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(f"wrote {Path(args.out) / 'README.md'}")
    return 0

if __name__ == "__main__":
    sys.exit(main())
