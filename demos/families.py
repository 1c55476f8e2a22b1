#!/usr/bin/env python
"""The task families' page of ``make demo``: every generated family's demonstration and
its analytic imitation on both platforms.

For each generated family (:func:`alice_gym.core.scenarios.families`, default
parameters), this writes the demonstration and critical-point figure, the start
configurations and the recipe under the family's intended metric spec, then
executes the recipe with the platform's scripted controller (the analytic
mechanism) on the manipulator and on the robots (which match orientation where
the intended spec has an angular term), and returns the Markdown lines of one
page section.  The report's two runs have their own sections.

Usage (alone; ``demos/reproduce_report.py`` calls :func:`families_section`)::

    python demos/families.py --out out/families [--platforms manipulator,robots]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tqdm import tqdm

from alice_gym.cli.common import Source
from alice_gym.core import scenarios
from alice_gym.core.errors import AliceGymError
from alice_gym.core.io import atomic_write_text, check_output_path, staged_output_dir
from alice_gym.core.metrics import parse_metrics
from alice_gym.core.reproduce import slug, write_core_figures
from alice_gym.suite.imitate import imitate


def families_section(out: Path, platforms: list[str], *, prefix: str = "families",
                     video: bool = False) -> list[str]:
    """Write every generated family's figures and imitations into ``out``; the page lines.

    ``prefix`` is ``out`` relative to the page (for the image links);
    ``platforms`` may be empty (figures only).
    """

    t0 = time.perf_counter()
    lines = ["## Task families", "",
             "Generated, seeded scenarios (`alice-gym scenarios` lists them with their "
             "parameters; `alice_gym.scenarios.load(\"line-up\", seed=3, n_objects=4)`), each "
             "with its default parameters, imitated under its intended metric spec by the "
             "analytic mechanism from the scenario's imitator start (the Demo variant).", ""]
    generated = [f for f, info in scenarios.families().items() if info.generated]
    for family in tqdm(generated, desc="families"):
        sc = scenarios.load(family)
        spec = sc.intended_metrics
        folder = out / family
        src = Source(sc.name, sc.demonstration, sc.imitator_start, sc.workspace, sc.metrics,
                     sc.granularity)
        write_core_figures(src, folder / "analytic", metrics=(spec,), granularity=sc.granularity)
        rel = f"{prefix}/{family}"
        lines += [f"### {family}", "", sc.description, "",
                  f"Intended metrics `{spec}`, granularity {sc.granularity}, "
                  f"{sc.demonstration.n_objects} blocks.", "",
                  f"![demonstration]({rel}/analytic/demonstration.png)", "",
                  "| start | recipe |", "|---|---|",
                  f"| ![start]({rel}/analytic/start.png) | "
                  f"![recipe]({rel}/analytic/recipe-{slug(spec)}.png) |", ""]
        if not platforms:
            continue
        lines += ["| platform | success | commands | behaviour |", "|---|---|---|---|"]
        angular = parse_metrics(spec, sc.demonstration.objects).uses_angle
        for platform in platforms:
            kwargs = {"match_orientation": True} if platform == "robots" and angular else {}
            summary = imitate(sc.name, platform, spec, folder / platform, video=video,
                              env_kwargs=kwargs)
            done = f"{summary['subgoals_achieved']}/{summary['n_subgoals']}"
            lines.append(f"| {platform} | {'yes' if summary['success'] else 'NO'} ({done}) | "
                         f"![]({rel}/{platform}/commands.png) | "
                         f"![]({rel}/{platform}/behaviour.png) |")
        lines.append("")
    lines += [f"_families generated and imitated in {time.perf_counter() - t0:.1f} s_", ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    """Write the family page alone (``README.md`` in ``--out``); bad input returns 2."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/families")
    parser.add_argument("--platforms", default="manipulator,robots",
                        help="comma-separated simulated platforms, or 'none'")
    args = parser.parse_args(argv)
    platforms = [] if args.platforms == "none" else [p for p in args.platforms.split(",") if p]
    try:
        check_output_path(args.out, argument="--out", kind="dir")
        with staged_output_dir(args.out) as scratch:
            lines = families_section(scratch, platforms, prefix=".")
            atomic_write_text(scratch / "README.md", "\n".join(lines) + "\n")
    except AliceGymError as exc:
        print(f"{parser.prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(f"wrote {Path(args.out) / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
