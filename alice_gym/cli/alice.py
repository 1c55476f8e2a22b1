"""``alice-gym alice``: run the ALICE loop and plot library growth curves.

::

    alice-gym alice run SCENARIO --platform robots|manipulator --generator NAME [--metrics SPEC]
                    --exposures N [--seed S] [--no-history] [--random-starts]
                    [--threshold T] [--granularity G] [--max-steps L]
                    [--control C] [--variant V] [--env-kwargs JSON] [--key-mode scene|object]
                    [--warm-radius R] [--library FILE] --out DIR
    alice-gym alice stream --scenarios 'move-one:seed=1..10,rotate-all:seed=1..10' [--shuffle SEED]
                    --platform P [--control commands] --generator NAME --exposures E
                    [--fresh-library] [--no-history] [--compare] [--key-mode object|scene]
                    [--max-entries M] ... --out DIR
    alice-gym alice plot DIR [DIR ...] [--out PNG]

``--metrics`` defaults to each scenario's intended spec; ``--env-kwargs`` reaches
the environment (e.g. ``'{"match_orientation": true}'`` on the robots).

``run`` writes ``record.csv`` (one row per exposure), ``library.json`` and
``config.json`` into ``DIR`` (``--library FILE`` starts from a library saved
by an earlier run, for example on another demonstration); ``stream`` carries one
library over a stream of demonstrations (:mod:`alice_gym.alice.stream`) and writes
``stream.csv`` (one row per demonstration and condition), ``growth.png``, the
library (``library.json``; ``library-CONDITION.json`` with ``--compare``) and
``config.json``; ``plot`` draws library size and mean metric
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
import shutil
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from alice_gym.alice import generators
from alice_gym.alice.checkpoint import RunCheckpoint, StreamCheckpoint
from alice_gym.alice.library import CorrespondenceLibrary
from alice_gym.alice.loop import LoopConfig, check_run, run
from alice_gym.alice.objects import KEY_MODES
from alice_gym.alice.plots import load_run, plot_growth
from alice_gym.alice.stream import (
    CONDITIONS,
    StreamConfig,
    parse_scenarios,
    plot_stream,
    run_stream,
    shuffled,
)
from alice_gym.bodies.registration import PLATFORM_ENV_IDS
from alice_gym.bodies.variants import VARIANTS
from alice_gym.cli.common import check_path_argument, resolve_source
from alice_gym.core.errors import ConfigurationError, InputError
from alice_gym.core.io import (
    atomic_write_text,
    check_out,
    load_json_file,
    parse_json_object,
)
from alice_gym.core.numeric import float_option, int_option
from alice_gym.core.outputs import OutputFolder, interruptible
from alice_gym.core.subgoals import GRANULARITIES
from alice_gym.core.viz import figure_suffixes
from alice_gym.suite.imitate import check_env_kwargs, make_env

__all__ = ["register", "STREAM_WARM_RADIUS"]

#: The default ``--threshold`` of a new library.
DEFAULT_THRESHOLD = 0.02
#: ``alice stream``'s default ``--warm-radius`` (key distance: 10 cm of displacement).
STREAM_WARM_RADIUS = 0.1


def _check_run_values(args: argparse.Namespace) -> None:
    """The numeric options of ``alice run``, before any work (one line each, exit 2)."""
    if args.exposures < 1:
        raise ConfigurationError(f"must be >= 1, got {args.exposures}", argument="--exposures")
    if args.seed < 0:
        raise ConfigurationError(f"must be >= 0, got {args.seed}", argument="--seed")
    if getattr(args, "checkpoint_every", 1) < 1:
        raise ConfigurationError(f"must be >= 1, got {args.checkpoint_every}",
                                 argument="--checkpoint-every")
    if args.max_steps is not None and args.max_steps < 1:
        raise ConfigurationError(f"must be >= 1, got {args.max_steps}", argument="--max-steps")
    if args.threshold is not None and not (math.isfinite(args.threshold) and args.threshold >= 0):
        raise ConfigurationError(
            f"must be finite and >= 0 (0: a perfect match only), got {args.threshold!r}",
            argument="--threshold",
        )
    if args.warm_radius is not None and not (math.isfinite(args.warm_radius)
                                             and args.warm_radius >= 0):
        raise ConfigurationError(f"must be finite and >= 0, got {args.warm_radius!r}",
                                 argument="--warm-radius")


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


def _mechanism(args: argparse.Namespace, gen_kwargs: dict[str, Any]) -> Any:
    """The generating mechanism of ``--generator`` (validated before any work)."""
    try:
        return generators.from_spec(args.generator, **gen_kwargs)
    except ConfigurationError as exc:
        if exc.argument != "path" or exc.path is not None:
            raise
        # PATH came from --generator NAME:PATH or from --generator-kwargs '{"path": ...}'
        where = "--generator" if ":" in args.generator else "--generator-kwargs"
        raise ConfigurationError(exc.reason, argument=where) from exc


#: Environment arguments that options of ``alice run`` / ``alice stream`` set.
_ENV_OWNERS = {"control": "--control", "variant": "--variant", "metrics": "--metrics",
               "granularity": "--granularity", "scenario": "SCENARIO / --scenarios"}


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The environment's arguments: ``--env-kwargs`` plus the options that set one."""
    kwargs = check_env_kwargs(parse_json_object(args.env_kwargs, "--env-kwargs"),
                              argument="--env-kwargs", owners=_ENV_OWNERS)  # fmt: skip
    for key in ("control", "variant", "metrics", "granularity"):
        value = getattr(args, key, None)
        if value is not None:
            kwargs[key] = value
    return kwargs


