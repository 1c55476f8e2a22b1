"""Learned generating mechanisms, training scripts and benchmarks for alice-gym.

Importing ``agents`` registers the ``sb3`` generating mechanism
(:class:`agents.sb3_generator.SB3Generator`) with
:mod:`alice_gym.alice.generators`.  stable-baselines3 and torch are imported
only when a model is trained or loaded.

The command lines (``python -m agents.train``, ``agents.benchmark``,
``agents.evaluate``, ``agents.diagnose``, ``agents.curves``) share the helpers
below (and check their values with :mod:`alice_gym.core.validate` and
:func:`alice_gym.core.io.check_out`): usage errors and bad values print one line
``error: ...`` on stderr and exit with status 2, with no traceback and no output
file or folder left behind.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from agents.sb3_generator import SB3Generator, register_sb3
from alice_gym.core.errors import AliceGymError
from alice_gym.core.outputs import Interrupted

__all__ = ["SB3Generator", "register_sb3", "CliParser", "cli_main", "SEED_MAX"]

#: the largest seed the command lines accept (numpy's legacy seeding takes 32 bits)
SEED_MAX = 2**31 - 1


class CliParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, ``error: ...``, exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Print the usage error on one line (with a pointer to ``--help``) and exit 2."""
        text = " ".join(message.split())
        self.exit(2, f"error: {text} (see '{self.prog} --help')\n")


def cli_main(parser: argparse.ArgumentParser, argv: Sequence[str] | None,
             run: Callable[[argparse.Namespace], int]) -> int:
    """Parse ``argv`` and call ``run(args)``: its status, or 2 after one line on stderr.

    A usage error (already printed on one line by :class:`CliParser`) returns
    2, ``--help`` returns 0; an :class:`~alice_gym.core.errors.AliceGymError` or an
    ``OSError`` (a refused read or write) prints ``error: ...`` on one line and
    returns 2; Ctrl-C prints one line and returns 130.
    """
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return run(args)
    except Interrupted as exc:  # a command's interruptible block: progress kept
        print(f"interrupted: {' '.join(exc.hint.split())}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:  # Ctrl-C outside a command's own interruptible block
        print("interrupted", file=sys.stderr)
        return 130
    except AliceGymError as exc:
        message = str(exc)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        message = f"{where}{exc.strerror or exc}"
    print(f"error: {' '.join(message.split())}", file=sys.stderr)
    return 2


register_sb3()
