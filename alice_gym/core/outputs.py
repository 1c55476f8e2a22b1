"""The output-folder policy of every long command, and interruption that keeps progress.

* :class:`OutputFolder` is a command's output folder.  It refuses a non-empty
  folder unless the user passed ``--overwrite`` (the folder is emptied, no stale
  file is left) or ``--resume`` (the run in it is continued).  It holds an
  exclusive lock, the file ``.alice-gym.lock`` in the folder, for as long as
  the command writes, so a second writer gets one line instead of a mixed
  folder.  The lock is an ``fcntl.flock`` lock: the kernel releases it when its
  process ends, even by SIGKILL, so a killed run never blocks the next one.
  An output folder that is one of the command's inputs (or holds one) is
  refused.
* :func:`check_output_not_input` refuses a single output file that is one of
  the command's inputs (a report written over the model it reports on).
* :func:`interruptible` turns SIGINT and SIGTERM into :class:`Interrupted`,
  which the command lines print as one line naming how to resume, exiting with
  status 130 or 143.

Pure Python: no simulator or numeric import, so every layer may use it.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import shutil
import signal
import threading
from collections.abc import Iterator, Sequence
from os import PathLike
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

from alice_gym.core.errors import ConfigurationError
from alice_gym.core.io import check_out

__all__ = ["OutputFolder", "LOCK_NAME", "check_output_not_input", "Interrupted", "interruptible"]

#: the lock file inside every output folder (ignored when deciding whether a folder is empty)
LOCK_NAME = ".alice-gym.lock"

#: how often a lock whose file was replaced under us is tried again before giving up
_LOCK_TRIES = 5


def _absolute(path: str | PathLike[str]) -> Path:
    """``path`` made absolute against the working directory, symlinks resolved."""
    return Path(os.path.abspath(os.fspath(path))).resolve()


def _contents(folder: Path) -> list[str]:
    """The names in ``folder`` other than the lock file (none for a missing folder)."""
    try:
        return sorted(name for name in os.listdir(folder) if name != LOCK_NAME)
    except FileNotFoundError:
        return []
    except NotADirectoryError:
        return []


def _holder_pid(lock: Path) -> str:
    """The pid written in a lock file, or ``?`` when it cannot be read."""
    try:
        text = lock.read_text(encoding="ascii", errors="replace").strip()
    except OSError:
        return "?"
    return text if text.isdigit() else "?"


def _held_by_other(lock: Path) -> str | None:
    """The pid of another process holding ``lock`` (``?`` if unknown), or None when free."""
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            return _holder_pid(lock)
        return None
    finally:
        os.close(fd)
    return None


def _check_not_input(out: Path, inputs: Sequence[str | PathLike[str]], argument: str,
                     *, folder: bool) -> None:
    """Refuse an output that is an input, or (for a folder) holds one."""
    for given in inputs:
        source = _absolute(given)
        same = source == out
        if not same and out.exists() and source.exists():
            with contextlib.suppress(OSError):
                same = os.path.samefile(source, out)
        inside = folder and out in source.parents
        if same or inside:
            how = "is" if same else "holds"
            raise ConfigurationError(
                f"{str(out)!r} {how} the input {str(given)!r}; choose another output",
                argument=argument)


def check_output_not_input(out: str | PathLike[str], inputs: Sequence[str | PathLike[str]],
                           argument: str = "--out") -> None:
    """Refuse a single output file that is one of ``inputs`` (same file after resolving).

    Raises:
        ConfigurationError: naming ``argument``, the output and the input.
    """
    _check_not_input(_absolute(out), inputs, argument, folder=False)


class OutputFolder:
    """A command's output folder: refuses a non-empty folder unless overwrite or resume, holds an exclusive lock.

    Args:
        path: the folder (relative paths are resolved against the working
            directory once, here).
        overwrite: empty a non-empty folder (everything but the lock) once
            the lock is held.
        resume: continue the run a non-empty folder holds
            (:attr:`resuming` is then True); a missing or empty folder starts
            fresh.
        inputs: the command's input files and folders; the output may be
            none of them and may not hold one.
        argument: the option that gave ``path``, named in every error.
        marker: a file every run folder of the command holds (such as
            ``config.json``); resuming a non-empty folder without it is refused.

    Use it as a context manager: ``__enter__`` validates, creates the folder
    and takes the lock; ``__exit__`` releases it and never deletes progress
    (a folder the command created and left empty is removed).
    """

    def __init__(self, path: str | PathLike[str], *, overwrite: bool = False,
                 resume: bool = False, inputs: Sequence[str | PathLike[str]] = (),
                 argument: str = "--out", marker: str | None = None) -> None:
        if overwrite and resume:
            raise ConfigurationError(
                "--overwrite and --resume cannot be given together: pass --overwrite to "
                "replace the folder or --resume to continue it", argument=argument)
        check_out(path, kind="dir", argument=argument)
        self.path: Path = _absolute(path)
        self.overwrite = overwrite
        self.resume = resume
        self.inputs = tuple(inputs)
        self.argument = argument
        self.marker = marker
        self.resuming: bool = False
        self._fd: int | None = None
        self._created = False

    @property
    def held(self) -> bool:
        """True between ``__enter__`` and ``__exit__``: the lock is held by this object."""
        return self._fd is not None

    @property
    def lock_path(self) -> Path:
        """The lock file, ``PATH/.alice-gym.lock``."""
        return self.path / LOCK_NAME

    def _refuse_busy(self, pid: str) -> None:
        raise ConfigurationError(
            f"another run is writing to {str(self.path)!r} (pid {pid}); wait for it to end "
            "or choose another folder", argument=self.argument)

    def _check_contents(self) -> None:
        """The non-empty, marker and resume rules, on the folder as it is now."""
        names = _contents(self.path)
        if not names:
            self.resuming = False
            return
        if not (self.overwrite or self.resume):
            raise ConfigurationError(
                f"{str(self.path)!r} is not empty; pass --overwrite to replace it whole "
                "or --resume to continue the run in it", argument=self.argument)
        if self.resume:
            if self.marker is not None and self.marker not in names:
                raise ConfigurationError(
                    f"cannot resume {str(self.path)!r}: it holds no {self.marker!r}, so it is "
                    "not a run folder of this command; pass --overwrite to replace it",
                    argument=self.argument)
            self.resuming = True

    def _acquire(self) -> int:
        """Open and lock the lock file, trying again if it was replaced while we waited."""
        for _ in range(_LOCK_TRIES):
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    self._refuse_busy(_holder_pid(self.lock_path))
                raise
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.lock_path))
            except FileNotFoundError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode("ascii"))
                return fd
            os.close(fd)  # the holder removed the file as we opened it: take the new one
        self._refuse_busy(_holder_pid(self.lock_path))
        raise AssertionError("unreachable")  # pragma: no cover

    def __enter__(self) -> OutputFolder:
        """Validate the folder, create it, take the lock (and empty it for overwrite)."""
        _check_not_input(self.path, self.inputs, self.argument, folder=True)
        pid = _held_by_other(self.lock_path)
        if pid is not None:
            self._refuse_busy(pid)
        self._check_contents()  # before anything is created: a refusal writes nothing
        self._created = not self.path.exists()
        self.path.mkdir(parents=True, exist_ok=True)
        self._fd = self._acquire()
        try:
            self._check_contents()  # again, under the lock
            if self.overwrite:
                self._empty()
                self.resuming = False
        except BaseException:
            self._release(remove_empty=True)
            raise
        return self

    def _empty(self) -> None:
        """Delete everything in the folder but the lock file."""
        for name in _contents(self.path):
            entry = self.path / name
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()

    def _release(self, *, remove_empty: bool) -> None:
        """Remove the lock file (under the lock), unlock, and drop a folder we left empty."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.lock_path)
        if remove_empty and self._created and not _contents(self.path):
            with contextlib.suppress(OSError):
                self.path.rmdir()
        fd, self._fd = self._fd, None
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        """Release the lock; progress is never deleted."""
        self._release(remove_empty=exc_type is not None)


