"""The project's error types.

Every error alice-gym raises on purpose is a subclass of :class:`AliceGymError`.
Messages name the file and line (or the argument) at fault and, where there is
a fixed set of valid values, list them, so that the command line can print the
message on one line and exit with status 2.
"""

from __future__ import annotations

from collections.abc import Iterable
from os import PathLike


class AliceGymError(Exception):
    """Base class of every error raised deliberately by alice-gym."""


class InputError(AliceGymError, ValueError):
    """Bad input: a file, a line in it, or an argument.

    Args:
        message: what is wrong and what was expected.
        path: the file at fault, if any.
        line: the 1-based line number in ``path``, if known.
        argument: the argument name at fault, if the input is not a file.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | PathLike[str] | None = None,
        line: int | None = None,
        argument: str | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.argument = argument
        self.reason = message
        where = ""
        if self.path is not None:
            where = self.path + (f":{line}" if line is not None else "")
        elif argument is not None:
            where = f"argument {argument!r}"
        super().__init__(f"{where}: {message}" if where else message)


class DemonstrationError(InputError):
    """A demonstration or start-configuration file or array is invalid."""


class MetricSpecError(InputError):
    """A metric spec string or parsed spec is invalid."""


class WorkspaceError(InputError):
    """A configuration violates the workspace: outside the table or overlapping."""


class RecipeError(InputError):
    """A recipe file is invalid or of an unsupported format version."""


class ConfigurationError(InputError):
    """An invalid constructor argument or configuration value."""


class LibraryFileError(InputError):
    """A correspondence-library file is corrupt, truncated or of another version."""


def choices_text(choices: Iterable[str]) -> str:
    """Format valid choices for an error message: ``'a', 'b' or 'c'``."""
    items = [repr(c) for c in choices]
    if not items:
        return "(none)"
    if len(items) == 1:
        return items[0]
    return ", ".join(items[:-1]) + " or " + items[-1]
