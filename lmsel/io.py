"""File input and output for what users hand in and keep.

Output never leaves a half-written file behind (temp file + rename), and never goes over
something that is not a regular file (a directory, a device such as /dev/full, a FIFO).
Paths are checked before any work is done: :func:`output_file` and :func:`output_dir` turn
every kind of wrong path into one-line :class:`~lmsel.errors.UserError` naming the flag.
Input: :func:`read_json` reads a JSON file whatever is wrong with it (missing, a directory,
not UTF-8, not JSON, the wrong type) into a value or one such error naming the file.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import signal
import stat
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from lmsel.errors import UserError, clipped


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def describe_mode(mode: int) -> str:
    """What a path of ``mode`` (``os.stat``'s st_mode) is, for a message: 'is a FIFO', ..."""
    if stat.S_ISDIR(mode):
        return "is a directory"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "is a device"
    if stat.S_ISFIFO(mode):
        return "is a FIFO"
    if stat.S_ISSOCK(mode):
        return "is a socket"
    if stat.S_ISREG(mode):
        return "is a file"
    return "is not a regular file"


# The longest file or folder name, where the file system does not say (POSIX's NAME_MAX of
# ext4, XFS, btrfs, tmpfs, APFS and NTFS alike).
NAME_MAX = 255


def check_names(path: Path, flag: str) -> None:
    """Refuse a path with a folder or file name longer than its file system holds, naming
    the flag: the checks below would meet it as an OSError, or a ``mkdir -p`` would create
    the folders before it and then fail."""
    for part in path.parts:
        size = len(os.fsencode(part))
        if size > NAME_MAX:
            shown = part if len(part) <= 40 else f"{part[:20]}...{part[-12:]}"
            raise UserError(f"{flag}: the name {shown!r} is {size} bytes long, over the "
                            f"{NAME_MAX} a file system holds (file name too long)")  # fmt: skip


def output_file(
    path: str | os.PathLike | None, flag: str, inputs: Iterable[str | os.PathLike] = ()
) -> Path | None:
    """Check that ``path`` can become a file: not empty, not an existing directory or other
    non-regular file, its folder an existing directory, and none of the command's
    ``inputs`` (files, or folders of files: a result written over the policy it evaluated
    would lose the policy). None (no such option) passes."""
    if path is None:
        return None
    if str(path).strip() == "":
        raise UserError(f"{flag}: the path is empty")
    if str(path).endswith(("/", os.sep)):  # Path() would drop the slash and write a file
        raise UserError(f"{flag} {path}: ends with a slash, so names a folder; a file goes here")
    path = Path(path)
    check_names(path, flag)
    _check_existing_output(path, f"{flag} {path}", _files_of(inputs))
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise UserError(f"{flag} {path}: directory {directory} does not exist")
    if not os.access(directory, os.W_OK):
        raise UserError(f"{flag} {path}: directory {directory} is not writable")
    return path


def output_tree(
    root: Path, names: Iterable[str], flag: str, inputs: Iterable[str | os.PathLike] = ()
) -> None:
    """Check, before any of them is written, that the files ``names`` (relative paths) can be
    written under ``root``: no folder on their way is a file, none of them is a directory or
    another non-regular file, and none is one of the command's ``inputs``. A command that
    writes a tree of files then fails before its first file, not halfway."""
    sources = list(_files_of(inputs))
    for name in names:
        path = root / name
        for folder in reversed(path.parents[: len(Path(name).parts) - 1]):
            if (folder.exists() or folder.is_symlink()) and not folder.is_dir():
                raise UserError(f"{flag} {root}: {folder} is a file, where a folder goes")
        _check_existing_output(path, f"{flag} {root}: {path}", sources)


def _check_existing_output(path: Path, where: str, sources: Iterable[Path]) -> None:
    """An output ``path`` that exists must be a regular file and none of ``sources`` (the
    command's input files); ``where`` begins each message."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise UserError(f"{where}: cannot use it ({exc.strerror})") from None
    if not stat.S_ISREG(mode):
        raise UserError(f"{where}: {describe_mode(mode)}, expected a file")
    for source in sources:
        if os.path.samefile(path, source):
            raise UserError(f"{where}: is an input of this command ({source})")


def _files_of(inputs: Iterable[str | os.PathLike]):
    """The regular files among ``inputs`` and inside the folders among them."""
    for source in map(Path, inputs):
        if source.is_dir():
            yield from (p for p in sorted(source.rglob("*")) if p.is_file())
        elif source.is_file():
            yield source


def input_folder(path: str | os.PathLike | None, flag: str, what: str) -> Path | None:
    """Check that ``path`` (of option ``flag``) is an existing folder; ``what`` says what it
    should hold, for the message. None passes."""
    if path is None:
        return None
    if str(path).strip() == "":
        raise UserError(f"{flag}: the path is empty")
    path = Path(path)
    check_names(path, flag)
    check_folder(path, f"{flag} {path}", f"a folder of {what}")
    return path


def check_folder(path: Path, where: str, what: str, error=UserError) -> None:
    """``error("WHERE: ...")`` unless ``path`` is an existing folder; ``what`` is what it
    should be ("a run folder"), for the message."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise error(f"{where}: no such folder") from None
    except OSError as exc:
        raise error(f"{where}: cannot read it ({exc.strerror})") from None
    if not stat.S_ISDIR(mode):
        raise error(f"{where}: {describe_mode(mode)}, expected {what}")


def output_dir(path: str | os.PathLike | None, flag: str) -> Path | None:
    """Check that ``path`` is or can become a directory: not empty, not an existing file,
    its nearest existing ancestor a writable directory. None passes."""
    if path is None:
        return None
    if str(path).strip() == "":
        raise UserError(f"{flag}: the path is empty")
    path = Path(path)
    check_names(path, flag)
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            kind = "is a broken link" if not path.exists() else "exists and is not a directory"
            raise UserError(f"{flag} {path}: {kind}")
        if not os.access(path, os.W_OK | os.X_OK):
            raise UserError(f"{flag} {path}: directory is not writable")
        return path
    ancestor = path.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UserError(f"{flag} {path}: {ancestor} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise UserError(f"{flag} {path}: cannot create it in {ancestor} (not writable)")
    return path


def make_dir(path: Path, flag: str = "--out") -> Path:
    """``mkdir -p`` whose failure (a file in the way, no permission, a name too long) is one
    line, and leaves none of the folders it made on the way."""
    output_dir(path, flag)
    missing = [folder for folder in (path, *path.parents) if not os.path.lexists(folder)]
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        for folder in missing:  # deepest first
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise UserError(f"{flag} {path}: cannot create it ({exc.strerror})") from None
    return path


STAGE_PREFIX = ".lmsel-partial-"


@contextlib.contextmanager
def staged_folder(path: Path, flag: str = "--out"):
    """A hidden folder inside ``path`` for a command's files, moved into ``path`` together
    when the block succeeds and removed when it does not (a refusal found only by running,
    Ctrl-C, SIGTERM): an interrupted command leaves none of its files, not some of them,
    which a later command would read as the whole result. ``path`` is held meanwhile
    (:func:`folder_held`), so a stage that is there already is a killed run's (SIGKILL
    leaves it): removed."""
    with folder_held(Path(path), flag):
        for left in Path(path).glob(f"{STAGE_PREFIX}*"):
            if left.is_dir() and not left.is_symlink():
                shutil.rmtree(left, ignore_errors=True)
        stage = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=path))
        try:
            yield stage
            with signals_deferred():  # all moved, or none: Ctrl-C waits for the last
                for item in sorted(stage.iterdir()):
                    os.replace(item, Path(path) / item.name)
        finally:
            shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def folder_held(path: Path, flag: str = "--out"):
    """An exclusive hold on the folder ``path`` (an advisory flock on the folder itself, no
    file made in it) while the block runs: a second command that takes the hold on the same
    folder (train, compress, export) is refused in one line, instead of both succeeding over
    each other's files. The lock belongs to the open folder, so a process forked inside the
    block holds it too, as long as it lives: the block's own helpers are spawned. Where flock
    does not exist (Windows), no hold is taken."""
    try:
        import fcntl
    except ImportError:
        yield path
        return
    try:
        handle = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError as exc:
        raise UserError(f"{flag} {path}: cannot open it ({exc.strerror})") from None
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserError(
                f"{flag} {path}: another lmsel command is writing it now; wait for it to "
                "finish, or choose another folder"
            ) from None
        except OSError:  # a file system without locks (some network ones): no hold
            pass
        yield path
    finally:
        os.close(handle)  # releases the lock


