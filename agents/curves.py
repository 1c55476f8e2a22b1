"""Learning curves over training seeds: success against environment steps and ``sim_steps``.

A *group* is one training configuration run with several seeds.  Its folder,
``agents/curves/<group>/``, holds each seed's ``eval.csv`` as ``seed-<S>.csv``
(the file :mod:`agents.train` wrote, unchanged) and its ``config.json`` as
``seed-<S>.json``; CSV and JSON, nothing unpickled.  Two commands::

    python -m agents.curves add GROUP RUN_DIR [RUN_DIR ...] [--into agents/curves]
    python -m agents.curves plot [--into agents/curves] [--out DIR]

``add`` copies the runs' files into the group's folder (the seed comes from each
``config.json``; a seed already there is replaced).  ``plot`` writes, for every
group, ``<group>.png`` (success rate against the learner's steps, against
environment steps and against physics control steps ``sim_steps``: every seed
thin, the mean over seeds thick, a band of +- one standard deviation) and one
``README.md`` with a table per group: the seeds, the mean and spread of the
success rate at the last evaluation, and where the mean first reaches 95 % (in
learner steps, environment steps, ``sim_steps`` and, where every seed's file has
them, CPU seconds with and without the in-training evaluations).

The curves are the in-training evaluations: the last row of an ``eval.csv``
that repeats the last step (``agents.train``'s final evaluation, over more
starts) is left out.  The seeds are compared at the learner steps every seed
evaluated (the intersection of their ``timesteps``); there the x positions of the environment
steps and ``sim_steps`` panels are the mean over seeds, since a command takes
a different number of physics steps in each run.  Exit status 2 with one line
on a bad argument (a run folder without ``eval.csv``, two runs of one seed, a
group name with a path separator).
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from agents import CliParser, cli_main
from alice_gym.core.errors import ConfigurationError
from alice_gym.core.io import atomic_write, atomic_write_text, check_out

__all__ = ["SeedCurve", "GroupCurves", "first_index", "read_group", "add_runs", "plot_group", "summary_rows",
           "write_all", "main"]

#: the success rate whose first crossing the summary reports (the aim a learned mechanism is held to)
AIM = 0.95
_GROUP_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_SEED_FILE = re.compile(r"^seed-(\d+)\.csv$")


@dataclass(frozen=True)
class SeedCurve:
    """One training seed's evaluations (rows of its ``eval.csv``)."""

    seed: int
    timesteps: NDArray[np.float64]
    env_steps: NDArray[np.float64]
    sim_steps: NDArray[np.float64]
    success: NDArray[np.float64]
    cpu_time: NDArray[np.float64] | None  # older eval.csv files lack the column
    #: CPU time without the in-training evaluations (older eval.csv files lack the column)
    cpu_time_excl_eval: NDArray[np.float64] | None = None


