"""The ``alice-gym`` command line.

Sub-commands::

    alice-gym subgoals DEMO [--granularity G] [--direction-threshold D] [--rotation-threshold R]
    alice-gym solve DEMO_OR_SCENARIO [--start START.csv] --metrics SPEC [--granularity G]
                    [--on-blocked P] --out RECIPE.json
    alice-gym plot DEMO_OR_SCENARIO [--start START.csv] [--metrics SPEC ...] [--granularity G]
                   [--on-blocked P] --out DIR

``DEMO`` is a demonstration file (long CSV or Polhemus LIBERTY ASCII);
``DEMO_OR_SCENARIO`` may also name a bundled scenario (``alice-gym scenarios``
lists them).  Bad input -- a bad file, value or usage -- prints one line,
``alice-gym: error: ...``, on stderr and exits with status 2, writing no output
file.  Every ``--out`` is checked before any work (an existing directory where
a file is expected or the reverse, a parent that is a file, an empty path, an
unwritable location, a figure suffix matplotlib cannot write); a symlink is
written through, a FIFO or device is never replaced, and an output folder is
filled only when the command succeeds.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

import numpy as np

from alice_gym.cli import alice as alice_command
from alice_gym.cli import benchmark as benchmark_command
from alice_gym.cli import dataset as dataset_command
from alice_gym.cli import evaluate as evaluate_command
from alice_gym.cli import imitate as imitate_command
from alice_gym.cli import infer as infer_command
from alice_gym.cli.common import resolve_source
from alice_gym.cli.scenarios import print_families
from alice_gym.core.errors import AliceGymError, InputError
from alice_gym.core.io import check_out, staged_output_dir
from alice_gym.core.motion import BLOCKED_POLICIES
from alice_gym.core.numeric import float_option
from alice_gym.core.outputs import Interrupted
from alice_gym.core.reproduce import check_core_figures, write_core_figures
from alice_gym.core.solver import SOLVE_ORDERS, solve
from alice_gym.core.subgoals import GRANULARITIES, extract_subgoals

__all__ = ["main", "build_parser", "error_message"]

_Handler = Callable[[argparse.Namespace], int]


def _extract(args: argparse.Namespace, demo: Any, default: str | None = None) -> Any:
    granularity = args.granularity or default or "fine"
    return extract_subgoals(
        demo,
        granularity=granularity,
        direction_threshold=getattr(args, "direction_threshold", None),
        rotation_threshold=getattr(args, "rotation_threshold", None),
    )


def _cmd_subgoals(args: argparse.Namespace) -> int:
    src = resolve_source(args.demo, argument="DEMO")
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
    out = check_out(args.out, kind="file")
    src = resolve_source(args.demo, args.start)
    sg = _extract(args, src.demonstration, src.granularity)
    recipe = solve(sg, args.metrics, src.start, src.workspace, on_blocked=args.on_blocked,
                   footprints=src.demonstration.footprints, order=args.order)
    recipe.to_json(out)
    worst = float(np.max(recipe.residuals)) if recipe.residuals.size else 0.0
    print(f"wrote {args.out}: {len(recipe)} sub-goals, {len(recipe.objects)} objects, "
          f"max residual {worst:.4g}, blocked moves {recipe.info.get('blocked_moves', 0)}")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    out = check_out(args.out, kind="dir")
    src = resolve_source(args.demo, args.start)
    metrics = tuple(args.metrics) if args.metrics is not None else src.metrics
    check_core_figures(src, metrics, argument="--metrics")  # every spec before any figure
    with staged_output_dir(out) as scratch:  # an error exit leaves no figure behind
        written = write_core_figures(src, scratch, metrics=metrics,
                                     granularity=args.granularity or src.granularity or "fine",
                                     on_blocked=args.on_blocked)
    for path in written:
        print(out / path.relative_to(scratch))
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    return print_families()


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, ``alice-gym: error: ...``, exit 2."""

    def error(self, message: str) -> NoReturn:
        """Print the usage error on one line (with a pointer to ``--help``) and exit 2."""
        text = " ".join(message.split())
        self.exit(2, f"alice-gym: error: {text} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for documentation and tests)."""
    parser = _Parser(
        prog="alice-gym",
        description="JABBERWOCKY / ALICE: imitate the effects of a demonstration across embodiments.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def granularity(p: argparse.ArgumentParser) -> None:
        p.add_argument("--granularity", choices=GRANULARITIES, default=None,
                       help="sub-goal granularity preset (default: the scenario's, else fine)")
        p.add_argument("--direction-threshold", type=float_option(allow_inf=True), default=None, metavar="DEG",
                       help="explicit direction-change threshold in degrees")
        p.add_argument("--rotation-threshold", type=float_option(allow_inf=True), default=None, metavar="DEG",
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

    p = sub.add_parser("scenarios", help="list the scenario families and their parameters")
    p.set_defaults(func=_cmd_scenarios)

    _register_extensions(sub)
    return parser


def _register_extensions(sub: Any) -> None:
    """Sub-commands of the upper layers (environments, ALICE, datasets, inference)."""
    for module in (imitate_command, alice_command, evaluate_command, benchmark_command,
                   dataset_command, infer_command):
        module.register(sub)


#: API parameter names that errors may carry -> the option of the command line that sets them
_OPTIONS = {
    "direction_threshold": "--direction-threshold", "rotation_threshold": "--rotation-threshold",
    "granularity": "--granularity", "metrics": "--metrics", "on_blocked": "--on-blocked",
    "order": "--order", "imitator_start": "--start", "start": "--start",
    "env_kwargs": "--env-kwargs", "generator": "--generator", "exposures": "--exposures",
    "seed": "--seed", "max_steps_per_subgoal": "--max-steps", "max_steps": "--max-steps",
    "threshold": "--threshold", "platform": "--platform", "controller": "--controller",
}


def error_message(exc: AliceGymError, args: argparse.Namespace | None = None) -> str:
    """The one-line message of ``exc``, naming the command-line option where it is one.

    An error raised by the API names a parameter (``direction_threshold``);
    when the sub-command in ``args`` has the option that sets it, the message
    names the option (``--direction-threshold``) instead.
    """
    text = str(exc)
    if isinstance(exc, InputError) and exc.path is None and exc.argument in _OPTIONS:
        option = _OPTIONS[exc.argument]
        if args is not None and hasattr(args, option.lstrip("-").replace("-", "_")):
            text = f"argument {option!r}: {exc.reason}"
    return " ".join(text.split())


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``alice-gym`` console script; returns the exit status.

    Bad input of any kind (usage, values, files, ``--out``) prints one line,
    ``alice-gym: error: ...``, on stderr and returns 2.  A long command
    stopped by SIGINT or SIGTERM prints one line, ``alice-gym: interrupted:
    HINT`` (how to resume), and returns 130 or 143.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, already printed)
        return exc.code if isinstance(exc.code, int) else 2
    handler: _Handler = args.func
    try:
        return handler(args)
    except Interrupted as exc:
        print(f"alice-gym: interrupted: {' '.join(exc.hint.split())}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:  # Ctrl-C in a command that keeps no progress
        print("alice-gym: interrupted", file=sys.stderr)
        return 130
    except AliceGymError as exc:
        message = error_message(exc, args)
    except OSError as exc:  # the system refused a read or write (disk full, I/O error)
        where = f"{exc.filename}: " if exc.filename else ""
        message = " ".join(f"{where}{exc.strerror or exc}".split())
    print(f"alice-gym: error: {message}", file=sys.stderr)
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