@contextlib.contextmanager
def folder_for_results(path: Path, flag: str = "--out"):
    """:func:`make_dir` for a command's results. If the block fails (a refusal found only by
    running, Ctrl-C) and the folder was made here and is still empty, it is removed: an empty
    folder left behind would be the user's next time. One the user made stays."""
    path = Path(path)
    created = not path.exists()
    make_dir(path, flag)
    try:
        yield path
    except BaseException:
        if created and path.is_dir() and not any(path.iterdir()):
            path.rmdir()
        raise


@contextlib.contextmanager
def signals_deferred():
    """Ctrl-C and SIGTERM wait until the block is done: a tree of files written inside it
    (an export) is all old or all new, never half of each. The block must be short (it
    writes files already made). The handlers are swapped for ones that note the signal,
    which is raised again, to the restored handlers, at the end (a blocked signal mask would
    not do: another thread of the process may take the signal). Outside the main thread,
    where handlers cannot be set, the block runs as it is."""
    received: list[int] = []

    def note(signum, frame) -> None:
        received.append(signum)

    try:
        previous = {s: signal.signal(s, note) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for number, handler in previous.items():  # None: a handler set outside Python
            signal.signal(number, signal.SIG_DFL if handler is None else handler)
        for number in dict.fromkeys(received):
            signal.raise_signal(number)


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it into place.

    A crash or an error leaves the previous file (if any) untouched. A path that exists and
    is not a regular file (a directory, /dev/full) is refused: the rename would replace it.
    """
    return atomic_write_all([(path, write)])[0]


def atomic_write_all(items: Iterable[tuple[str | Path, Callable[[Path], None]]]) -> list[Path]:
    """:func:`atomic_write` for a tree of files (path, write) that must change together:
    every file is written to its temporary beside it first, and only when all are written
    whole (a full disk fails here) are they renamed into place, Ctrl-C and SIGTERM held
    until the last. A failure before the renames leaves every previous file as it was."""
    staged: list[tuple[Path, Path]] = []
    try:
        for path, write in items:
            path = Path(path)
            staged.append((_staged(path, write), path))
        with signals_deferred():  # a Ctrl-C between two renames would leave old beside new
            for index, (tmp, path) in enumerate(staged):
                try:
                    os.replace(tmp, path)
                except OSError as exc:
                    raise UserError(f"{path}: cannot write it ({exc.strerror or exc})") from None
                staged[index] = (path, path)  # in place: nothing to remove
    except BaseException:
        for tmp, path in staged:
            if tmp != path:
                tmp.unlink(missing_ok=True)
        raise
    return [path for _, path in staged]


def _staged(path: Path, write: Callable[[Path], None]) -> Path:
    """``write(tmp)`` on a new temporary file beside ``path``, flushed to disk; the file."""
    if str(path).strip() == "":
        raise UserError("output path is empty")
    try:
        mode = os.stat(path).st_mode
    except OSError:
        mode = None
    if mode is not None and not stat.S_ISREG(mode):
        raise UserError(f"{path}: {describe_mode(mode)}, expected a file")
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise UserError(f"{path}: directory {directory} does not exist")
    try:
        handle, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise UserError(f"{path}: cannot write in {directory} ({exc.strerror})") from None
    os.close(handle)
    tmp = Path(tmp_name)
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; a result file is an ordinary file
    try:
        try:
            write(tmp)
            with open(tmp, "rb") as flushed:
                os.fsync(flushed.fileno())
        except OSError as exc:
            raise UserError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return tmp


def text_writer(text: str) -> Callable[[Path], None]:
    """The ``write(tmp)`` of :func:`atomic_write` and :func:`atomic_write_all` for UTF-8
    text."""
    return lambda tmp: tmp.write_text(text, encoding="utf-8")


def write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, text_writer(text))


def json_writer(data: Any) -> Callable[[Path], None]:
    """:func:`text_writer` of ``data`` as lmsel writes JSON files."""
    return text_writer(json.dumps(data, indent=2, sort_keys=False) + "\n")


def write_json(path: str | Path, data: Any) -> Path:
    return atomic_write(path, json_writer(data))


# The largest file lmsel reads whole (manifests, compressed policies, id maps: kilobytes)
INPUT_LIMIT = 1 << 28


def read_input(path: str | Path, what: str, error=UserError) -> bytes:
    """The bytes of a small file a user hands in; a missing, non-regular (a FIFO would block
    the read for ever, /dev/zero would fill the memory) or oversized file is
    ``error("PATH: ...")`` on one line."""
    path = Path(path)
    try:
        status = os.stat(path)
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror})") from None
    if not stat.S_ISREG(status.st_mode):
        raise error(f"{path}: {describe_mode(status.st_mode)}, expected a {what}")
    if status.st_size > INPUT_LIMIT:
        raise error(
            f"{path}: {status.st_size:,} bytes, more than a {what} can be ({INPUT_LIMIT:,})"
        )
    try:
        return path.read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror})") from None


def read_npz(path: str | Path, names: Iterable[str] | None = None) -> dict[str, Any]:
    """The arrays ``names`` (every array when None) of an .npz a user hands in, never as
    pickles. Each member's header is read first and its declared size checked against the
    bytes the member holds, so that a header that claims 10^10 rows is refused before numpy
    allocates them; any other defect (a zip method or encryption zipfile cannot read, a
    corrupt stream, a missing array) raises ValueError with the reason."""
    import zipfile

    import numpy as np
    from numpy.lib import format as npy

    try:
        with zipfile.ZipFile(path) as archive:
            members = {info.filename: info for info in archive.infolist()}
            wanted = list(names) if names is not None else [
                name[:-4] for name in members if name.endswith(".npy")]  # fmt: skip
            arrays = {}
            for name in wanted:
                info = members.get(f"{name}.npy")
                if info is None:
                    raise ValueError(f"missing array {name!r}")
                with archive.open(info) as member:
                    version = npy.read_magic(member)
                    if version not in ((1, 0), (2, 0)):  # what numpy.savez writes
                        raise ValueError(f"array {name!r} is .npy format {version}")
                    read_header = (npy.read_array_header_1_0 if version == (1, 0)
                                   else npy.read_array_header_2_0)  # fmt: skip
                    shape, _, dtype = read_header(member)
                if dtype.hasobject:
                    raise ValueError(f"array {name!r} holds Python objects")
                declared = math.prod(shape) * dtype.itemsize
                if declared > info.file_size:
                    raise ValueError(f"array {name!r} claims {declared:,} bytes, its member "
                                     f"holds {info.file_size:,}")  # fmt: skip
                with archive.open(info) as member:
                    arrays[name] = np.array(npy.read_array(member, allow_pickle=False))
            return arrays
    except ValueError:
        raise
    except Exception as exc:  # BadZipFile, NotImplementedError, RuntimeError, zlib.error, ...
        raise ValueError(clipped(f"{type(exc).__name__}: {exc}")) from None


def read_json(path: str | Path, what: str = "JSON file", error=UserError) -> Any:
    """The parsed content of a JSON file; any problem is ``error("PATH: ...")`` on one line.

    Python's json reads NaN, Infinity and 1e999 as floats: callers validate their numbers
    (:func:`finite_json`).
    """
    path = Path(path)
    raw = read_input(path, what, error)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not valid JSON (not UTF-8 text at byte {exc.start})") from None
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except _DuplicateKey as exc:
        raise error(
            f"{path}: key {clipped(exc.args[0], 60)!r} appears twice in one object (JSON "
            "readers disagree on which one counts)"
        ) from None
    except (ValueError, RecursionError) as exc:
        raise error(f"{path}: not valid JSON ({clipped(exc)})") from None


class _DuplicateKey(ValueError):
    pass


def _unique_keys(pairs: list) -> dict:
    """A JSON object as a dict, refusing a key given twice: Python's json would keep the last
    silently, so a hand-edited file could say one thing and mean another."""
    result = {}
    for key, value in pairs:
        if key in result:
            raise _DuplicateKey(key)
        result[key] = value
    return result


def cache_dir() -> Path:
    """Where lmsel keeps what it can rebuild (compiled firmware, compiled templates):
    $LMSEL_CACHE, or ~/.cache/lmsel if it is unset or empty; absolute, as cffi compiles from a
    folder of its own, where a relative path would name another place. A leading ~ is
    expanded: a quoted LMSEL_CACHE='~/x' reaches us so, and meant no folder named ~."""
    given = os.environ.get("LMSEL_CACHE")
    return (Path(given).expanduser() if given else Path.home() / ".cache" / "lmsel").absolute()


_DECIMAL = re.compile(r"\s*[+-]?[0-9]+\s*", re.ASCII)


_DECIMAL_NUMBER = re.compile(
    r"\s*[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\s*|\s*[+-]?(?:inf|infinity|nan)\s*",
    re.ASCII | re.IGNORECASE,
)


def decimal_number(text: str) -> float:
    """``text`` as a float written in ASCII (digits, point, exponent; inf and nan spelt out),
    ValueError otherwise: float() also reads 1_0 and other scripts' digits, as int() does."""
    if not _DECIMAL_NUMBER.fullmatch(text):
        raise ValueError(f"not a decimal number: {text!r}")
    return float(text)


def decimal_integer(text: str) -> int:
    """``text`` as an integer written in ASCII decimal digits (a sign and surrounding blanks
    allowed); ValueError otherwise. Python's int() also reads 1_000 as 1000 and other
    scripts' digits (U+0661 as 1), which no command line or id file means."""
    if not _DECIMAL.fullmatch(text):
        raise ValueError(f"not a decimal integer: {text!r}")
    return int(text)


def same_json(first: Any, second: Any) -> bool:
    """Whether two parsed JSON values are equal with their types: Python's == takes 4.0 and
    true for 4 and 1, which a file whose schema says integer does not mean."""
    if type(first) is not type(second):
        return False
    if isinstance(first, dict):
        return first.keys() == second.keys() and all(same_json(first[k], second[k]) for k in first)
    if isinstance(first, list):
        return len(first) == len(second) and all(map(same_json, first, second))
    return first == second


def finite_number(value: Any) -> bool:
    """Whether ``value`` is a number (not a bool) with a finite float value. JSON and TOML
    read 1e999 as inf, and 9999...9 as an int of any size, which no float holds (math and
    numpy raise OverflowError on it)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def finite_json(value: Any) -> bool:
    """Whether every number in a parsed JSON value is finite (see :func:`finite_number`)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return finite_number(value)
    if isinstance(value, dict):
        return all(finite_json(v) for v in value.values())
    if isinstance(value, list):
        return all(finite_json(v) for v in value)
    return True