def _make(platform: str, scenario: str, env_kwargs: dict[str, Any], mechanism: Any) -> Any:
    """The environment of one demonstration, checked against a learned mechanism's spaces."""
    env = make_env(platform, scenario=scenario, **env_kwargs)
    check = getattr(mechanism, "check", None)  # a learned mechanism: its spaces fit this env?
    if check is not None:
        try:
            check(env)
        except ConfigurationError as exc:
            env.close()
            raise ConfigurationError(exc.reason, argument="--generator") from exc
    return env


def _loop_config(args: argparse.Namespace, library: CorrespondenceLibrary | None = None
                 ) -> LoopConfig:  # fmt: skip
    """The loop's settings from the options ``alice run`` and ``alice stream`` share."""
    return LoopConfig(exposures=args.exposures, history=not args.no_history, seed=args.seed,
                      random_starts=args.random_starts,
                      threshold=DEFAULT_THRESHOLD if args.threshold is None else args.threshold,
                      max_steps_per_subgoal=args.max_steps, progress=not args.quiet,
                      library=library, key_mode=args.key_mode,
                      warm_radius=args.warm_radius, adapt=args.adapt)  # fmt: skip


#: Options that do not change what a run computes: a resumed run may give them anew.
_VOLATILE = ("quiet", "resume", "overwrite", "checkpoint_every", "exposures", "func",
             "alice_command", "command")


def _arguments(args: argparse.Namespace) -> dict[str, Any]:
    """The options that define a run (what ``--resume`` must find unchanged; a run may be
    continued to more ``--exposures``, a stream may not)."""
    volatile = (_VOLATILE if args.alice_command == "run"
                else tuple(v for v in _VOLATILE if v != "exposures"))
    return {k: v for k, v in sorted(vars(args).items()) if k not in volatile}


