#!/usr/bin/env python
"""Cultural transmission (report 7.1, 7.3): each imitator's captured behaviour is the next's demonstration.

A chain of imitators alternating between platforms and metrics: generation 1
imitates the human demonstration, generation 2 imitates generation 1's
captured imitation, and so on.  Each generation's folder holds the usual
``alice-gym imitate`` outputs; the script prints how far the final
arrangement drifts from the human's along the chain.

    python demos/cultural_transmission.py --out out/transmission [--generations 4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from alice_gym.core import scenarios
from alice_gym.core.demonstration import Demonstration
from alice_gym.core.errors import AliceGymError, ConfigurationError
from alice_gym.core.io import check_output_path
from alice_gym.suite.imitate import imitate

CHAIN = [
    ("robots", "relative_displacement"),
    ("manipulator", "absolute_displacement+orientation"),
    ("robots", "relative_position"),
    ("manipulator", "relative_displacement+rotation"),
]


def _chain(args: argparse.Namespace, out: Path) -> None:
    """Run the chain of imitators into ``out``, printing each generation's drift."""
    human = scenarios.load(args.scenario).demonstration
    source: str | Path = args.scenario
    print(f"{'gen':>3s}  {'platform':11s} {'metrics':36s} {'success':>7s}  final drift from human [cm]")
    for g in range(args.generations):
        platform, metrics = CHAIN[g % len(CHAIN)]
        folder = out / f"gen{g + 1}-{platform}"
        summary = imitate(source, platform, metrics, folder, video=args.video)
        capture = Demonstration.load(folder / "imitation.csv")
        drift = np.linalg.norm(capture.poses[-1, :, :2] - human.poses[-1, :, :2], axis=1) * 100
        print(f"{g + 1:3d}  {platform:11s} {metrics:36s} {str(summary['success']):>7s}  "
              + " ".join(f"{o}={d:.1f}" for o, d in zip(capture.objects, drift)))
        source = folder / "imitation.csv"


def main(argv: list[str] | None = None) -> int:
    """Run the chain; bad input prints one line and returns 2, writing nothing."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="report-run2")
    parser.add_argument("--generations", type=int, default=4)
    parser.add_argument("--out", default="out/transmission")
    parser.add_argument("--video", action="store_true")
    args = parser.parse_args(argv)
    try:
        if args.generations < 1:
            raise ConfigurationError(f"must be >= 1, got {args.generations}",
                                     argument="--generations")
        check_output_path(args.out, argument="--out", kind="dir")
        scenarios.load(args.scenario)
        _chain(args, Path(args.out))  # each generation's folder is written whole or not at all
    except AliceGymError as exc:
        print(f"{parser.prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    return 0

if __name__ == "__main__":
    sys.exit(main())
