"""``alice-gym imitate``: solve, command, execute and capture on a simulated platform."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from alice_gym.io import parse_json_object
from alice_gym.motion import BLOCKED_POLICIES
from alice_gym.solver import SOLVE_ORDERS
from alice_gym.subgoals import GRANULARITIES

__all__ = ["register"]

PLATFORM_NAMES = ("manipulator", "robots")


def _cmd_imitate(args: argparse.Namespace) -> int:
    from alice_gym.cli import resolve_source
    from alice_gym.imitate import imitate

    src = resolve_source(args.source, args.start)  # validates the source and --start early
    env_kwargs = parse_json_object(args.env_kwargs, "--env-kwargs")
    start = np.asarray(src.start) if args.start else None
    summary = imitate(args.source, args.platform, args.metrics, args.out, start=start,
                      granularity=args.granularity, on_blocked=args.on_blocked,
                      order=args.order,
                      video=not args.no_video, env_kwargs=env_kwargs,
                      controller=args.controller)
    state = "success" if summary["success"] else "fell short"
    print(f"{args.platform}: {state}: {summary['subgoals_achieved']}/{summary['n_subgoals']} "
          f"sub-goals in {summary['steps']} steps; wrote {args.out}")
    return 0 if summary["success"] else 1


def register(sub: Any) -> None:
    """Add the ``imitate`` sub-command to the ``alice-gym`` parser."""
    p = sub.add_parser("imitate", help="execute the recipe on a simulated platform and capture it")
    p.add_argument("source", metavar="SCENARIO", help="bundled scenario or demonstration file")
    p.add_argument("--platform", choices=sorted(PLATFORM_NAMES), required=True)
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
                   help='extra environment arguments, e.g. \'{"control": "joint"}\'')
    p.add_argument("--out", required=True, metavar="DIR")
    p.set_defaults(func=_cmd_imitate)
