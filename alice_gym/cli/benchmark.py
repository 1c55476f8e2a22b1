"""``alice-gym benchmark``: the leaderboard over a named grid of the suite.

::

    alice-gym benchmark --grid suite-v1 --mechanisms analytic,random,random_search,sb3 \\
        [--episodes N] [--workers W] --out DIR [--families line-up,sort] [--bodies robots] \\
        [--variants Demo,TestStart] [--controls commands] [--backend local|serial|ray] \\
        [--address ADDR] [--list] [--quiet] [--markdown FILE]

Runs :func:`alice_gym.suite.leaderboard.run_leaderboard` (see its module for the
grid, the seeds, the columns and the tables) and prints where the files are.
``--list`` prints the selected cells with their seeds and episodes and exits.
``--markdown FILE`` also writes the tables under a header with the command that
reproduces them and the date (``agents/BENCHMARK.md`` is one), and the passes
that ran in the folder.  ``--tables-only`` runs nothing and rebuilds the files
from the jobs written so far (a partial board: ``-`` marks what is not run).

Each job is written to ``DIR/cells/`` as it finishes.  A non-empty ``--out`` is
refused unless ``--resume`` (continue the run: the jobs written are kept; it
may add mechanisms or change the filters, while another grid or episode count
is an error) or ``--overwrite`` (replace the folder whole).  A second run into
the same folder at once is refused (a lock).  SIGINT or SIGTERM keeps the
jobs written and prints the command that resumes.  Bad input prints one line
``alice-gym: error: ...`` and exits with status 2 before any work.
"""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path
from typing import Any

from alice_gym.core.errors import ConfigurationError, InputError
from alice_gym.core.io import atomic_write_text, check_out
from alice_gym.core.numeric import int_option
from alice_gym.core.outputs import OutputFolder, check_output_not_input, interruptible
from alice_gym.suite.leaderboard import (
    BACKENDS,
    GRIDS,
    LeaderboardOptions,
    check_builds,
    model_inputs,
    plan_jobs,
    rebuild_tables,
    run_leaderboard,
    select_cells,
)

__all__ = ["register"]

#: API argument names -> this command's options, for error messages
_OPTIONS = {"grid": "--grid", "mechanisms": "--mechanisms", "episodes": "--episodes",
            "families": "--families", "bodies": "--bodies", "variants": "--variants",
            "controls": "--controls", "backend": "--backend", "workers": "--workers",
            "address": "--address", "out": "--out"}


def _names(text: str | None, option: str) -> tuple[str, ...]:
    """A comma-separated list option (None: empty); an empty item is an error."""
    if text is None:
        return ()
    items = tuple(item.strip() for item in text.split(","))
    if not all(items):
        raise ConfigurationError(f"has an empty item in {text!r}", argument=option)
    return items


def _options(args: argparse.Namespace) -> LeaderboardOptions:
    return LeaderboardOptions(
        grid=args.grid, mechanisms=_names(args.mechanisms, "--mechanisms"),
        episodes=args.episodes, families=_names(args.families, "--families"),
        bodies=_names(args.bodies, "--bodies"), variants=_names(args.variants, "--variants"),
        controls=_names(args.controls, "--controls"))


def _list(options: LeaderboardOptions) -> int:
    cells = select_cells(options)
    print("family\tbody\tenv_id\tvariant\tcontrol\tmetrics\tseed\tepisodes")
    for c in cells:
        print(f"{c.family}\t{c.body}\t{c.env_id}\t{c.variant}\t{c.control}\t{c.metrics}\t"
              f"{c.seed}\t{c.episodes}")
    print(f"# {len(cells)} cells of {options.grid}, {sum(c.episodes for c in cells)} episodes "
          "per mechanism")
    return 0


def command_line(args: argparse.Namespace) -> str:
    """The ``alice-gym benchmark`` command that reproduces ``args``' tables (canonical order)."""
    parts = ["alice-gym benchmark", f"--grid {args.grid}", f"--mechanisms {args.mechanisms}"]
    for flag in ("episodes", "families", "bodies", "variants", "controls"):
        value = getattr(args, flag)
        if value is not None:
            parts.append(f"--{flag} {value}")
    if args.tables_only:
        parts.append("--tables-only")
    if args.backend != "local":
        parts.append(f"--backend {args.backend}")
    if args.workers is not None:
        parts.append(f"--workers {args.workers}")
    parts.append(f"--out {args.out}")
    return " ".join(parts)


def write_markdown(path: Path, args: argparse.Namespace, out: Path) -> None:
    """``--markdown``: the tables of ``out/leaderboard.md`` under a header naming the command,
    and the passes that ran in ``out`` (``run.json``) where there were several."""
    tables = (out / "leaderboard.md").read_text(encoding="utf-8")
    body = tables.split("\n", 1)[1] if tables.startswith("# ") else tables
    passes = json.loads((out / "run.json").read_text(encoding="utf-8")).get("passes", [])
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")
    header = [f"# Leaderboard of the alice-gym suite ({args.grid})", "", "Written by", "",
              "```", command_line(args), "```", ""]
    if [p for p in passes if p != command_line(args)]:
        header += ["from the job files of these passes over the folder, in order:", "", "```",
                   *passes, "```", ""]
    header += [f"on {when}; `docs/leaderboard.md` says how to read the tables.", ""]
    atomic_write_text(path, "\n".join(header) + body)


