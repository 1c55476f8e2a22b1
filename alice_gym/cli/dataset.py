"""``alice-gym dataset create``: a Minari dataset of imitations, written locally.

::

    alice-gym dataset create --scenario S --platform robots|manipulator [--control C]
                             --episodes N --id NAMESPACE/NAME-vN --out DIR
                             [--generator NAME ...] [--seed S] [--metrics SPEC]
                             [--granularity G] [--variant V] [--attempts K]
                             [--env-kwargs JSON] [--description TEXT] [--quiet]
                             [--batch B] [--resume | --overwrite]

``DIR`` is the datasets root (what ``MINARI_DATASETS_PATH`` points at); the
dataset lands in ``DIR/NAMESPACE/NAME-vN`` (see :mod:`alice_gym.suite.datasets`).
``--generator`` (repeatable, default ``analytic``) names the generating
mechanisms; each contributes ``N`` episodes from the same seeded random
starts.  Every option is checked before the first episode; bad input prints
one line and exits with status 2, leaving nothing under ``DIR``.

The episodes are written to the dataset's folder ``B`` at a time as they are
collected.  An existing dataset (or an unfinished run) of the id is refused
unless ``--overwrite`` (replace it) or ``--resume`` (continue the run from its
last complete batch, with the same options).  SIGINT or SIGTERM keeps the
batches written and prints the command that resumes.
"""

from __future__ import annotations

import argparse
import shlex
from typing import Any

from alice_gym.bodies.registration import PLATFORM_ENV_IDS
from alice_gym.core.errors import ConfigurationError, InputError
from alice_gym.core.io import check_out, parse_json_object
from alice_gym.core.numeric import int_option
from alice_gym.core.outputs import interruptible
from alice_gym.core.subgoals import GRANULARITIES
from alice_gym.suite.datasets import BATCH_EPISODES, create_dataset, load_dataset

__all__ = ["register"]

#: API argument names -> this command's options, for error messages
_OPTIONS = {"dataset_id": "--id", "out": "--out", "episodes": "--episodes", "seed": "--seed",
            "attempts": "--attempts", "platform": "--platform", "scenario": "--scenario",
            "generators": "--generator", "generator": "--generator", "variant": "--variant",
            "env_kwargs": "--env-kwargs", "metrics": "--metrics", "granularity": "--granularity",
            "control": "--control", "batch": "--batch", "description": "--description"}

#: the options of ``dataset create`` that take a value, in the order the resume hint names them
_VALUED = ("scenario", "platform", "control", "episodes", "id", "out", "seed", "metrics",
           "granularity", "variant", "attempts", "env_kwargs", "description", "batch")


def resume_command(args: argparse.Namespace) -> str:
    """The ``alice-gym dataset create ... --resume`` command that continues ``args``' run."""
    parts = ["alice-gym", "dataset", "create"]
    for name in _VALUED:
        value = getattr(args, name)
        if value is not None:
            parts += [f"--{name.replace('_', '-')}", str(value)]
    for generator in args.generator or ():
        parts += ["--generator", generator]
    if args.quiet:
        parts.append("--quiet")
    return shlex.join([*parts, "--resume"])


def _cmd_create(args: argparse.Namespace) -> int:
    check_out(args.out, kind="dir")  # before any work
    env_kwargs = parse_json_object(args.env_kwargs, "--env-kwargs")
    hint = f"the batches written are kept; resume with: {resume_command(args)}"
    try:
        with interruptible(hint):
            path = create_dataset(
                args.id, args.out, scenario=args.scenario, platform=args.platform,
                control=args.control, episodes=args.episodes,
                generators=tuple(args.generator or ("analytic",)), seed=args.seed,
                metrics=args.metrics, granularity=args.granularity, variant=args.variant,
                attempts=args.attempts, env_kwargs=env_kwargs, description=args.description,
                batch=args.batch, progress=not args.quiet, overwrite=args.overwrite,
                resume=args.resume)  # fmt: skip
    except InputError as exc:
        if exc.path is None and exc.argument in _OPTIONS:
            raise ConfigurationError(exc.reason, argument=_OPTIONS[exc.argument]) from exc
        raise

    dataset = load_dataset(args.id, args.out)
    print(f"wrote {path}: {dataset.total_episodes} episodes, {dataset.total_steps} steps "
          f"(MINARI_DATASETS_PATH={args.out} minari.load_dataset({args.id!r}))")
    return 0


def register(sub: Any) -> None:
    """Add the ``dataset`` sub-command (``create``) to the ``alice-gym`` parser."""
    p = sub.add_parser("dataset", help="Minari datasets of imitations (written locally)")
    actions = p.add_subparsers(dest="dataset_command", required=True, metavar="ACTION")
    c = actions.add_parser("create", help="write a Minari dataset of a mechanism's imitations")
    c.add_argument("--scenario", required=True, metavar="S", help="bundled scenario")
    c.add_argument("--platform", choices=tuple(PLATFORM_ENV_IDS), required=True)
    c.add_argument("--control", default=None, metavar="C",
                   help="control level: commands or a low-level mode (default: the environment's)")
    c.add_argument("--episodes", type=int_option, required=True, metavar="N",
                   help="episodes per generating mechanism")
    c.add_argument("--id", required=True, metavar="NAMESPACE/NAME-vN",
                   help="the dataset id, e.g. alice-gym/robots-run1-v0")
    c.add_argument("--out", required=True, metavar="DIR",
                   help="the datasets root (what MINARI_DATASETS_PATH points at)")
    c.add_argument("--generator", action="append", default=None, metavar="NAME",
                   help="generating mechanism (repeatable; default analytic): analytic, random, "
                        "random_search, sb3:MODEL.zip, ...")
    c.add_argument("--seed", type=int_option, default=0, metavar="S",
                   help="episode i is reset with seed + i (default 0)")
    c.add_argument("--metrics", default=None, metavar="SPEC")
    c.add_argument("--granularity", choices=GRANULARITIES, default=None)
    c.add_argument("--variant", default=None, metavar="V",
                   help="test variant (default: none, random starts)")
    c.add_argument("--attempts", type=int_option, default=3, metavar="K",
                   help="proposals per sub-goal before an episode is given up (default 3)")
    c.add_argument("--env-kwargs", default=None, metavar="JSON",
                   help="further environment arguments (JSON values)")
    c.add_argument("--description", default=None, metavar="TEXT")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.add_argument("--batch", type=int_option, default=BATCH_EPISODES, metavar="B",
                   help=f"episodes written per progress file (default {BATCH_EPISODES})")
    c.add_argument("--resume", action="store_true",
                   help="continue the unfinished run of this id from its last complete batch")
    c.add_argument("--overwrite", action="store_true",
                   help="replace an existing dataset (or unfinished run) of this id")
    c.set_defaults(func=_cmd_create)
