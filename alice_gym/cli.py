"""The ``alice-gym`` command line.

Sub-commands::

    alice-gym subgoals DEMO [--granularity G] [--direction-threshold D] [--rotation-threshold R]
    alice-gym solve DEMO_OR_SCENARIO [--start START.csv] --metrics SPEC [--granularity G]
                    [--on-blocked P] --out RECIPE.json
    alice-gym plot DEMO_OR_SCENARIO [--start START.csv] [--metrics SPEC ...] [--granularity G]
                   [--on-blocked P] --out DIR

``DEMO`` is a demonstration file (long CSV or Polhemus LIBERTY ASCII);
``DEMO_OR_SCENARIO`` may also name a bundled scenario (``alice-gym scenarios``
lists them).  Bad input prints one line on stderr and exits with status 2,
writing no output file.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from alice_gym.errors import AliceGymError, InputError, choices_text
from alice_gym.motion import BLOCKED_POLICIES
from alice_gym.solver import SOLVE_ORDERS
from alice_gym.subgoals import GRANULARITIES

__all__ = ["main", "build_parser", "resolve_source", "Source"]

_Handler = Callable[[argparse.Namespace], int]


class Source:
    """A demonstration plus an imitator start and workspace, from a scenario or files."""

    def __init__(self, name: str, demonstration: Any, start: np.ndarray, workspace: Any,
                 metrics: tuple[str, ...] = (), granularity: str | None = None) -> None:
        self.name = name
        self.demonstration = demonstration
        self.start = start
        self.workspace = workspace
        self.metrics = metrics
        self.granularity = granularity


def resolve_source(spec: str, start: str | None = None) -> Source:
    """Turn ``DEMO_OR_SCENARIO`` (and an optional ``--start`` CSV) into a :class:`Source`.

    A bundled scenario name wins over a file of the same name.  Without
    ``--start``, a scenario uses its own imitator start and a plain
    demonstration starts the imitator at the demonstration's first frame.
    """
    from alice_gym import scenarios
    from alice_gym.demonstration import Demonstration, read_start_csv

    if spec in scenarios.names():
        sc = scenarios.load(spec)
        demo = sc.demonstration
        src = Source(spec, demo, np.asarray(sc.imitator_start), sc.workspace, tuple(sc.metrics),
                     sc.granularity)
    else:
        path = Path(spec)
        if not path.exists():
            raise InputError(
                "no such demonstration file, and not a bundled scenario "
                f"({choices_text(scenarios.names())})",
                path=spec,
            )
        demo = Demonstration.load(path)
        src = Source(path.stem, demo, demo.poses[0].copy(), demo.workspace)
    if start is not None:
        names: tuple[str, ...] = tuple(src.demonstration.objects)
        objects, poses = read_start_csv(start, objects=names)
        order = [list(objects).index(o) for o in names]
        src.start = np.asarray(poses)[order]
    return src


def _extract(args: argparse.Namespace, demo: Any, default: str | None = None) -> Any:
    from alice_gym.subgoals import extract_subgoals

    granularity = args.granularity or default or "fine"
    return extract_subgoals(
        demo,
        granularity=granularity,
        direction_threshold=getattr(args, "direction_threshold", None),
        rotation_threshold=getattr(args, "rotation_threshold", None),
    )


def _cmd_subgoals(args: argparse.Namespace) -> int:
    src = resolve_source(args.demo)
    sg = _extract(args, src.demonstration, src.granularity)
    if args.json:
        print(json.dumps({"granularity": sg.granularity, "frames": [int(f) for f in sg.frames],
                          "times": [float(t) for t in sg.times]}))
    else:
        print(f"# {len(sg)} critical frames ({sg.granularity})")
        for f, t in zip(sg.frames, sg.times):
            print(f"{int(f)}\t{float(t):.4f}")
    return 0


def _cmd_solve(args: argparse.Namespace) -> int:
    from alice_gym.solver import solve

    src = resolve_source(args.demo, args.start)
    sg = _extract(args, src.demonstration, src.granularity)
    recipe = solve(sg, args.metrics, src.start, src.workspace, on_blocked=args.on_blocked,
                   footprints=src.demonstration.footprints, order=args.order)
    recipe.to_json(args.out)
    worst = float(np.max(recipe.residuals)) if recipe.residuals.size else 0.0
    print(f"wrote {args.out}: {len(recipe)} sub-goals, {len(recipe.objects)} objects, "
          f"max residual {worst:.4g}, blocked moves {recipe.info.get('blocked_moves', 0)}")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from alice_gym.reproduce import write_core_figures

    src = resolve_source(args.demo, args.start)
    metrics = tuple(args.metrics) if args.metrics else src.metrics
    written = write_core_figures(src, Path(args.out), metrics=metrics,
                                 granularity=args.granularity or src.granularity or "fine",
                                 on_blocked=args.on_blocked)
    for path in written:
        print(path)
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from alice_gym import scenarios

    for name in scenarios.names():
        sc = scenarios.load(name)
        print(f"{name}\t{sc.description}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    parser = argparse.ArgumentParser(
        prog="alice-gym",
        description="JABBERWOCKY / ALICE: imitate the effects of a demonstration across embodiments.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def granularity(p: argparse.ArgumentParser) -> None:
        p.add_argument("--granularity", choices=GRANULARITIES, default=None,
                       help="sub-goal granularity preset (default: the scenario's, else fine)")
        p.add_argument("--direction-threshold", type=float, default=None, metavar="DEG",
                       help="explicit direction-change threshold in degrees")
        p.add_argument("--rotation-threshold", type=float, default=None, metavar="DEG",
                       help="explicit rotation threshold in degrees")

    p = sub.add_parser("subgoals", help="print the critical frames of a demonstration")
    p.add_argument("demo", help="demonstration file or bundled scenario name")
    granularity(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_subgoals)

    p = sub.add_parser("solve", help="solve for an embodiment-independent recipe (JSON)")
    p.add_argument("demo", metavar="DEMO_OR_SCENARIO")
    p.add_argument("--start", help="imitator start configuration CSV (object,x,y,theta)")
    p.add_argument("--metrics", required=True, metavar="SPEC",
                   help="e.g. relative_displacement+rotation or red=...,green=...,blue=...")
    granularity(p)
    p.add_argument("--on-blocked", choices=BLOCKED_POLICIES, default="stop")
    p.add_argument("--order", choices=SOLVE_ORDERS, default="dependency",
                   help="solving order within a sub-goal (objects = the report's; search: "
                        "another order where the dependency order's moves are blocked)")
    p.add_argument("--out", required=True, metavar="RECIPE.json")
    p.set_defaults(func=_cmd_solve)

    p = sub.add_parser("plot", help="figures in the report's style (figures 7, 8, 9, 11)")
    p.add_argument("demo", metavar="DEMO_OR_SCENARIO")
    p.add_argument("--start", help="imitator start configuration CSV")
    p.add_argument("--metrics", action="append", metavar="SPEC",
                   help="metric spec (repeatable; default: the scenario's report specs)")
    granularity(p)
    p.add_argument("--on-blocked", choices=BLOCKED_POLICIES, default="stop")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=_cmd_plot)

    p = sub.add_parser("scenarios", help="list the bundled scenarios")
    p.set_defaults(func=_cmd_scenarios)

    _register_extensions(sub)
    return parser


def _register_extensions(sub: Any) -> None:
    """Sub-commands of the upper layers (environments, ALICE), if importable."""
    import importlib
    import importlib.util

    for module in ("alice_gym.cli_imitate", "alice_gym.alice.cli"):
        if importlib.util.find_spec(module) is not None:
            importlib.import_module(module).register(sub)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``alice-gym`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: _Handler = args.func
    try:
        return handler(args)
    except AliceGymError as exc:
        message = " ".join(str(exc).split())
        print(f"alice-gym: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
