"""Learned generating mechanisms, training scripts and benchmarks for alice-gym.

Importing ``agents`` registers the ``sb3`` generating mechanism
(:class:`agents.sb3_generator.SB3Generator`) with
:mod:`alice_gym.alice.generators`.  stable-baselines3 and torch are imported
only when a model is trained or loaded.

The command lines (``python -m agents.train``, ``agents.benchmark``,
``agents.evaluate``, ``agents.diagnose``) share the helpers below: usage errors
and bad values print one line ``error: ...`` on stderr and exit with status 2,
with no traceback and no output file or folder left behind.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from os import PathLike
from pathlib import Path
from typing import Any, Literal, NoReturn

from agents.sb3_generator import SB3Generator, register_sb3

__all__ = ["SB3Generator", "register_sb3", "CliParser", "check_out", "check_int", "cli_main",
           "SEED_MAX"]

#: the largest seed the command lines accept (numpy's legacy seeding takes 32 bits)
SEED_MAX = 2**31 - 1


class CliParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, ``error: ...``, exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Print the usage error on one line (with a pointer to ``--help``) and exit 2."""
        text = " ".join(message.split())
        self.exit(2, f"error: {text} (see '{self.prog} --help')\n")


def check_int(value: Any, flag: str, low: int, high: int | None = None) -> int:
    """``value`` as an integer in ``[low, high]``, else a ConfigurationError naming ``flag``."""
    from alice_gym.core.errors import ConfigurationError

    ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok or value < low or (high is not None and value > high):
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ConfigurationError(f"must be an integer {bound}, got {value!r}", argument=flag)
    return int(value)


def check_out(path: str | PathLike[str] | None, *, kind: Literal["file", "dir"] = "file",
              argument: str = "--out") -> Path:
    """Check an output path before any work (:func:`alice_gym.core.io.check_output_path`).

    Also rejects a dangling symlink where a folder is expected (it could be
    neither created nor written into).
    """
    from alice_gym.core.errors import ConfigurationError
    from alice_gym.core.io import check_output_path

    checked = check_output_path(path, argument=argument, kind=kind)
    if kind == "dir" and checked.is_symlink() and not checked.exists():
        raise ConfigurationError(f"{str(path)!r} is a dangling symlink; expected a directory",
                                 argument=argument)
    return checked


def cli_main(parser: argparse.ArgumentParser, argv: Sequence[str] | None,
             run: Callable[[argparse.Namespace], int]) -> int:
    """Parse ``argv`` and call ``run(args)``: its status, or 2 after one line on stderr.

    A usage error (already printed on one line by :class:`CliParser`) returns
    2, ``--help`` returns 0; an :class:`~alice_gym.core.errors.AliceGymError` or an
    ``OSError`` (a refused read or write) prints ``error: ...`` on one line and
    returns 2.
    """
    import sys

    from alice_gym.core.errors import AliceGymError

    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return run(args)
    except AliceGymError as exc:
        message = str(exc)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        message = f"{where}{exc.strerror or exc}"
    print(f"error: {' '.join(message.split())}", file=sys.stderr)
    return 2


register_sb3()