def _folder(args: argparse.Namespace, options: LeaderboardOptions) -> OutputFolder:
    """``--out`` as an :class:`OutputFolder` (``--tables-only`` continues the folder's run)."""
    inputs = model_inputs(options.mechanisms)
    if args.markdown is not None:
        check_out(args.markdown, kind="file", argument="--markdown")
        check_output_not_input(args.markdown, inputs, argument="--markdown")
    if args.tables_only:
        if args.overwrite:
            raise ConfigurationError("does not go with --tables-only (it would delete the jobs "
                                     "the tables are built from)", argument="--overwrite")
        return OutputFolder(args.out, resume=True, inputs=inputs, marker="run.json")
    return OutputFolder(args.out, overwrite=args.overwrite, resume=args.resume, inputs=inputs,
                        marker="run.json")


def _run(args: argparse.Namespace, options: LeaderboardOptions, folder: OutputFolder
         ) -> list[dict[str, Any]]:
    """Run (or rebuild) the board into the held ``folder``, then write ``--markdown``."""
    if args.tables_only:
        rows = rebuild_tables(options, folder)
    else:
        workers = 1 if args.workers is None else args.workers
        rows = run_leaderboard(options, folder, backend=args.backend, workers=workers,
                               address=args.address, progress=not args.quiet,
                               command=command_line(args))
    if args.markdown is not None:
        write_markdown(Path(args.markdown), args, folder.path)
    return rows


def _cmd_benchmark(args: argparse.Namespace) -> int:
    try:
        options = _options(args)
        if args.workers is not None and args.backend == "serial":
            raise ConfigurationError("does not go with --backend serial", argument="--workers")
        if args.address is not None and args.backend != "ray":
            raise ConfigurationError("needs --backend ray", argument="--address")
        plan_jobs(options)  # every option checked before the run folder is touched
        if args.list:
            return _list(options)
        if args.out is None:
            raise ConfigurationError("is required (unless --list)", argument="--out")
        folder = _folder(args, options)
        check_builds(options.mechanisms)
        with folder, interruptible(f"the jobs finished are kept in {args.out}; resume with: "
                                   f"{command_line(args)} --resume"):
            rows = _run(args, options, folder)
    except InputError as exc:
        if exc.path is None and exc.argument in _OPTIONS:
            raise ConfigurationError(exc.reason, argument=_OPTIONS[exc.argument]) from exc
        raise
    na = sum(r["status"] == "n/a" for r in rows)
    print(f"wrote {args.out}: results.csv, results.json, leaderboard.md, leaderboard.png "
          f"({len(rows)} rows, {na} n/a)")
    return 0


def register(sub: Any) -> None:
    """Add the ``benchmark`` sub-command to the ``alice-gym`` parser."""
    p = sub.add_parser("benchmark", help="the leaderboard: mechanisms over a grid of the suite "
                                         "(CSV, JSON, Markdown tables, heat map; resumable)")
    p.add_argument("--grid", choices=tuple(GRIDS), default="suite-v1",
                   help="the named grid (default suite-v1)")
    p.add_argument("--mechanisms", default="analytic,random,random_search,sb3", metavar="LIST",
                   help="comma-separated mechanism specs; sb3 alone is each cell's shipped model "
                        "(default analytic,random,random_search,sb3)")
    p.add_argument("--episodes", type=int_option, default=None, metavar="N",
                   help="episodes of every cell (default: 10 for Demo and TestStart, else 5)")
    p.add_argument("--workers", type=int_option, default=None, metavar="W",
                   help="worker processes (local) or CPUs of a local Ray (default 1)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (must be empty or new, unless --resume or --overwrite)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out: the jobs written are kept")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a non-empty --out whole")
    p.add_argument("--families", default=None, metavar="LIST", help="keep these families")
    p.add_argument("--bodies", default=None, metavar="LIST",
                   help="keep these bodies (robots, manipulator)")
    p.add_argument("--variants", default=None, metavar="LIST", help="keep these variants")
    p.add_argument("--controls", default=None, metavar="LIST",
                   help="keep these control levels (commands, low)")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local process pool (default), serial, or a Ray cluster")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="Ray cluster address (--backend ray; default: start a local one)")
    p.add_argument("--list", action="store_true", help="print the cells, seeds and episodes")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--tables-only", action="store_true",
                   help="run nothing: rebuild the files from the jobs written so far")
    p.add_argument("--markdown", default=None, metavar="FILE",
                   help="also write the tables with this command on top (agents/BENCHMARK.md)")
    p.set_defaults(func=_cmd_benchmark)
