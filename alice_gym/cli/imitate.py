"""``alice-gym imitate``: solve, command, execute and capture on a simulated platform."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from alice_gym.bodies.registration import PLATFORMS
from alice_gym.cli.common import check_path_argument, resolve_source
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.io import check_out, parse_json_object
from alice_gym.core.motion import BLOCKED_POLICIES
from alice_gym.core.solver import SOLVE_ORDERS
from alice_gym.core.subgoals import GRANULARITIES
from alice_gym.suite.imitate import check_env_kwargs, imitate

__all__ = ["register"]

#: environment keyword arguments that an option of ``alice-gym imitate`` sets
OPTION_ENV_KWARGS = {"scenario": "SCENARIO", "metrics": "--metrics", "granularity": "--granularity",
                     "imitator_start": "--start", "render_mode": "--no-video"}


def _cmd_imitate(args: argparse.Namespace) -> int:
    out = check_out(args.out, kind="dir")  # before any work
    # validates the source and --start early
    src = resolve_source(args.source, args.start, argument="SCENARIO")
    env_kwargs = parse_json_object(args.env_kwargs, "--env-kwargs")
    check_env_kwargs(env_kwargs, argument="--env-kwargs", owners=OPTION_ENV_KWARGS)
    name, sep, path = args.controller.partition(":")
    if sep:
        check_path_argument(path, "--controller", f"a file after '{name}:'")
    start = np.asarray(src.start) if args.start is not None else None
    try:
        summary = imitate(args.source, args.platform, args.metrics, out, start=start,
                          granularity=args.granularity, on_blocked=args.on_blocked,
                          order=args.order,
                          video=not args.no_video, env_kwargs=env_kwargs,
                          controller=args.controller)
    except ConfigurationError as exc:
        if exc.argument not in ("generator", "path") or exc.path is not None:
            raise
        # the generating mechanism (and its PATH) is named by --controller here
        raise ConfigurationError(exc.reason, argument="--controller") from exc
    state = "success" if summary["success"] else "fell short"
    print(f"{args.platform}: {state}: {summary['subgoals_achieved']}/{summary['n_subgoals']} "
          f"sub-goals in {summary['steps']} steps; wrote {args.out}")
    return 0 if summary["success"] else 1


def register(sub: Any) -> None:
    """Add the ``imitate`` sub-command to the ``alice-gym`` parser."""
    p = sub.add_parser("imitate", help="execute the recipe on a simulated platform and capture it")
    p.add_argument("source", metavar="SCENARIO", help="bundled scenario or demonstration file")
    p.add_argument("--platform", choices=sorted(PLATFORMS), required=True)
    p.add_argument("--metrics", required=True, metavar="SPEC")
    p.add_argument("--start", help="imitator start configuration CSV")
    p.add_argument("--granularity", choices=GRANULARITIES, default=None)
    p.add_argument("--on-blocked", choices=BLOCKED_POLICIES, default="stop")
    p.add_argument("--order", choices=SOLVE_ORDERS, default="dependency",
                   help="the solver's order (search: another order where a move is blocked)")
    p.add_argument("--no-video", action="store_true", help="skip rendering the video")
    p.add_argument("--controller", default="scripted", metavar="NAME[:PATH]",
                   help="'scripted' (default) or a generating mechanism, e.g. sb3:MODEL.zip")
    p.add_argument("--env-kwargs", default=None, metavar="JSON",
                   help='extra environment arguments, e.g. \'{"control": "joint"}\'; a key '
                        "that an option sets (scenario, metrics, granularity, imitator_start, "
                        "render_mode) is an error")
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=_cmd_imitate)
