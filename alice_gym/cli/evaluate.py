"""``alice-gym evaluate``: the evaluation protocol from the command line.

::

    alice-gym evaluate AGENT --env ENV [--scenario S] [--variant V] [--control C]
                       [--metrics SPEC] [--granularity G] [--episodes N] [--seed S]
                       [--env-kwargs JSON] [--out REPORT.json] [--markdown TABLE.md] [--quiet]

``AGENT`` is a generating mechanism spec (``analytic``, ``random``,
``random_search``, ``sb3:MODEL.zip``, any registered ``NAME[:PATH]``);
``ENV`` an environment id (``Jabberwocky-Robots-v0``) or a platform
(``robots``, ``manipulator``).  Prints the Markdown table of
:func:`alice_gym.evaluate`'s report; ``--out`` also writes the whole report as
JSON and ``--markdown`` the table, each atomically.  Every option is checked
before the first episode; bad input prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
from typing import Any

from alice_gym.core.errors import ConfigurationError, InputError
from alice_gym.core.io import atomic_write_text, check_out, parse_json_object
from alice_gym.core.numeric import int_option
from alice_gym.core.outputs import check_output_not_input
from alice_gym.core.subgoals import GRANULARITIES
from alice_gym.suite.evaluation import MAX_EPISODES, MAX_SEED, evaluate, resolve_env_id

__all__ = ["register"]

#: API argument names -> this command's options, for error messages
_OPTIONS = {"agent": "AGENT", "env_id": "--env", "episodes": "--episodes", "seed": "--seed",
            "env_kwargs": "--env-kwargs", "variant": "--variant", "scenario": "--scenario",
            "metrics": "--metrics", "granularity": "--granularity", "control": "--control",
            "generator": "AGENT"}


def _cmd_evaluate(args: argparse.Namespace) -> int:
    out = None if args.out is None else check_out(args.out, kind="file", suffixes=(".json",))
    md = None if args.markdown is None else check_out(args.markdown, kind="file",
                                                      argument="--markdown")
    if out is not None and md is not None and out.resolve() == md.resolve():
        raise ConfigurationError("is the same file as --out", argument="--markdown")
    name, sep, model = str(args.agent).partition(":")  # an agent's file is an input
    if sep and model:
        for path, option in ((out, "--out"), (md, "--markdown")):
            if path is not None:
                check_output_not_input(path, [model], argument=option)
    if not 1 <= args.episodes <= MAX_EPISODES:
        raise ConfigurationError(f"must be in 1..{MAX_EPISODES}, got {args.episodes}",
                                 argument="--episodes")
    if not 0 <= args.seed <= MAX_SEED:
        raise ConfigurationError(f"must be in 0..{MAX_SEED}, got {args.seed}", argument="--seed")
    env_kwargs: dict[str, Any] = parse_json_object(args.env_kwargs, "--env-kwargs")
    for key, value in (("control", args.control), ("metrics", args.metrics),
                       ("granularity", args.granularity)):
        if value is not None:
            if key in env_kwargs:
                raise ConfigurationError(f"key {key!r} is also set by --{key}; give it in one "
                                         "place", argument="--env-kwargs")
            env_kwargs[key] = value
    for key in ("scenario", "variant"):
        if key in env_kwargs:
            raise ConfigurationError(f"key {key!r}: use --{key}", argument="--env-kwargs")
    try:
        env_id = resolve_env_id(args.env)
        report = evaluate(args.agent, env_id, scenario=args.scenario, variant=args.variant,
                          episodes=args.episodes, seed=args.seed, progress=not args.quiet,
                          **env_kwargs)
    except InputError as exc:
        if exc.path is None and exc.argument in _OPTIONS:
            raise ConfigurationError(exc.reason, argument=_OPTIONS[exc.argument]) from exc
        raise
    table = report.to_markdown()
    if out is not None:
        atomic_write_text(out, report.to_json())
    if md is not None:
        atomic_write_text(md, table)
    print(table, end="")
    return 0


def register(sub: Any) -> None:
    """Add the ``evaluate`` sub-command to the ``alice-gym`` parser."""
    p = sub.add_parser("evaluate", help="evaluate an agent: success rate with a 95%% interval, "
                                        "score, metrics, steps (JSON and Markdown)")
    p.add_argument("agent", metavar="AGENT",
                   help="generating mechanism: analytic, random, random_search, sb3:MODEL.zip, "
                        "or any registered NAME[:PATH]")
    p.add_argument("--env", required=True, metavar="ENV",
                   help="environment id (Jabberwocky-Robots-v0, Jabberwocky-Manipulator-v0) or "
                        "platform (robots, manipulator)")
    p.add_argument("--scenario", default=None, metavar="S",
                   help="scenario (default: the environment's, report-run1)")
    p.add_argument("--variant", default=None, metavar="V", help="test variant (default: none)")
    p.add_argument("--control", default=None, metavar="C",
                   help="control level: commands or a low-level mode (default: the environment's)")
    p.add_argument("--metrics", default=None, metavar="SPEC")
    p.add_argument("--granularity", choices=GRANULARITIES, default=None)
    p.add_argument("--episodes", type=int_option, default=10, metavar="N",
                   help="episodes, episode i reset with seed + i (default 10)")
    p.add_argument("--seed", type=int_option, default=0, metavar="S", help="first seed (default 0)")
    p.add_argument("--env-kwargs", default=None, metavar="JSON",
                   help='further environment arguments, e.g. \'{"imitator_start": "random"}\'')
    p.add_argument("--out", default=None, metavar="REPORT.json", help="write the report as JSON")
    p.add_argument("--markdown", default=None, metavar="TABLE.md", help="write the Markdown table")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_evaluate)
