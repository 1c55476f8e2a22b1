#!/usr/bin/env python
"""Reproduce the report's two experiments (section 10) into an output folder.

For both bundled runs (``report-run1``: figures 7-13; ``report-run2``:
figures 14-16) and every metric combination the report uses, this writes the
demonstration and critical-point figures, the start configurations, and each
recipe's paths, then (where the simulated platforms are installed) executes
the recipes on the manipulator and the three robots, with one video per run
and platform.  Then an ALICE section: the learning curves of the ``analytic``,
``random`` and ``random_search`` generating mechanisms, with and without the
history mechanism, on both platforms at command level (report-run1, fine
granularity, random starts; ``agents.benchmark`` with a small grid), a small
short stream of demonstrations with one library carried against a fresh one
(``alice-gym alice stream``: eight demonstrations, both bodies), a small
grid of the suite's leaderboard (``alice-gym benchmark``: three families, both
bodies, Demo and TestStart, 3 episodes), and the
learned mechanisms' training curves over seeds (``agents/curves``, committed,
plotted by :mod:`agents.curves`).  Before it,
the task families' page (``demos/families.py``): every generated family's
demonstration and its analytic imitation on both platforms.
``out/README.md`` indexes everything.

Usage::

    python demos/reproduce_report.py --out out [--platforms manipulator,robots] [--no-video]
        [--alice-seeds 2] [--alice-exposures 5] [--no-alice] [--no-families]
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

from tqdm import tqdm

from agents import benchmark, curves
from alice_gym.alice.loop import LoopConfig
from alice_gym.alice.stream import StreamConfig, parse_scenarios, plot_stream, run_stream, shuffled
from alice_gym.cli.common import Source
from alice_gym.core import scenarios
from alice_gym.core.errors import AliceGymError, ConfigurationError, choices_text
from alice_gym.core.io import atomic_write_text, check_output_path, staged_output_dir
from alice_gym.core.numeric import int_option
from alice_gym.core.reproduce import slug, write_core_figures
from alice_gym.suite.imitate import imitate_all, make_env
from alice_gym.suite.leaderboard import LeaderboardOptions, run_leaderboard

#: the small leaderboard of the page: three families, both bodies, command level
DEMO_BOARD = LeaderboardOptions(mechanisms=("analytic", "random"), episodes=3,
                                families=("move-one", "swap", "triangle"),
                                variants=("Demo", "TestStart"), controls=("commands",))

#: the repository this demo belongs to (its agents/ is not an installed package)
CHECKOUT = Path(__file__).resolve().parents[1]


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
            index += imitate_all(run, sc, platforms, folder, video=not args.no_video)
    if not args.no_families:
        index += _families_section(out / "families", platforms)
    if platforms and not args.no_alice:
        index += _alice_section(out / "alice", platforms, args.alice_seeds, args.alice_exposures)
    if platforms and not args.no_alice:
        index += _stream_section(out / "stream", platforms)
    if platforms and not args.no_alice:
        index += _leaderboard_section(out / "leaderboard")
    if not args.no_alice:
        index += _learned_section(out / "learned")
    index.append(f"_generated in {time.perf_counter() - t0:.1f} s_")
    atomic_write_text(out / "README.md", "\n".join(index) + "\n")


def _families_section(out: Path, platforms: list[str]) -> list[str]:
    """The task families' page (demos/families.py) into ``out``; the README lines."""
    spec = importlib.util.spec_from_file_location(
        "alice_gym_demo_families", Path(__file__).resolve().parent / "families.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    lines: list[str] = module.families_section(out, platforms, prefix="families")
    return lines


def _alice_section(out: Path, platforms: list[str], seeds: int, exposures: int) -> list[str]:
    """Run the ALICE benchmark grid at command level into ``out``; the README lines."""
    generators = ["analytic", "random", "random_search"]
    tasks, notes = benchmark.build_tasks(platforms, generators, None, seeds, exposures,
                                         granularity="fine", random_starts=True,
                                         controls=("commands",))
    t0 = time.perf_counter()
    rows = benchmark.run_benchmark(tasks, backend="local")
    header = (f"{len(tasks)} runs: report-run1, granularity fine, random starts, command level, "
              f"{seeds} seeds x {exposures} exposures, {time.perf_counter() - t0:.0f} s")
    benchmark.write_outputs(rows, notes, out, header)
    table = benchmark.markdown_table(benchmark.summarise(rows), notes, header)
    body = table.split("\n", 2)[2]  # without the table's own title
    return ["## ALICE: generating mechanisms learning over exposures", "",
            "`python -m agents.benchmark --control commands --random-starts --granularity fine "
            f"--seeds {seeds} --exposures {exposures}` in small; the full figures are in "
            "`agents/ALICE_BENCHMARK.md` and the notes in `docs/notes/`.", "",
            "![learning curves](alice/learning_curves.png)", "",
            "![library growth](alice/library_growth.png)", "", body, ""]


#: the short stream of the page: eight demonstrations, shuffled, command level
DEMO_STREAM = "move-one:seed=201..202,rotate-all:seed=201..202,swap:seed=201..202,triangle:seed=201..202"


def _stream_section(out: Path, platforms: list[str]) -> list[str]:
    """A short stream of demonstrations (:data:`DEMO_STREAM`) per body, carried against fresh,
    into ``out``; the README lines."""
    lines = ["## ALICE over a stream of demonstrations", ""]
    for body in platforms:
        env_kwargs = {"match_orientation": True} if body == "robots" else {}
        t0 = time.perf_counter()
        specs = shuffled(parse_scenarios(DEMO_STREAM), 0)
        cfg = StreamConfig(LoopConfig(exposures=1, key_mode="object", warm_radius=0.1,
                                      adapt=True, progress=False), ("carried", "fresh"))
        record = run_stream(specs, lambda spec, b=body, kw=env_kwargs: make_env(
            b, scenario=spec, control="commands", **kw), "random_search", cfg)
        folder = out / body
        folder.mkdir(parents=True, exist_ok=True)
        record.to_csv(folder / "stream.csv")
        plot_stream(record.rows, folder / "growth.png", f"{body}, random_search, 8 demonstrations")
        kwargs = " --env-kwargs '{\"match_orientation\": true}'" if env_kwargs else ""
        cost = {c: sum(r["search_sim_steps"] for r in record.rows if r["condition"] == c)
                for c in ("carried", "fresh")}  # fmt: skip
        lines += [f"`alice-gym alice stream --scenarios '{DEMO_STREAM}' --shuffle 0 --platform "
                  f"{body}{kwargs} --generator random_search --exposures 1 --out "
                  f"out/stream/{body}` and again with `--fresh-library` "
                  f"({time.perf_counter() - t0:.0f} s): the mechanism's search took "
                  f"{cost['carried']} low-level steps with the carried library, "
                  f"{cost['fresh']} with a fresh one.", "",
                  f"![stream {body}](stream/{body}/growth.png)", ""]
    return lines + ["`docs/library.md` says how the library carries; the figures over 20 "
                    "demonstrations and 3 streams are in `agents/STREAM_BENCHMARK.md`.", ""]


def _leaderboard_section(out: Path) -> list[str]:
    """A small grid of the suite's leaderboard (:data:`DEMO_BOARD`) into ``out``; the README
    lines."""
    t0 = time.perf_counter()
    run_leaderboard(DEMO_BOARD, out, workers=2, progress=False)
    text = (out / "leaderboard.md").read_text(encoding="utf-8").split("\n", 1)[1]
    tables = "\n".join("#" + line if line.startswith("#") else line for line in text.split("\n"))
    o = DEMO_BOARD
    command = (f"alice-gym benchmark --mechanisms {','.join(o.mechanisms)} --episodes "
               f"{o.episodes} --families {','.join(o.families)} --variants "
               f"{','.join(o.variants)} --controls commands --workers 2 --out out/leaderboard")
    return ["## The suite's leaderboard, in small", "",
            f"`{command}` ({time.perf_counter() - t0:.0f} s); the whole grid is in "
            "`agents/BENCHMARK.md` and `docs/leaderboard.md` says how to read it.", "",
            "![leaderboard](leaderboard/leaderboard.png)", "", tables, ""]


def _learned_section(out: Path) -> list[str]:
    """The learned mechanisms' training curves (``agents/curves``, committed) into ``out``."""
    sections = curves.write_all(CHECKOUT / "agents" / "curves", out)
    body = "\n".join(line for lines in sections.values() for line in lines)
    return ["## Learned generating mechanisms: training curves over seeds", "",
            "The committed in-training evaluations of `agents.train` (`agents/curves/`, one "
            "CSV per training seed), plotted by `python -m agents.curves plot --out "
            "out/learned`; the shipped models are in `agents/trained/`.", "",
            body.replace("](", "](learned/"), ""]


def main(argv: list[str] | None = None) -> int:
    """Reproduce the experiments; bad input prints one line and returns 2, writing nothing."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out")
    parser.add_argument("--runs", default="report-run1,report-run2")
    parser.add_argument("--platforms", default="manipulator,robots",
                        help="comma-separated simulated platforms, or 'none'")
    parser.add_argument("--no-video", action="store_true")
    parser.add_argument("--no-alice", action="store_true",
                        help="skip the ALICE and learned-mechanism learning-curve sections")
    parser.add_argument("--no-families", action="store_true",
                        help="skip the task families' page (demos/families.py)")
    parser.add_argument("--alice-seeds", type=int_option, default=2, help="seeds of the ALICE section")
    parser.add_argument("--alice-exposures", type=int_option, default=5,
                        help="exposures of the ALICE section")
    args = parser.parse_args(argv)
    try:
        check_output_path(args.out, argument="--out", kind="dir")
        for flag, value in (("--alice-seeds", args.alice_seeds),
                            ("--alice-exposures", args.alice_exposures)):
            if not 1 <= value <= 1000:
                raise ConfigurationError(f"must be in [1, 1000], got {value}", argument=flag)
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