def read_curve(path: Path, seed: int) -> SeedCurve:
    """A :class:`SeedCurve` from an ``eval.csv`` (error naming the file and the column)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ConfigurationError(f"{path}: no evaluation rows")
    # agents.train appends its final evaluation (over --final-eval-episodes) as a second row
    # at the last step; the curves compare the in-training evaluations, so the first is kept
    if len(rows) > 1 and rows[-1].get("timesteps") == rows[-2].get("timesteps"):
        rows = rows[:-1]

    def column(name: str, fallback: str | None = None) -> NDArray[np.float64]:
        """The column ``name`` (or ``fallback`` where a row lacks it) as floats."""
        out = []
        for line, row in enumerate(rows, start=2):
            text = row.get(name) or (row.get(fallback) if fallback else None)
            try:
                out.append(float(text))  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise ConfigurationError(f"{path}, line {line}: column {name!r} is "
                                         f"{text!r}, expected a number") from None
        return np.asarray(out)

    steps = column("timesteps")
    if np.any(np.diff(steps) <= 0):
        line = int(np.flatnonzero(np.diff(steps) <= 0)[0]) + 3
        raise ConfigurationError(f"{path}, line {line}: 'timesteps' does not increase")
    cpu, bare = (column(name) if all(r.get(name) for r in rows) else None
                 for name in ("cpu_time", "cpu_time_excl_eval"))
    return SeedCurve(seed, steps, column("env_steps", "timesteps"),
                     column("sim_steps"), column("success_rate"), cpu, bare)


@dataclass(frozen=True)
class GroupCurves:
    """The seeds of one group, aligned on the learner steps every seed evaluated."""

    name: str
    seeds: list[SeedCurve]
    timesteps: NDArray[np.float64]
    config: dict[str, Any]  # the first seed's config.json ({} when the group has none)

    def describe(self) -> str:
        """One line: the algorithm, environment and evaluation protocol of the group."""
        c = self.config
        if not c:
            return "(no config.json recorded)"
        ev = c.get("eval", {})
        return (f"{c.get('algo', '?')}{'+HER' if c.get('her') else ''} on `{c.get('env')}` "
                f"`{json.dumps(c.get('env_kwargs', {}), sort_keys=True)}`, "
                f"{c.get('timesteps')} learner steps; every evaluation "
                f"{ev.get('episodes', '?')} fresh starts (seed {ev.get('seed', '?')}).")

    def at_common(self, field: str) -> NDArray[np.float64]:
        """``field`` of every seed at :attr:`timesteps`: shape (seeds, evaluations)."""
        rows = []
        for s in self.seeds:
            index = np.searchsorted(s.timesteps, self.timesteps)
            rows.append(getattr(s, field)[index])
        return np.asarray(rows)

    def first_reaching(self, aim: float = AIM) -> int | None:
        """Index into :attr:`timesteps` where the mean success first reaches ``aim``."""
        return first_index(self.at_common("success").mean(axis=0), aim)


def first_index(success: NDArray[np.float64], aim: float = AIM) -> int | None:
    """The first index where ``success`` reaches ``aim`` (None if it never does)."""
    hits = np.flatnonzero(success >= aim - 1e-9)
    return int(hits[0]) if hits.size else None


def read_group(folder: Path) -> GroupCurves:
    """The :class:`GroupCurves` of a group folder (its ``seed-<S>.csv`` files)."""
    seeds = sorted((int(m.group(1)), p) for p in folder.iterdir()
                   if (m := _SEED_FILE.match(p.name)))
    if not seeds:
        raise ConfigurationError(f"{folder}: no seed-<S>.csv files")
    curves = [read_curve(path, seed) for seed, path in seeds]
    common = curves[0].timesteps
    for c in curves[1:]:
        common = np.intersect1d(common, c.timesteps)
    if common.size == 0:
        raise ConfigurationError(f"{folder}: the seeds share no evaluation step")
    config_path = folder / f"seed-{seeds[0][0]}.json"
    config = json.loads(config_path.read_text()) if config_path.is_file() else {}
    return GroupCurves(folder.name, curves, common, config)


def add_runs(group: str, runs: list[Path], into: Path) -> list[int]:
    """Copy each run's ``eval.csv`` and ``config.json`` into ``into/group``; the seeds added."""
    if not _GROUP_NAME.match(group):
        raise ConfigurationError(f"{group!r} is not a group name (letters, digits, '_', '.', "
                                 "'-')", argument="GROUP")
    found: dict[int, Path] = {}
    for run in runs:
        for name in ("eval.csv", "config.json"):
            if not (run / name).is_file():
                raise ConfigurationError(f"{run}: no {name} (not an agents.train run folder)",
                                         argument="RUN_DIR")
        seed = json.loads((run / "config.json").read_text()).get("seed")
        if not isinstance(seed, int) or seed < 0:
            raise ConfigurationError(f"{run / 'config.json'}: 'seed' is {seed!r}, expected an "
                                     "integer >= 0", argument="RUN_DIR")
        if seed in found:
            raise ConfigurationError(f"{run} and {found[seed]} are both seed {seed}",
                                     argument="RUN_DIR")
        read_curve(run / "eval.csv", seed)  # checked before anything is written
        found[seed] = run
    target = into / group
    target.mkdir(parents=True, exist_ok=True)
    for seed, run in found.items():
        atomic_write_text(target / f"seed-{seed}.csv", (run / "eval.csv").read_text())
        atomic_write_text(target / f"seed-{seed}.json", (run / "config.json").read_text())
    return sorted(found)


def plot_group(group: GroupCurves, path: Path) -> None:
    """``path`` (a PNG): success against learner steps, environment steps and ``sim_steps``."""
    success = group.at_common("success")
    mean, std = success.mean(axis=0), success.std(axis=0)
    panels = (("timesteps", "learner steps (the view's steps)"),
              ("env_steps", "environment steps"),
              ("sim_steps", "physics control steps (sim_steps)"))
    fig = Figure(figsize=(14, 3.8))
    axes = fig.subplots(1, 3, sharey=True)
    for ax, (field, label) in zip(axes, panels):
        xs = group.at_common(field)
        for seed, x, y in zip(group.seeds, xs, success):
            ax.plot(x, y, "-", lw=0.8, alpha=0.6, label=f"seed {seed.seed}")
        x_mean = xs.mean(axis=0)
        ax.fill_between(x_mean, np.clip(mean - std, 0, 1), np.clip(mean + std, 0, 1),
                        color="k", alpha=0.12)
        ax.plot(x_mean, mean, "k-o", ms=3, lw=2, label="mean over seeds")
        ax.axhline(AIM, color="tab:red", ls=":", lw=1)
        ax.set(xlabel=label, ylim=(-0.02, 1.02))
    axes[0].set_ylabel("success rate (in-training evaluation)")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{group.name}: {len(group.seeds)} training seeds", fontsize=9)
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=100))


