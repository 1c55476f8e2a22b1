"""Small file helpers shared by every command line and writer.

* :func:`atomic_write` and friends write to a temporary file beside the target
  and rename it over the target, so that readers never see a half-written file.
  They never replace a FIFO, a device or a directory with a regular file, and
  write *through* a symlink (to the file it names) rather than over it.
* :func:`check_output_path` validates an output path (a file or a folder)
  before any work is done, so that a bad ``--out`` costs one line and exit
  status 2 instead of a traceback after the run.
* :func:`staged_output_dir` collects a command's output files in a hidden
  sibling folder and moves them into place only when the command succeeds, so
  that an error exit leaves no output at all.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Collection, Iterator
from os import PathLike
from pathlib import Path
from typing import IO, Any, Literal

__all__ = [
    "atomic_write_text",
    "atomic_write_bytes",
    "atomic_write",
    "check_output_path",
    "staged_output_dir",
    "parse_json_object",
]


def _kind_of(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _resolve_target(target: Path) -> Path:
    """Follow a symlink to the file it names (which may not exist yet)."""
    if target.is_symlink():
        return Path(os.path.realpath(target))
    return target


def atomic_write(path: str | PathLike[str], writer: Callable[[IO[bytes]], None]) -> None:
    """Call ``writer`` on a temporary file beside ``path`` and rename it over ``path``.

    Readers never see a half-written file, and an exception inside ``writer``
    leaves any existing file at ``path`` untouched.  A symlink at ``path`` is
    written through (its target is replaced, the link stays); a directory,
    FIFO, device or socket at ``path`` raises
    :class:`~alice_gym.errors.ConfigurationError` and is left as it is.
    """
    from alice_gym.errors import ConfigurationError

    target = _resolve_target(Path(path))
    try:
        mode: int | None = os.stat(target).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise ConfigurationError(f"cannot write here: {exc.strerror}", path=path) from exc
    if mode is not None and not stat.S_ISREG(mode):
        raise ConfigurationError(
            f"is {_kind_of(mode)}; refusing to replace it with a regular file", path=path
        )
    directory = target.parent if str(target.parent) else Path(".")
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as handle:
            writer(handle)
            handle.flush()
            os.fsync(handle.fileno())
        # mkstemp makes the file private (0600): give it the mode a plain open()
        # would (0666 less the umask), or keep the mode of the file it replaces
        if mode is not None:
            new_mode = mode & 0o777
        else:
            umask = os.umask(0)
            os.umask(umask)
            new_mode = 0o666 & ~umask
        os.chmod(tmp, new_mode)
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_bytes(path: str | PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    def write(handle: IO[bytes]) -> None:
        handle.write(data)

    atomic_write(path, write)


def atomic_write_text(path: str | PathLike[str], text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically (see :func:`atomic_write`)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _probe_writable(directory: Path, argument: str, shown: str) -> None:
    """Create and remove a scratch folder in ``directory``: the one honest writability test."""
    from alice_gym.errors import ConfigurationError

    try:
        scratch = tempfile.mkdtemp(prefix=".alice-gym-probe-", dir=directory)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigurationError(
            f"cannot write to {shown!r}: {directory} is not writable ({reason})", argument=argument
        ) from exc
    os.rmdir(scratch)


def check_output_path(
    path: str | PathLike[str] | None,
    *,
    argument: str,
    kind: Literal["file", "dir"] = "file",
    suffixes: Collection[str] | None = None,
) -> Path:
    """Validate an output path before any work is done, and return it as a :class:`Path`.

    Args:
        path: the path a command will write (nothing is created here).
        argument: the option that gave it, named in every error (``"--out"``).
        kind: ``"file"`` (a file will be written at ``path``) or ``"dir"``
            (files will be written into the folder ``path``).
        suffixes: for a file, the valid suffixes (lower case, with the dot),
            for example the figure formats matplotlib can write.

    Raises:
        ConfigurationError: for an empty path; a directory where a file is
            expected or a file where a directory is expected; a FIFO, device
            or socket (never replaced); a parent that is not a directory; a
            location that cannot be written; a suffix outside ``suffixes``.
    """
    from alice_gym.errors import ConfigurationError, choices_text

    if path is None or str(path).strip() == "":
        raise ConfigurationError("is an empty path; give a file or folder name", argument=argument)
    shown = str(path)
    target = Path(path)
    if kind == "file":
        target = _resolve_target(target)
    try:
        mode: int | None = os.stat(target).st_mode
    except FileNotFoundError:
        mode = None
    except NotADirectoryError:
        mode = None  # a parent is a file: reported below
    except OSError as exc:
        raise ConfigurationError(f"cannot use {shown!r}: {exc.strerror}", argument=argument) from exc
    if kind == "dir":
        if mode is not None and not stat.S_ISDIR(mode):
            what = "a file" if stat.S_ISREG(mode) else _kind_of(mode)
            raise ConfigurationError(f"{shown!r} is {what}; expected a directory", argument=argument)
    else:
        if mode is not None and not stat.S_ISREG(mode):
            raise ConfigurationError(
                f"{shown!r} is {_kind_of(mode)}; expected a file (refusing to replace it)",
                argument=argument,
            )
        if suffixes is not None:
            valid = sorted({s.lower() for s in suffixes})
            if target.suffix.lower() not in valid:
                raise ConfigurationError(
                    f"{shown!r} has suffix {target.suffix or '(none)'!r}; valid: "
                    f"{choices_text(valid)}",
                    argument=argument,
                )
    # the nearest existing ancestor must be a writable directory
    probe = target if (kind == "dir" and mode is not None) else target.parent
    probe = probe if str(probe) else Path(".")
    while True:
        try:
            pmode = os.stat(probe).st_mode
            break
        except FileNotFoundError:
            if probe.parent == probe:
                raise ConfigurationError(f"cannot use {shown!r}: no such location",
                                         argument=argument) from None
            probe = probe.parent
        except NotADirectoryError:
            probe = probe.parent
    if not stat.S_ISDIR(pmode):
        raise ConfigurationError(
            f"cannot use {shown!r}: {str(probe)!r} is {'a file' if stat.S_ISREG(pmode) else _kind_of(pmode)}, "
            "not a directory",
            argument=argument,
        )
    _probe_writable(probe, argument, shown)
    return Path(path)


@contextlib.contextmanager
def staged_output_dir(path: str | PathLike[str], *, argument: str = "--out") -> Iterator[Path]:
    """Stage a command's output folder: all or nothing.

    Yields a hidden scratch folder beside ``path``.  When the ``with`` block
    ends normally, every entry written there is moved into ``path`` (created
    if missing; entries of the same name are replaced); when it raises, the
    scratch folder is removed and ``path`` is untouched, so an error exit
    leaves no output.  ``path`` is checked with :func:`check_output_path`
    first.
    """
    target = check_output_path(path, argument=argument, kind="dir")
    parent = target.parent if str(target.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".staging", dir=parent))
    try:
        yield scratch
        target.mkdir(parents=True, exist_ok=True)
        for entry in sorted(scratch.iterdir()):
            dest = target / entry.name
            if dest.is_dir() and not dest.is_symlink() and entry.is_dir():
                shutil.rmtree(dest)
            os.replace(entry, dest)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def parse_json_object(text: str | None, argument: str) -> dict[str, Any]:
    """Parse a command-line JSON object (``{}`` for an empty or missing value).

    Raises :class:`~alice_gym.errors.ConfigurationError` naming ``argument`` for
    invalid JSON or anything but an object.
    """
    import json

    from alice_gym.errors import ConfigurationError

    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigurationError(f"not valid JSON: {exc.msg}", argument=argument) from exc
    except RecursionError as exc:
        raise ConfigurationError("not valid JSON: nested too deeply", argument=argument) from exc
    if not isinstance(value, dict):
        raise ConfigurationError("must be a JSON object", argument=argument)
    return value
