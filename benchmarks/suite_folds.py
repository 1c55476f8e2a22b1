"""Seen and unseen families side by side: suite models evaluated per family.

::

    python benchmarks/suite_folds.py runs/robots-suite runs/robots-no-swap ... \\
        --episodes 100 --seed 50000 [--families all] [--markdown FILE] [--json FILE]

Each argument is an ``agents.train`` run folder (its ``model.zip`` is evaluated,
or ``best_model.zip`` with ``--best``).  Every model is evaluated on every family
with :func:`agents.evaluate.evaluate_families` (demonstration seed ``--seed``,
random starts), each family marked seen or unseen by that model's training.
The table has one row per run: the success per family (``*``: unseen) and the
means over its seen and its unseen families.  A family's result is cached as
``RUN/families-SEED-EPISODES.json`` (written atomically), so a second call
only reads.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from agents.evaluate import evaluate_families
from alice_gym.core.io import atomic_write_text
from alice_gym.core.scenarios import families


def evaluate_run(run: Path, names: list[str], episodes: int, seed: int,
                 best: bool = False) -> dict[str, Any]:
    """Every family of ``names`` for the run's model, cached in the run folder."""
    model = run / ("best_model.zip" if best else "model.zip")
    cache = run / f"families-{seed}-{episodes}{'-best' if best else ''}.json"
    done: dict[str, Any] = json.loads(cache.read_text())["families"] if cache.is_file() else {}
    for name in tqdm([n for n in names if n not in done], desc=run.name, unit="family"):
        done[name] = evaluate_families(model, [name], episodes, seed)["families"][name]
        atomic_write_text(cache, json.dumps({"families": done}, indent=1, default=str) + "\n")
    return {name: done[name] for name in names}


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else math.nan


def table(results: dict[str, dict[str, Any]], names: list[str]) -> str:
    """The markdown table: runs by families (``*`` marks an unseen family)."""
    head = "| run | " + " | ".join(names) + " | seen | unseen |"
    lines = [head, "|" + "---|" * (len(names) + 3)]
    for run, rows in results.items():
        cells = [f"{rows[n]['success_rate']:.2f}{'' if rows[n]['seen'] else '*'}" for n in names]
        seen = _mean([rows[n]["success_rate"] for n in names if rows[n]["seen"]])
        unseen = _mean([rows[n]["success_rate"] for n in names if not rows[n]["seen"]])
        fmt = lambda v: "-" if math.isnan(v) else f"{v:.2f}"  # noqa: E731
        lines.append(f"| {run} | " + " | ".join(cells) + f" | {fmt(seen)} | {fmt(unseen)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Evaluate the runs and print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=50_000)
    p.add_argument("--families", default="all")
    p.add_argument("--best", action="store_true", help="evaluate best_model.zip")
    p.add_argument("--markdown", type=Path, default=None)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    known = [n for n in families() if n != "debug"]
    names = known if args.families == "all" else [f.strip() for f in args.families.split(",")]
    bad = [n for n in names if n not in known]
    if bad:
        p.error(f"unknown families {', '.join(bad)}; valid: {', '.join(known)}")
    missing = [str(r) for r in args.runs if not (r / "config.json").is_file()]
    if missing:
        p.error(f"not agents.train run folders: {', '.join(missing)}")
    results = {run.name: evaluate_run(run, names, args.episodes, args.seed, args.best)
               for run in args.runs}
    text = table(results, names)
    print(text)
    if args.markdown is not None:
        atomic_write_text(args.markdown, text)
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(results, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
