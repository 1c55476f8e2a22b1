"""Regenerate the bundled scenarios (alice_gym/data/scenarios/NAME.json and NAME.csv).

The demonstrations are synthetic Polhemus LIBERTY captures of the report's two
experimental runs (section 10): 240 Hz, minimum-jerk moves, Gaussian sensor
noise at the LIBERTY's static accuracy.  Output is deterministic for a given
seed; the default seed reproduces the shipped files byte for byte.

    python demos/make_scenarios.py                 # rewrite the package data
    python demos/make_scenarios.py --seed 7 --out /tmp/scen   # another noise draw
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from alice_gym.core import scenarios
from alice_gym.core.errors import AliceGymError
from alice_gym.core.io import atomic_write_text, check_output_path

DEFAULT_OUT = Path(__file__).resolve().parent.parent / "alice_gym" / "data" / "scenarios"


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=scenarios.DEFAULT_SEED,
                        help=f"noise seed (default {scenarios.DEFAULT_SEED})")
    parser.add_argument("--no-noise", action="store_true", help="write noise-free captures")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output directory (default {DEFAULT_OUT})")
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"scenarios to write: {', '.join(scenarios.names())} (default: all)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Write the scenario files; prints one line per file."""
    parser = build_parser()
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in scenarios.names()]
    if unknown:
        parser.error(f"unknown scenario {unknown[0]!r}; valid names are "
                     f"{', '.join(scenarios.names())}")
    try:
        check_output_path(args.out, argument="--out", kind="dir")
    except AliceGymError as exc:
        parser.error(" ".join(str(exc).split()))
    seed = None if args.no_noise else args.seed
    for name in args.names or scenarios.names():
        for filename, text in scenarios.scenario_files(name, seed).items():
            path = args.out / filename
            atomic_write_text(path, text)
            os.chmod(path, 0o644)  # package data: world-readable
            print(f"wrote {path} ({len(text)} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
