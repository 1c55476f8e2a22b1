"""Small file helpers shared by every command line and writer.

* :func:`atomic_write` and friends write to a temporary file beside the target
  and rename it over the target, so that readers never see a half-written file.
  They never replace a FIFO, a device or a directory with a regular file, and
  write *through* a symlink (to the file it names) rather than over it.
* :func:`check_output_path` validates an output path (a file or a folder)
  before any work is done, so that a bad ``--out`` costs one line and exit
  status 2 instead of a traceback after the run.
* :func:`read_bounded_bytes`, :func:`load_json_file` and friends read our own
  files within a size and nesting bound, turning every failure (missing,
  a directory, too large, not UTF-8, invalid or too deeply nested JSON) into
  the format's own error naming the file.
* :func:`staged_output_dir` collects a command's output files in a hidden
  sibling folder and moves them into place only when the command succeeds, so
  that an error exit leaves no output at all.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import math
import os
import shutil
import stat
import struct
import sys
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Collection, Iterator, Mapping
from os import PathLike
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from alice_gym.core.errors import ConfigurationError, choices_text

if TYPE_CHECKING:
    from alice_gym.core.errors import InputError

__all__ = [
    "atomic_write_text",
    "atomic_write_bytes",
    "atomic_write",
    "check_output_path",
    "check_out",
    "staged_output_dir",
    "parse_json_object",
    "read_bounded_bytes",
    "parse_json_text",
    "parse_json_bytes",
    "load_json_file",
    "read_npz",
    "MAX_JSON_DEPTH",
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
    try:
        link = target.is_symlink()
    except OSError:  # e.g. a name too long: reported by the caller's os.stat
        return target
    if link:
        return Path(os.path.realpath(target))
    return target


#: the longest file name kept in a temporary name (bytes), so that
#: ``.NAME.XXXXXXXX.staging`` fits the 255-byte name limit of common file systems
_TEMP_NAME_BYTES = 100


def _temp_prefix(name: str) -> str:
    """``.NAME.`` for a temporary file or folder beside ``NAME`` (long names shortened)."""
    short = name.encode("utf-8", "surrogateescape")[:_TEMP_NAME_BYTES]
    return f".{short.decode('utf-8', 'ignore')}."


def atomic_write(path: str | PathLike[str], writer: Callable[[IO[bytes]], None]) -> None:
    """Call ``writer`` on a temporary file beside ``path`` and rename it over ``path``.

    Readers never see a half-written file, and an exception inside ``writer``
    leaves any existing file at ``path`` untouched.  A symlink at ``path`` is
    written through (its target is replaced, the link stays); a directory,
    FIFO, device or socket at ``path`` raises
    :class:`~alice_gym.core.errors.ConfigurationError` and is left as it is.
    """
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
    fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(target.name), suffix=".tmp", dir=directory)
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
    try:
        scratch = tempfile.mkdtemp(prefix=".alice-gym-probe-", dir=directory)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigurationError(
            f"cannot write to {shown!r}: cannot create files in {str(directory)!r} ({reason})",
            argument=argument,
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
    if path is None or str(path).strip() == "":
        raise ConfigurationError("is an empty path; give a file or folder name", argument=argument)
    shown = str(path)
    if kind == "file" and (shown.endswith(("/", os.sep)) or os.path.basename(shown) in (".", "..")):
        # Path() would drop the slash (or '.') and name the parent: never write there
        raise ConfigurationError(f"{shown!r} names a folder; expected a file name",
                                 argument=argument)
    target = _resolve_target(Path(path))  # a symlink is checked as what it names
    try:
        mode: int | None = os.stat(target).st_mode
    except FileNotFoundError:
        mode = None
    except NotADirectoryError:
        mode = None  # a parent is a file: reported below
    except OSError as exc:
        if exc.errno == errno.ENAMETOOLONG:
            brief = shown if len(shown) <= 60 else f"{shown[:40]}...{shown[-12:]}"
            raise ConfigurationError(
                f"cannot use {brief!r} ({len(shown)} characters): a name in it is longer than "
                "the file system allows", argument=argument) from None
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


def check_out(path: str | PathLike[str] | None, *, kind: Literal["file", "dir"] = "file",
              suffixes: Collection[str] | None = None, argument: str = "--out") -> Path:
    """Check a command's output path before any work (:func:`check_output_path`).

    Also rejects a dangling symlink where a folder is expected (it could be
    neither created nor written into).
    """
    checked = check_output_path(path, argument=argument, kind=kind, suffixes=suffixes)
    if kind == "dir" and checked.is_symlink() and not checked.exists():
        raise ConfigurationError(f"{str(path)!r} is a dangling symlink; expected a directory",
                                 argument=argument)
    return checked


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
    target = _resolve_target(check_output_path(path, argument=argument, kind="dir"))
    parent = target.parent if str(target.parent) else Path(".")  # beside the real folder
    parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=_temp_prefix(target.name), suffix=".staging", dir=parent))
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

    Raises :class:`~alice_gym.core.errors.ConfigurationError` naming ``argument`` for
    invalid JSON or anything but an object.
    """
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigurationError(f"not valid JSON: {exc.msg}", argument=argument) from exc
    except RecursionError as exc:
        raise ConfigurationError("not valid JSON: nested too deeply", argument=argument) from exc
    except ValueError as exc:  # an integer beyond sys.get_int_max_str_digits
        raise ConfigurationError(f"not valid JSON here: an integer of more than "
                                 f"{sys.get_int_max_str_digits()} digits", argument=argument
                                 ) from exc
    if not isinstance(value, dict):
        raise ConfigurationError("must be a JSON object", argument=argument)
    return value


