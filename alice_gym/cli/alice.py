"""``alice-gym alice``: run the ALICE loop and plot library growth curves.

::

    alice-gym alice run SCENARIO --platform robots|manipulator --generator NAME --metrics SPEC
                    --exposures N [--seed S] [--no-history] [--random-starts]
                    [--threshold T] [--granularity G] [--max-steps L]
                    [--control C] [--variant V] [--library FILE] --out DIR
    alice-gym alice plot DIR [DIR ...] [--out PNG]

``run`` writes ``record.csv`` (one row per exposure), ``library.json`` and
``config.json`` into ``DIR`` (``--library FILE`` starts from a library saved
by an earlier run, for example on another demonstration); ``plot`` draws library size and mean metric
against exposures for several run folders side by side, with the mean and the
spread over seeds for folders whose configurations differ only in the seed.

Every ``--out`` and numeric option is checked before the run starts (a run
may take hours); ``run`` writes its three files together or not at all, and a
``path`` in ``--generator-kwargs`` next to ``--generator NAME:PATH`` is an
error rather than a silent choice between the two.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from alice_gym.alice import generators
from alice_gym.alice.library import CorrespondenceLibrary
from alice_gym.alice.loop import run
from alice_gym.alice.plots import load_run, plot_growth
from alice_gym.bodies.registration import PLATFORM_ENV_IDS
from alice_gym.bodies.variants import VARIANTS
from alice_gym.cli.common import check_path_argument, resolve_source
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.io import atomic_write_text, check_out, parse_json_object, staged_output_dir
from alice_gym.core.numeric import float_option, int_option
from alice_gym.core.subgoals import GRANULARITIES
from alice_gym.core.viz import figure_suffixes
from alice_gym.suite.imitate import make_env

__all__ = ["register"]


def _check_run_values(args: argparse.Namespace) -> None:
    """The numeric options of ``alice run``, before any work (one line each, exit 2)."""
    if args.exposures < 1:
        raise ConfigurationError(f"must be >= 1, got {args.exposures}", argument="--exposures")
    if args.seed < 0:
        raise ConfigurationError(f"must be >= 0, got {args.seed}", argument="--seed")
    if args.max_steps is not None and args.max_steps < 1:
        raise ConfigurationError(f"must be >= 1, got {args.max_steps}", argument="--max-steps")
    if not (math.isfinite(args.threshold) and args.threshold >= 0):
        raise ConfigurationError(
            f"must be finite and >= 0 (0: a perfect match only), got {args.threshold!r}",
            argument="--threshold",
        )


def _generator_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """``--generator-kwargs`` as a dict; a ``path`` there conflicts with ``--generator NAME:PATH``."""
    gen_kwargs = parse_json_object(args.generator_kwargs, "--generator-kwargs")
    name, sep, path = args.generator.partition(":")
    if sep:
        check_path_argument(path, "--generator", f"a file after '{name}:'")
    if sep and "path" in gen_kwargs:
        raise ConfigurationError(
            f"key 'path' is set by --generator {args.generator!r}; give it in one place",
            argument="--generator-kwargs",
        )
    return gen_kwargs


def _cmd_run(args: argparse.Namespace) -> int:
    out = check_out(args.out, kind="dir")  # before any work: a run may take hours
    _check_run_values(args)
    resolve_source(args.scenario, argument="SCENARIO")  # validates the scenario or file early
    gen_kwargs = _generator_kwargs(args)
    try:
        mechanism = generators.from_spec(args.generator, **gen_kwargs)  # validates it early
    except ConfigurationError as exc:
        if exc.argument != "path" or exc.path is not None:
            raise
        # PATH came from --generator NAME:PATH or from --generator-kwargs '{"path": ...}'
        where = "--generator" if ":" in args.generator else "--generator-kwargs"
        raise ConfigurationError(exc.reason, argument=where) from exc
    library = None
    if args.library is not None:
        check_path_argument(args.library, "--library", "a library.json or .npz file")
        library = CorrespondenceLibrary.load(args.library)
    env_kwargs: dict[str, Any] = {"control": args.control} if args.control else {}
    if args.variant is not None:
        env_kwargs["variant"] = args.variant
    env = make_env(args.platform, scenario=args.scenario, metrics=args.metrics,
                   granularity=args.granularity, **env_kwargs)  # fmt: skip
    check = getattr(mechanism, "check", None)  # a learned mechanism: its spaces fit this env?
    if check is not None:
        try:
            check(env)
        except ConfigurationError as exc:
            env.close()
            raise ConfigurationError(exc.reason, argument="--generator") from exc
    try:
        record = run(env, mechanism, exposures=args.exposures, history=not args.no_history,
                     seed=args.seed, random_starts=args.random_starts, threshold=args.threshold,
                     max_steps_per_subgoal=args.max_steps, progress=not args.quiet,
                     library=library)  # fmt: skip
    finally:
        env.close()
    config = dict(record.config)
    config["generator_kwargs"] = gen_kwargs
    config["variant"] = env.variant
    inferred = getattr(env.unwrapped, "inferred_metrics", None)
    if inferred is not None:  # --metrics infer: config["metrics"] is the inferred spec
        config["metrics_inferred"] = {"spec": inferred.spec, "ambiguous": inferred.ambiguous,
                                      "n_demonstrations": inferred.n_demonstrations}
    assert record.library is not None
    with staged_output_dir(out) as scratch:  # all three files or none
        record.to_csv(scratch / "record.csv")
        record.library.save(scratch / "library.json")
        atomic_write_text(scratch / "config.json",
                          json.dumps(config, indent=1, sort_keys=True) + "\n")
    last = record.rows[-1]
    print(f"{args.generator}: {len(record)} exposures, {last['library_size']} entries, "
          f"mean metric {last['mean_metric']:.4g}, {last['subgoals_achieved']} sub-goals "
          f"achieved in the last; wrote {out}")  # fmt: skip
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    for d in args.dirs:
        check_path_argument(d, "DIR", "a run folder of 'alice-gym alice run'")
    if args.out is not None:  # before reading the runs
        check_out(args.out, kind="file", suffixes=figure_suffixes())
    runs = [load_run(d) for d in args.dirs]
    out = Path(args.out) if args.out is not None else Path(args.dirs[0]) / "growth.png"
    check_out(str(out), kind="file", suffixes=figure_suffixes())
    groups = plot_growth(runs, out)
    print(f"wrote {out}: {len(runs)} runs in {len(groups)} groups")
    return 0


def register(sub: Any) -> None:
    """Add the ``alice`` sub-command (``run``, ``plot``) to the ``alice-gym`` parser."""
    p = sub.add_parser("alice", help="the ALICE loop: library growth over repeated exposures")
    alice = p.add_subparsers(dest="alice_command", required=True, metavar="ACTION")

    r = alice.add_parser("run", help="run repeated exposures, write record.csv and library.json")
    r.add_argument("scenario", metavar="SCENARIO", help="bundled scenario or demonstration file")
    r.add_argument("--platform", choices=tuple(PLATFORM_ENV_IDS), required=True)
    r.add_argument("--generator", required=True, metavar="NAME",
                   help="generating mechanism: analytic, random, random_search, sb3:MODEL.zip, "
                   "or any registered NAME[:PATH]")
    r.add_argument("--generator-kwargs", default=None, metavar="JSON",
                   help='arguments of the mechanism, e.g. \'{"path": "model.zip"}\'')
    r.add_argument("--metrics", required=True, metavar="SPEC")
    r.add_argument("--exposures", type=int_option, required=True, metavar="N")
    r.add_argument("--seed", type=int_option, default=0, metavar="S")
    r.add_argument("--no-history", action="store_true", help="switch the history mechanism off")
    r.add_argument("--random-starts", action="store_true",
                   help="a new random imitator start each exposure")
    r.add_argument("--threshold", type=float_option(), default=0.02, metavar="T",
                   help="similarity threshold of the library (key distance, default 0.02)")
    r.add_argument("--granularity", choices=GRANULARITIES, default=None)
    r.add_argument("--max-steps", type=int_option, default=None, metavar="L",
                   help="longest action sequence per sub-goal (default: the environment's "
                        "default_sequence_length for its platform and control level)")
    r.add_argument("--control", default=None, metavar="C",
                   help="the environment's control level: commands (the body's own commands) "
                        "or a low-level mode (default: the environment's)")
    r.add_argument("--variant", choices=VARIANTS, default=None,
                   help="the environment's test variant (alice_gym.bodies.variants; default: "
                        "Demo); with --random-starts the loop still draws every start")
    r.add_argument("--library", default=None, metavar="FILE",
                   help="start from a library saved by an earlier run (its hits count from "
                        "the first exposure)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--out", required=True, metavar="DIR")
    r.set_defaults(func=_cmd_run)

    q = alice.add_parser("plot", help="library growth curves of one or more run folders")
    q.add_argument("dirs", nargs="+", metavar="DIR")
    q.add_argument("--out", default=None, metavar="PNG",
                   help="figure file, any suffix matplotlib writes (.png, .pdf, .svg, ...; "
                        "default: DIR/growth.png of the first DIR)")
    q.set_defaults(func=_cmd_plot)