class Interrupted(BaseException):
    """SIGINT/SIGTERM during a long run: progress so far is kept.

    A ``BaseException``, as ``KeyboardInterrupt`` is: the handlers that keep a step or a
    candidate going when its physics fails (``except Exception``) must not swallow it.  They
    did while it was an ``Exception``: a signal that arrived inside ``env.step`` was taken for
    a diverged simulator and the run went on.

    Attributes:
        signum: the signal received.
        exit_code: ``128 + signum``: 130 for SIGINT, 143 for SIGTERM.
        hint: how to continue the run (for example the command with ``--resume``).
    """

    def __init__(self, signum: int, hint: str) -> None:
        self.signum = int(signum)
        self.exit_code = 128 + self.signum
        self.hint = hint
        super().__init__(f"interrupted by {signal.Signals(self.signum).name}: {hint}")


@contextlib.contextmanager
def interruptible(hint: str) -> Iterator[None]:
    """Run the ``with`` block so that SIGINT and SIGTERM raise :class:`Interrupted`.

    In the main thread the two handlers are installed for the block and the
    previous ones restored after it; elsewhere (signals reach only the main
    thread) nothing is installed.  A ``KeyboardInterrupt`` raised in the block
    becomes :class:`Interrupted` too.  ``hint`` says how to resume and is
    carried by the exception.
    """
    def handler(signum: int, frame: FrameType | None) -> Any:
        raise Interrupted(signum, hint)

    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for wanted in (signal.SIGINT, signal.SIGTERM):
            previous[wanted] = signal.signal(wanted, handler)
    try:
        yield
    except KeyboardInterrupt:
        raise Interrupted(signal.SIGINT, hint) from None
    finally:
        for installed, old in previous.items():
            signal.signal(installed, old)