# --------------------------------------------------------------- bounded readers

#: The deepest nesting of JSON arrays and objects that :func:`parse_json_text`
#: accepts.  Our own files nest at most 7 deep (a library's free-form
#: ``key_config`` may add a few levels); a deeper document is rejected before it
#: is parsed, so that it cannot exhaust the interpreter's stack.
MAX_JSON_DEPTH = 64

_JSON_MARKS = np.zeros(256, dtype=bool)
_JSON_MARKS[[34, 91, 93, 123, 125]] = True  # " [ ] { }
_ZIP_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")
_NPY_MAGIC = b"\x93NUMPY"
_CHUNK = 1 << 20  # read() allocates its whole request first: keep it small
# everything a corrupt zip archive or .npy header can raise from zipfile and numpy
_NPZ_FAILURES = (
    zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, struct.error, OSError, EOFError,
    ValueError, KeyError, IndexError, TypeError, OverflowError, NotImplementedError,
    RuntimeError, SyntaxError, UnicodeDecodeError,
)  # fmt: skip


def _size_text(n: int) -> str:
    for unit, size in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.4g} {unit}"
    return f"{n} bytes"


def read_bounded_bytes(
    path: str | PathLike[str], *, max_bytes: int, error: type[InputError], what: str = "file"
) -> bytes:
    """Read at most ``max_bytes`` bytes of the file at ``path``.

    Works for regular files and for streams such as ``/dev/stdin`` (read once).

    Raises:
        error: (``path=path``) if the file does not exist, is a directory, cannot
            be read, or holds more than ``max_bytes`` bytes (an unbounded stream
            such as ``/dev/zero`` is stopped after ``max_bytes + 1`` bytes).
    """
    shown = os.fspath(path)
    if shown == "":
        raise error(f"empty path: give the name of a {what}", path="")
    try:
        if os.path.isdir(path):
            raise error(f"is a directory; expected a {what}", path=path)
        with open(path, "rb") as handle:
            parts: list[bytes] = []
            total = 0
            while total <= max_bytes:
                chunk = handle.read(min(_CHUNK, max_bytes + 1 - total))
                if not chunk:
                    break
                parts.append(chunk)
                total += len(chunk)
    except FileNotFoundError:
        raise error("no such file", path=path) from None
    except IsADirectoryError:
        raise error(f"is a directory; expected a {what}", path=path) from None
    except OSError as exc:
        raise error(f"cannot read: {exc.strerror or type(exc).__name__}", path=path) from None
    if total > max_bytes:
        raise error(
            f"is larger than the {_size_text(max_bytes)} limit of a {what}", path=path
        )
    return b"".join(parts)