def _check_resumed(folder: Path, args: argparse.Namespace) -> dict[str, Any]:
    """The saved ``config.json`` of the run being resumed, checked against ``args``."""
    saved = load_json_file(folder / "config.json", error=InputError, max_bytes=16 << 20,
                           what="run config.json")
    before = saved.get("arguments") if isinstance(saved, dict) else None
    if not isinstance(before, dict):
        raise ConfigurationError(f"{folder} holds no resumable run (its config.json has no "
                                 "'arguments'); pass --overwrite to replace it",
                                 argument="--resume")  # fmt: skip
    now = json.loads(json.dumps(_arguments(args)))
    diff = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
    if diff:
        shown = "; ".join(f"{k}: {before.get(k)!r:.40} there, {now.get(k)!r:.40} here"
                          for k in diff)  # fmt: skip
        raise ConfigurationError(f"the run in {folder} was started with other options "
                                 f"({shown}); give the same ones", argument="--resume")
    return saved


def _write_config(path: Path, config: dict[str, Any]) -> None:
    atomic_write_text(path, json.dumps(config, indent=1, sort_keys=True) + "\n")


def _cmd_run(args: argparse.Namespace) -> int:
    _check_run_values(args)
    resolve_source(args.scenario, argument="SCENARIO")  # validates the scenario or file early
    inputs = [p for p in (args.library, args.scenario) if p is not None and Path(p).exists()]
    folder = OutputFolder(args.out, overwrite=args.overwrite, resume=args.resume,
                          inputs=inputs, marker="config.json")  # (checks --out before any work)
    gen_kwargs = _generator_kwargs(args)
    mechanism = _mechanism(args, gen_kwargs)
    library = None
    if args.library is not None:
        check_path_argument(args.library, "--library", "a library.json or .npz file")
        library = CorrespondenceLibrary.load(args.library)
        if args.threshold is not None:  # the user's threshold, not the saved one
            library.threshold = args.threshold
    env = _make(args.platform, args.scenario, _env_kwargs(args), mechanism)
    hint = f"progress is kept in {folder.path}; the same command with --resume continues it"
    try:
        check_run(env, mechanism, config=_loop_config(args, library))  # before --out is touched
        with folder, interruptible(hint):
            return _run_into(folder, args, env, mechanism, library, gen_kwargs)
    finally:
        env.close()


def _run_into(folder: OutputFolder, args: argparse.Namespace, env: Any, mechanism: Any,
              library: CorrespondenceLibrary | None, gen_kwargs: dict[str, Any]) -> int:
    """``alice run`` inside its locked output folder: progress after every exposure, the
    three files at the end."""
    out = folder.path
    saved = _check_resumed(out, args) if folder.resuming else {}
    if saved.get("status") == "complete" and not (out / "checkpoint").exists():
        done = int(saved.get("exposures", 0))
        if args.exposures > done:
            raise ConfigurationError(f"the run in {out} is complete with {done} exposures; to "
                                     "expose further, start a new run with --library "
                                     f"{out / 'library.json'}", argument="--resume")  # fmt: skip
        print(f"the run in {out} is complete; nothing to resume")
        return 0
    if not folder.resuming:
        _write_config(out / "config.json", {"arguments": _arguments(args), "status": "running"})
    elif (out / "record.csv").exists():
        with (out / "record.csv").open(encoding="utf-8") as rows:
            done = sum(1 for _ in rows) - 1
        if args.exposures < done:
            raise ConfigurationError(f"is {args.exposures}, below the {done} exposures the run "
                                     f"in {out} has done; give at least {done}",
                                     argument="--exposures")  # fmt: skip
    checkpoint = RunCheckpoint(out / "checkpoint", args.checkpoint_every,
                               on_save=lambda rec: rec.to_csv(out / "record.csv"))
    record = run(env, mechanism, config=_loop_config(args, library), checkpoint=checkpoint)
    config = {**record.config, "generator_kwargs": gen_kwargs, "variant": env.variant,
              "arguments": _arguments(args), "status": "complete"}
    inferred = getattr(env.unwrapped, "inferred_metrics", None)
    if inferred is not None:  # --metrics infer: config["metrics"] is the inferred spec
        config["metrics_inferred"] = {"spec": inferred.spec, "ambiguous": inferred.ambiguous,
                                      "n_demonstrations": inferred.n_demonstrations}
    assert record.library is not None
    record.to_csv(out / "record.csv")
    record.library.save(out / "library.json")
    _write_config(out / "config.json", config)
    shutil.rmtree(checkpoint.folder, ignore_errors=True)
    last = record.rows[-1]
    print(f"{args.generator}: {len(record)} exposures, {last['library_size']} entries, "
          f"mean metric {last['mean_metric']:.4g}, {last['subgoals_achieved']} sub-goals "
          f"achieved in the last; wrote {out}")  # fmt: skip
    return 0


