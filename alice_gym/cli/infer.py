"""``alice-gym infer``: infer the effect metrics from several demonstrations.

::

    alice-gym infer DEMO [DEMO ...] [--granularity G] [--candidates SPEC,SPEC,...]
                    [--confidence P] [--out FILE.json]

Each ``DEMO`` is a demonstration file (:meth:`alice_gym.Demonstration.load`)
or a scenario spec holding several demonstrations of one task
(``line-up:seed=3,demonstrations=3``); all of them together are the
demonstrations :func:`alice_gym.core.inference.infer_metrics` compares.  The score
table is printed; ``--out`` writes it as JSON (atomically, format
``alice-gym/metric-inference``).  Bad input (one demonstration, different
objects, different step counts, a bad ``--out``) prints one line and exits
with status 2.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from alice_gym.cli.common import check_path_argument
from alice_gym.core import scenarios
from alice_gym.core.demonstration import Demonstration
from alice_gym.core.errors import ConfigurationError, InputError
from alice_gym.core.inference import infer_metrics
from alice_gym.core.io import atomic_write_text, check_out
from alice_gym.core.numeric import float_option
from alice_gym.core.subgoals import GRANULARITIES

__all__ = ["register", "load_demonstrations"]

_OPTIONS = {"demonstrations": "DEMO", "candidates": "--candidates",
            "confidence": "--confidence", "granularity": "--granularity"}


def load_demonstrations(items: list[str]) -> tuple[list[Any], str | None]:
    """The demonstrations named by ``DEMO`` arguments, and a scenario's granularity if any.

    A scenario spec (:func:`alice_gym.core.scenarios.is_spec`) contributes all its
    demonstrations; anything else is read as a demonstration file.
    """
    demos: list[Any] = []
    granularity: str | None = None
    for item in items:
        if scenarios.is_spec(item):
            sc = scenarios.load(item)
            demos.extend(sc.demonstrations)
            granularity = granularity or sc.granularity
            continue
        check_path_argument(item, "DEMO", "a demonstration file or a scenario spec such as "
                            "'line-up:demonstrations=3'")

        if not Path(item).exists():
            raise InputError("no such demonstration file, and not a scenario spec (e.g. "
                             "'line-up:seed=3,demonstrations=3')", path=item)
        demos.append(Demonstration.load(item))
    return demos, granularity


def _cmd_infer(args: argparse.Namespace) -> int:
    out = check_out(args.out, kind="file", suffixes=(".json",)) if args.out is not None else None
    demos, scenario_granularity = load_demonstrations(list(args.demos))
    granularity = args.granularity or scenario_granularity or "coarse"
    candidates = None
    if args.candidates is not None:
        candidates = [c.strip() for c in args.candidates.split(",")]
    try:
        kwargs: dict[str, Any] = {}
        if args.confidence is not None:
            kwargs["confidence"] = args.confidence
        result = infer_metrics(demos, granularity, candidates, **kwargs)
    except InputError as exc:
        if exc.path is None and exc.argument in _OPTIONS:
            raise ConfigurationError(exc.reason, argument=_OPTIONS[exc.argument]) from exc
        raise
    print(result.format_table())
    if out is not None:
        atomic_write_text(out, json.dumps(result.to_dict(), indent=1) + "\n")
        print(f"wrote {out}")
    return 0


def register(sub: Any) -> None:
    """Add the ``infer`` sub-command to the ``alice-gym`` parser."""
    p = sub.add_parser("infer", help="infer the effect metrics from several demonstrations")
    p.add_argument("demos", nargs="+", metavar="DEMO",
                   help="demonstration files, or scenario specs with several demonstrations "
                        "(e.g. line-up:seed=3,demonstrations=3)")
    p.add_argument("--granularity", choices=GRANULARITIES, default=None,
                   help="sub-goal granularity (default: the scenario's, else coarse)")
    p.add_argument("--candidates", default=None, metavar="SPEC,SPEC,...",
                   help="candidate metrics, e.g. relative_displacement+rotation,"
                        "absolute_displacement+orientation (default: every combination)")
    p.add_argument("--confidence", type=float_option(), default=None, metavar="P",
                   help="posterior below which an object is ambiguous (default 0.95)")
    p.add_argument("--out", default=None, metavar="FILE.json", help="write the table as JSON")
    p.set_defaults(func=_cmd_infer)