def _json_depth(text: str) -> int:
    """The deepest nesting of ``[``/``{`` outside strings (linear time, vectorised).

    Escapes are removed first (``\\\\`` pairs, then ``\\"``), so that every
    remaining quote opens or closes a string.
    """
    if "\\" in text:
        text = text.replace("\\\\", "").replace('\\"', "")
    raw = np.frombuffer(text.encode("utf-8", "replace"), dtype=np.uint8)
    marks = raw[_JSON_MARKS[raw]]
    quotes = marks == 34
    inside = np.logical_xor.accumulate(quotes) ^ quotes  # after an odd number of quotes
    brackets = marks[~quotes & ~inside]
    if brackets.size == 0:
        return 0
    steps = np.where((brackets == 91) | (brackets == 123), 1, -1)
    return int(np.cumsum(steps, dtype=np.int64).max())


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number (non-finite values are not allowed)")


def parse_json_text(
    text: str,
    *,
    error: type[InputError],
    path: str | PathLike[str],
    what: str = "JSON file",
    max_depth: int = MAX_JSON_DEPTH,
) -> Any:
    """Parse one of our JSON documents, with every failure as ``error`` naming ``path``.

    Unlike :func:`json.loads`, ``NaN`` and ``Infinity`` are rejected (our files
    are written with ``allow_nan=False``) and nesting deeper than ``max_depth``
    is an error (not a :class:`RecursionError`).

    Raises:
        error: (``path=path``, with the line where known) for an empty
            document, invalid JSON, non-finite constants, an integer too long
            to convert, or nesting deeper than ``max_depth``.
    """
    if not text.strip():
        raise error(f"is empty; expected a {what}", path=path)
    depth = _json_depth(text)
    if depth > max_depth:
        raise error(
            f"invalid {what}: nested {depth} deep, more than the limit of {max_depth}", path=path
        )
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise error(f"invalid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    except RecursionError:
        raise error(f"invalid {what}: nested too deeply", path=path) from None
    except ValueError as exc:  # parse_constant, or an integer beyond sys.get_int_max_str_digits
        raise error(f"invalid JSON: {str(exc):.200}", path=path) from None


def parse_json_bytes(
    data: bytes,
    *,
    error: type[InputError],
    path: str | PathLike[str],
    what: str = "JSON file",
    max_depth: int = MAX_JSON_DEPTH,
) -> Any:
    """Decode UTF-8 ``data`` and parse it with :func:`parse_json_text`.

    A zip archive (such as an ``.npz`` file) or a ``.npy`` array file is named
    as what it is rather than reported as invalid JSON.
    """
    if data.startswith(_ZIP_MAGICS):
        raise error(f"is a zip archive (an .npz file?), not a {what}", path=path)
    if data.startswith(_NPY_MAGIC):
        raise error(f"is a numpy .npy array file, not a {what}", path=path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(
            f"is not UTF-8 text (byte {exc.start} is 0x{data[exc.start]:02x}); expected a {what}",
            path=path,
        ) from None
    return parse_json_text(text, error=error, path=path, what=what, max_depth=max_depth)


def load_json_file(
    path: str | PathLike[str],
    *,
    error: type[InputError],
    max_bytes: int,
    what: str = "JSON file",
    max_depth: int = MAX_JSON_DEPTH,
) -> Any:
    """Read (at most ``max_bytes``) and parse the JSON file at ``path``.

    See :func:`read_bounded_bytes` and :func:`parse_json_bytes`; every failure
    is ``error`` naming ``path``.
    """
    data = read_bounded_bytes(path, max_bytes=max_bytes, error=error, what=what)
    return parse_json_bytes(data, error=error, path=path, what=what, max_depth=max_depth)


def _npz_kind(data: bytes, what: str) -> str | None:
    """Why ``data`` is not a zip archive, or ``None`` if it looks like one."""
    if not data:
        return f"is empty; expected an {what}"
    if data.startswith(_ZIP_MAGICS):
        return None
    if data.startswith(_NPY_MAGIC):
        return f"is a single numpy .npy array (renamed?), not an {what} (a zip archive of arrays)"
    if data.lstrip()[:1] in (b"{", b"["):
        return f"is a JSON document (a .json file renamed?), not an {what}"
    return f"is not an {what} (not a zip archive)"


def _read_npy_member(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, kinds: str, budget: int
) -> tuple[NDArray[Any], str | None]:
    """One ``.npy`` member: its header is checked against ``kinds`` and ``budget`` first."""
    name = info.filename
    with archive.open(info) as handle:
        try:
            version = np.lib.format.read_magic(handle)
            if version not in ((1, 0), (2, 0)):
                return np.empty(0), f"member {name!r}: unsupported .npy format version {version}"
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)  # fmt: skip
            shape, fortran, dtype = read_header(handle)
        except zipfile.BadZipFile:
            raise
        except Exception as exc:  # numpy parses the header text: any failure is a bad header
            return np.empty(0), f"member {name!r}: unreadable .npy header ({str(exc):.120})"
        if dtype.hasobject or dtype.kind not in kinds or dtype.itemsize == 0:
            return np.empty(0), f"member {name!r}: dtype {dtype.str!r} is not allowed here"
        if any(int(n) < 0 for n in shape):
            return np.empty(0), f"member {name!r}: negative shape {tuple(shape)} in its header"
        count = math.prod(int(n) for n in shape)
        nbytes = count * dtype.itemsize
        if nbytes > budget:
            return np.empty(0), (
                f"member {name!r} declares shape {tuple(shape)} {dtype} "
                f"({_size_text(nbytes)}), more than the {_size_text(budget)} left of the limit"
            )
        header = handle.tell()
        if info.file_size != header + nbytes:
            return np.empty(0), (
                f"member {name!r} holds {info.file_size} bytes, but its header declares "
                f"{header + nbytes} (shape {tuple(shape)} {dtype})"
            )
        data = handle.read(nbytes)
        if len(data) != nbytes:
            return np.empty(0), f"member {name!r} is truncated"
    array = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")
    return array, None


def read_npz(
    path: str | PathLike[str],
    *,
    kinds: Mapping[str, str],
    max_bytes: int,
    error: type[InputError],
    what: str = ".npz file",
) -> dict[str, NDArray[Any]]:
    """Read a numpy ``.npz`` archive within a size bound, never unpickling anything.

    The archive must hold exactly the arrays named in ``kinds`` (each stored as
    ``NAME.npy``), each of a dtype whose kind is one of the letters
    ``kinds[NAME]`` (e.g. ``"f"`` or ``"U"``; object dtypes are never allowed).
    Before any array data is read, the file's size, the members' declared
    uncompressed sizes and every ``.npy`` header (shape and dtype) are checked
    against ``max_bytes`` (the most bytes of the file and, separately, of all
    arrays together), so a header that claims a huge shape or a zip bomb costs
    nothing.

    Raises:
        error: (``path=path``) for a missing, unreadable, empty or oversized
            file, a file that is not a zip archive (a renamed ``.npy`` or JSON
            file is named as such), other or repeated members, a disallowed
            dtype, a header that disagrees with the member's size, or a
            corrupt or truncated archive.
    """
    data = read_bounded_bytes(path, max_bytes=max_bytes, error=error, what=what)
    reason = _npz_kind(data, what)
    if reason is not None:
        raise error(reason, path=path)
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            infos = archive.infolist()
            names = [i.filename for i in infos]
            wanted = {f"{n}.npy": n for n in kinds}
            if sorted(names) != sorted(wanted):
                raise error(
                    f"holds arrays {sorted(n.removesuffix('.npy') for n in names)}, "
                    f"expected {sorted(kinds)}",
                    path=path,
                )
            declared = sum(i.file_size for i in infos)
            if declared > max_bytes:
                raise error(
                    f"declares {_size_text(declared)} of uncompressed arrays, more than the "
                    f"{_size_text(max_bytes)} limit",
                    path=path,
                )
            out: dict[str, NDArray[Any]] = {}
            budget = max_bytes
            for info in infos:
                key = wanted[info.filename]
                array, problem = _read_npy_member(archive, info, kinds[key], budget)
                if problem is not None:
                    raise error(problem, path=path)
                budget -= array.nbytes
                out[key] = array
            return out
    except error:
        raise
    except _NPZ_FAILURES as exc:
        raise error(
            f"corrupt or truncated {what} ({type(exc).__name__}: {str(exc):.200})", path=path
        ) from None
