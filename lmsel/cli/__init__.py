"""The lmsel command line: one module per command, assembled into one parser here.

Each command module (``lmsel.cli.evaluate`` ...) has its ``NAME``, ``add_parser(subparsers)``
and ``run(args) -> int``; ``lmsel.cli.common`` holds the parser class, shared options and
config helpers, ``lmsel.cli.output`` the tables and JSON output.

A user's mistake (a bad value, a missing or malformed file) is reported on one line as
``lmsel: error: ...`` with exit status 2 and no traceback.
"""

from __future__ import annotations

import argparse
import errno
import os
import signal
import sys
import threading
import warnings

from lmsel import __version__
from lmsel.cli import (  # _threads first: it must run before anything loads numpy
    _threads,  # noqa: F401
    compress,
    config,
    evaluate,
    export,
    realdata,
    reproduce,
    simulate,
    train,
    verify,
)
from lmsel.cli.common import Parser, Terminated, check_worker_environment, resolve_engine
from lmsel.errors import UserError, clipped

# The longest error line's message: a value is quoted by its start (errors.shown), and a
# message still longer keeps its beginning (what) and its end (why), not 100 KB of input.
MESSAGE_LIMIT = 900

# The commands in the order `lmsel --help` lists them.
COMMANDS = (evaluate, train, compress, simulate, export, verify, realdata, reproduce, config)


def build_parser() -> argparse.ArgumentParser:
    """The lmsel parser: --version and one subcommand per module of COMMANDS."""
    parser = Parser(
        prog="lmsel", description="Learned landmark selection for fixed-capacity UKF-SLAM."
    )
    parser.add_argument("--version", action="version", version=f"lmsel {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(subparsers)
    return parser


class _Stdout:
    """sys.stdout while a command runs: a failed write (stdout on a full disk, /dev/full) is
    a UserError naming standard output, not a traceback; a character the stream's encoding
    cannot hold (a path of non-UTF-8 bytes, under a strict UTF-8 locale) is written escaped
    rather than failing after the work is done."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text: str) -> int:
        if self._stream is None:  # started with stdout closed (`lmsel config >&-`)
            raise StdoutError(OSError(errno.EBADF, "it is closed"))
        try:
            try:
                return self._stream.write(text)
            except UnicodeEncodeError:
                encoding = getattr(self._stream, "encoding", None) or "utf-8"
                safe = text.encode(encoding, "backslashreplace").decode(encoding)
                return self._stream.write(safe)
        except OSError as exc:
            raise StdoutError(exc) from None

    def flush(self) -> None:
        if self._stream is None:
            return
        try:
            self._stream.flush()
        except OSError as exc:
            raise StdoutError(exc) from None

    def __getattr__(self, name):
        return getattr(self._stream, name)


class StdoutError(UserError):
    def __init__(self, exc: OSError):
        super().__init__(f"standard output: cannot write ({exc.strerror or exc})")


def _discard_stdout() -> None:
    """After a failed write to the process's stdout, what is still buffered goes nowhere, so
    that the interpreter's flush at exit adds no second error line."""
    stream = sys.__stdout__
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit status: 2 for a user error, 130 when interrupted (Ctrl-C),
    143 when terminated (SIGTERM, handled like Ctrl-C: outputs stay whole, pieces are kept).

    The parsed namespace also carries ``argv``, the command's words (``sys.argv[1:]`` when
    None), which ``lmsel reproduce`` records; it is set before parsing, never after.

    A user error is exactly one line on stderr: warnings raised while the command ran are
    held back, dropped if it fails with a UserError (the error is what the user must read),
    and shown at the end if it succeeds.
    """
    words = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if words and words[0].startswith("-") and words[0] not in ("-h", "--help", "--version"):
        # argparse would say a command is missing, not which option it did not know
        parser.error(f"unrecognized option {words[0]} (options come after the command)")
    args = parser.parse_args(words, namespace=argparse.Namespace(argv=words))
    handlers = {command.NAME: command.run for command in COMMANDS}
    _ENDING.clear()
    previous = _handle_signals()
    stdout, sys.stdout = sys.stdout, _Stdout(sys.stdout)
    try:
        with warnings.catch_warnings(record=True) as held:
            try:
                if stdout is None:  # every command prints: refuse before any work
                    raise StdoutError(OSError(errno.EBADF, "it is closed"))
                resolve_engine(args)
                if getattr(args, "jobs", 1) > 1:
                    check_worker_environment(os.environ)
                code = handlers[args.command](args)
                sys.stdout.flush()
            except UserError as exc:
                if isinstance(exc, StdoutError) and stdout is sys.__stdout__:
                    _discard_stdout()
                message = " ".join(str(exc).split()) or type(exc).__name__
                if len(message) > MESSAGE_LIMIT:  # a value quoted whole somewhere: its ends
                    message = f"{message[:580]} ... {message[-300:]}"
                print(f"lmsel: error: {message}", file=sys.stderr)
                return 2
            except OSError as exc:
                if exc.errno != errno.ENAMETOOLONG:
                    raise
                # a path the file system cannot hold, met wherever a command first looks at
                # it (an input's or an output's checks, before anything is written)
                name = clipped(os.fsdecode(exc.filename or ""), 120)
                print(f"lmsel: error: {name}: file name too long (a folder or file name over "
                      "the file system's limit, 255 bytes on most)", file=sys.stderr)  # fmt: skip
                return 2
        for warning in held:
            warnings.showwarning(
                warning.message, warning.category, warning.filename, warning.lineno
            )
        return code
    except Terminated:
        print("lmsel: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("lmsel: interrupted", file=sys.stderr)
        return 130
    finally:
        sys.stdout = stdout
        for number, handler in previous.items():  # None: a handler set outside Python
            signal.signal(number, signal.SIG_DFL if handler is None else handler)


# Set from a Ctrl-C or SIGTERM until the next main(): the command is ending.
_ENDING = threading.Event()


def _raise_terminated(signum, frame):
    _quiet_threads()
    raise Terminated()


def _raise_interrupted(signum, frame):
    _quiet_threads()
    raise KeyboardInterrupt


def _quiet_threads() -> None:
    """From a Ctrl-C or SIGTERM on, an exception in another thread prints nothing: the command
    ends in its one line. Such a thread is tearing down with it; loky's executor manager races
    its own shutdown (a KeyError in add_call_item_to_queue, about 1 interruption in 20 as
    the workers start; the race of CPython issue 125886). Before, the hook passes through."""
    _ENDING.set()
    if getattr(threading.excepthook, "lmsel_quiet", False):
        return
    passed = threading.excepthook

    def hook(args) -> None:
        if not _ENDING.is_set():
            passed(args)

    hook.lmsel_quiet = True
    threading.excepthook = hook


def _handle_signals() -> dict:
    """Install the SIGTERM and SIGINT handlers (main thread only); the previous handlers.
    SIGINT's only over Python's default: one ignored (a background job's) stays ignored."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    try:
        previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, _raise_terminated)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, _raise_interrupted)
    except (ValueError, OSError):  # pragma: no cover - not the main interpreter
        pass
    return previous