def _conditions(args: argparse.Namespace) -> tuple[str, ...]:
    """The stream's conditions: all four with ``--compare``, else the one the flags name."""
    if args.compare:
        if args.fresh_library or args.no_history:
            raise ConfigurationError("runs every condition; drop --fresh-library and "
                                     "--no-history", argument="--compare")  # fmt: skip
        return CONDITIONS
    name = ("fresh" if args.fresh_library else "carried") + ("-no-history" if args.no_history
                                                             else "")  # fmt: skip
    return (name,)


def _cmd_stream(args: argparse.Namespace) -> int:
    if args.warm_radius is None:
        args.warm_radius = STREAM_WARM_RADIUS
    _check_run_values(args)
    if args.max_entries is not None and args.max_entries < 1:
        raise ConfigurationError(f"must be >= 1, got {args.max_entries}", argument="--max-entries")
    folder = OutputFolder(args.out, overwrite=args.overwrite, resume=args.resume,
                          marker="config.json")  # (checks --out before any work)
    _conditions(args)
    specs = shuffled(parse_scenarios(args.scenarios), args.shuffle)
    gen_kwargs = _generator_kwargs(args)
    mechanism = _mechanism(args, gen_kwargs)
    env_kwargs = _env_kwargs(args)
    first = _make(args.platform, specs[0], env_kwargs, mechanism)  # bad settings fail first
    try:
        check_run(first, mechanism, config=_loop_config(args))
    finally:
        first.close()
    hint = f"progress is kept in {folder.path}; the same command with --resume continues it"
    with folder, interruptible(hint):
        return _stream_into(folder, args, specs, mechanism, env_kwargs, gen_kwargs)


def _stream_into(folder: OutputFolder, args: argparse.Namespace, specs: list[str],
                 mechanism: Any, env_kwargs: dict[str, Any], gen_kwargs: dict[str, Any]) -> int:
    """``alice stream`` inside its locked output folder: ``stream.csv`` after every
    demonstration, every file at the end."""
    out = folder.path
    if folder.resuming and _check_resumed(out, args).get("status") == "complete":
        print(f"the stream in {out} is complete; nothing to resume")
        return 0
    if not folder.resuming:
        _write_config(out / "config.json", {"arguments": _arguments(args), "status": "running"})
    conditions = _conditions(args)
    config = StreamConfig(_loop_config(args), conditions, max_entries=args.max_entries)
    checkpoint = StreamCheckpoint(out / "checkpoint",
                                  on_save=lambda rec: rec.to_csv(out / "stream.csv"))
    bar = None if args.quiet else tqdm(total=len(specs) * len(conditions), unit="demo",
                                       desc=f"stream {args.generator}")  # fmt: skip

    def progress(row: dict[str, Any]) -> None:
        if bar is not None:
            bar.set_postfix(condition=row["condition"], library=row["library_size"])
            bar.update(1)

    try:
        record = run_stream(specs, lambda spec: make_env(args.platform, scenario=spec,
                                                         **env_kwargs),
                            mechanism, config, progress=progress,
                            checkpoint=checkpoint)  # fmt: skip
    finally:
        if bar is not None:
            bar.close()
    _write_stream(out, args, record, conditions, {"generator_kwargs": gen_kwargs,
                                                  "env_kwargs": env_kwargs})
    shutil.rmtree(checkpoint.folder, ignore_errors=True)
    _print_stream(record, conditions, out)
    return 0


