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
from lmsel.errors import UserError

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
    previous = _handle_sigterm()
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
                print(f"lmsel: error: {message}", file=sys.stderr)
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
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _raise_terminated(signum, frame):
    raise Terminated()


def _handle_sigterm():
    """Install the SIGTERM handler (main thread only); the previous handler, or None."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    try:
        return signal.signal(signal.SIGTERM, _raise_terminated)
    except (ValueError, OSError):  # pragma: no cover - not the main interpreter
        return None