def summary_rows(group: GroupCurves) -> list[str]:
    """The Markdown table lines of one group."""
    success = group.at_common("success")
    first = group.first_reaching()
    lines = [f"### {group.name}", "", group.describe(), "",
             f"![{group.name}]({group.name}.png)", "",
             "| | " + " | ".join(f"seed {s.seed}" for s in group.seeds) + " | mean +- std |",
             "|---" * (len(group.seeds) + 2) + "|"]
    final = success[:, -1]
    lines.append(f"| success at {group.timesteps[-1]:.0f} learner steps | "
                 + " | ".join(f"{v:.2f}" for v in final)
                 + f" | {final.mean():.2f} +- {final.std():.2f} |")
    per_seed = ["never" if (i := first_index(row)) is None else f"{group.timesteps[i]:.0f}"
                for row in success]
    lines.append(f"| learner steps at the seed's first {AIM:.0%} | " + " | ".join(per_seed) + " | |")
    if first is None:
        lines.append(f"\nThe mean over seeds never reaches {AIM:.0%}.")
        return lines + [""]
    fields = [("env_steps", "environment steps"), ("sim_steps", "sim_steps")]
    if all(s.cpu_time is not None for s in group.seeds):
        fields.append(("cpu_time", "CPU seconds"))
    if all(s.cpu_time_excl_eval is not None for s in group.seeds):
        fields.append(("cpu_time_excl_eval", "CPU seconds without the evaluations"))
    for field, label in fields:
        values = group.at_common(field)[:, first]
        lines.append(f"| {label} at the mean's first {AIM:.0%} ({group.timesteps[first]:.0f} "
                     "learner steps) | " + " | ".join(f"{v:.0f}" for v in values)
                     + f" | {values.mean():.0f} +- {values.std():.0f} |")
    return lines + [""]


def write_all(into: Path, out: Path) -> dict[str, list[str]]:
    """Plot every group folder of ``into`` into ``out`` and write ``out/README.md``.

    Returns each group's README section (its Markdown lines), by group name.
    """
    groups = sorted(p for p in into.iterdir() if p.is_dir()) if into.is_dir() else []
    if not groups:
        raise ConfigurationError(f"{into}: no group folders (add runs first)", argument="--into")
    out.mkdir(parents=True, exist_ok=True)
    lines = ["# Learning curves of the learned generating mechanisms", "",
             "In-training evaluations of `agents.train` (fresh random starts), every training "
             "seed of each configuration. Made by `python -m agents.curves plot`.", ""]
    sections = {}
    for folder in groups:
        group = read_group(folder)
        plot_group(group, out / f"{group.name}.png")
        sections[group.name] = summary_rows(group)
        lines += sections[group.name]
    atomic_write_text(out / "README.md", "\n".join(lines))
    return sections


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m agents.curves``."""
    parser = CliParser(prog="python -m agents.curves", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    add = sub.add_parser("add", help="copy run folders' eval.csv and config.json into a group")
    add.add_argument("group", metavar="GROUP")
    add.add_argument("runs", metavar="RUN_DIR", nargs="+", type=Path)
    plot = sub.add_parser("plot", help="plot every group and write README.md")
    plot.add_argument("--out", type=Path, default=None, help="default: the --into folder")
    for p in (add, plot):
        p.add_argument("--into", type=Path, default=Path("agents/curves"),
                       help="the folder of groups (default agents/curves)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: 0 on success, 2 (after one line on stderr) on a bad argument."""
    def command(args: argparse.Namespace) -> int:
        """``add`` or ``plot``."""
        if args.command == "add":
            seeds = add_runs(args.group, args.runs, args.into)
            print(f"{args.into / args.group}: seeds {', '.join(map(str, seeds))}")
        else:
            check_out(args.out or args.into, kind="dir", argument="--out")
            names = write_all(args.into, args.out or args.into)
            print(f"{args.out or args.into}/README.md: {', '.join(names)}")
        return 0

    return cli_main(build_parser(), argv, command)


if __name__ == "__main__":
    sys.exit(main())