def _write_stream(out: Path, args: argparse.Namespace, record: Any, conditions: tuple[str, ...],
                  extra: dict[str, Any]) -> None:
    """A finished stream's files: ``stream.csv``, the libraries, ``growth.png`` and, last,
    ``config.json`` saying it is complete (each written atomically)."""
    record.to_csv(out / "stream.csv")
    for condition, library in record.libraries.items():
        name = "library.json" if len(conditions) == 1 else f"library-{condition}.json"
        library.save(out / name)
    plot_stream(record.rows, out / "growth.png",
                f"{args.platform}, {args.generator}, {len(record.config['scenarios'])} "
                "demonstrations")
    meta = {**record.config, **extra, "platform": args.platform, "generator": args.generator,
            "shuffle": args.shuffle, "arguments": _arguments(args), "status": "complete",
            "loop": {k: v for k, v in vars(args).items()
                     if k in ("exposures", "seed", "threshold", "key_mode", "warm_radius",
                              "max_steps", "random_starts", "adapt")}}  # fmt: skip
    meta.pop("wall_time", None)
    _write_config(out / "config.json", meta)


def _print_stream(record: Any, conditions: tuple[str, ...], out: Path) -> None:
    """One line per condition: its last five demonstrations' share served and search cost."""
    for condition in conditions:
        rows = [r for r in record.rows if r["condition"] == condition]
        tail = rows[-min(5, len(rows)):]
        need = sum(r["needing_first"] for r in tail)
        share = sum(r["served_first"] for r in tail) / need if need else float("nan")
        print(f"{condition}: {len(rows)} demonstrations, {rows[-1]['library_size']} entries, "
              f"last {len(tail)}: {share:.0%} served on the first exposure, "
              f"{sum(r['search_sim_steps'] for r in tail)} search sim steps")
    print(f"wrote {out}")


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


def _loop_options(r: argparse.ArgumentParser) -> None:
    """The options ``alice run`` and ``alice stream`` share."""
    r.add_argument("--platform", choices=tuple(PLATFORM_ENV_IDS), required=True)
    r.add_argument("--generator", required=True, metavar="NAME",
                   help="generating mechanism: analytic, random, random_search, sb3:MODEL.zip, "
                   "or any registered NAME[:PATH]")
    r.add_argument("--generator-kwargs", default=None, metavar="JSON",
                   help='arguments of the mechanism, e.g. \'{"path": "model.zip"}\'')
    r.add_argument("--metrics", default=None, metavar="SPEC",
                   help="metric spec (default: the scenario's intended spec)")
    r.add_argument("--env-kwargs", default=None, metavar="JSON",
                   help='more arguments of the environment, e.g. \'{"match_orientation": true}\'')
    r.add_argument("--exposures", type=int_option, required=True, metavar="N")
    r.add_argument("--seed", type=int_option, default=0, metavar="S")
    r.add_argument("--no-history", action="store_true", help="switch the history mechanism off")
    r.add_argument("--random-starts", action="store_true",
                   help="a new random imitator start each exposure")
    r.add_argument("--threshold", type=float_option(), default=None, metavar="T",
                   help=f"similarity threshold of the library (key distance, default "
                        f"{DEFAULT_THRESHOLD}; with --library it replaces the library's)")
    r.add_argument("--warm-radius", type=float_option(), default=None, metavar="R",
                   help="on a miss, warm the mechanism with the nearest entry within this key "
                        "distance (default: none for alice run, 0.1 for alice stream)")
    r.add_argument("--granularity", choices=GRANULARITIES, default=None)
    r.add_argument("--max-steps", type=int_option, default=None, metavar="L",
                   help="longest action sequence per sub-goal (default: the environment's "
                        "default_sequence_length for its platform and control level)")
    r.add_argument("--variant", choices=VARIANTS, default=None,
                   help="the environment's test variant (alice_gym.bodies.variants; default: "
                        "Demo); with --random-starts the loop still draws every start")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--out", required=True, metavar="DIR")
    r.add_argument("--overwrite", action="store_true",
                   help="replace a non-empty --out whole (no stale files left)")
    r.add_argument("--resume", action="store_true",
                   help="continue the interrupted run in --out from its last saved unit")


def _register_stream(alice: Any) -> None:
    """``alice stream``: one library over a stream of demonstrations."""
    r = alice.add_parser("stream", help="carry one library over a stream of demonstrations, "
                         "write stream.csv and growth.png")  # fmt: skip
    r.add_argument("--scenarios", required=True, metavar="SPECS",
                   help="comma-separated scenario specs, a..b ranges expanded, e.g. "
                        "'move-one:seed=1..10,rotate-all:seed=1..10'")
    r.add_argument("--shuffle", type=int_option, default=None, metavar="SEED",
                   help="shuffle the stream with this seed (default: the given order)")
    _loop_options(r)
    r.add_argument("--control", default="commands", metavar="C",
                   help="the environment's control level (default: commands)")
    r.add_argument("--key-mode", choices=KEY_MODES, default="object",
                   help="key each object apart (object, the default here) or the whole scene")
    r.add_argument("--adapt", action=argparse.BooleanOptionalAction, default=True,
                   help="try a part adapted from the neighbours within --warm-radius (verified "
                        "by a rollout) before asking the mechanism (default: on)")
    r.add_argument("--fresh-library", action="store_true",
                   help="the control: an empty library (and history) for every demonstration")
    r.add_argument("--compare", action="store_true",
                   help="run all four conditions: carried and fresh, with and without history")
    r.add_argument("--max-entries", type=int_option, default=None, metavar="M",
                   help="cap the carried library: the least useful entries go")
    r.set_defaults(func=_cmd_stream)


def register(sub: Any) -> None:
    """Add the ``alice`` sub-command (``run``, ``stream``, ``plot``) to the ``alice-gym`` parser."""
    p = sub.add_parser("alice", help="the ALICE loop: library growth over repeated exposures")
    alice = p.add_subparsers(dest="alice_command", required=True, metavar="ACTION")

    r = alice.add_parser("run", help="run repeated exposures, write record.csv and library.json")
    r.add_argument("scenario", metavar="SCENARIO", help="bundled scenario or demonstration file")
    _loop_options(r)
    r.add_argument("--control", default=None, metavar="C",
                   help="the environment's control level: commands (the body's own commands) "
                        "or a low-level mode (default: the environment's)")
    r.add_argument("--key-mode", choices=KEY_MODES, default="scene",
                   help="key the whole scene (scene, the report's, the default) or each object "
                        "apart (object; needs --control commands)")
    r.add_argument("--adapt", action="store_true",
                   help="key mode object: try a part adapted from the neighbours within "
                        "--warm-radius (verified by a rollout) before asking the mechanism")
    r.add_argument("--checkpoint-every", type=int_option, default=1, metavar="K",
                   help="save the library and history every K exposures (record.csv follows; "
                        "default 1)")
    r.add_argument("--library", default=None, metavar="FILE",
                   help="start from a library saved by an earlier run (its hits count from "
                        "the first exposure)")
    r.set_defaults(func=_cmd_run)
    _register_stream(alice)

    q = alice.add_parser("plot", help="library growth curves of one or more run folders")
    q.add_argument("dirs", nargs="+", metavar="DIR")
    q.add_argument("--out", default=None, metavar="PNG",
                   help="figure file, any suffix matplotlib writes (.png, .pdf, .svg, ...; "
                        "default: DIR/growth.png of the first DIR)")
    q.set_defaults(func=_cmd_plot)
