"""The lmsel command line: one module per command, assembled into one parser here.

Each command module (``lmsel.cli.evaluate`` ...) has its ``NAME``, ``add_parser(subparsers)``
and ``run(args) -> int``; ``lmsel.cli.common`` holds the parser class, shared options and
config helpers, ``lmsel.cli.output`` the tables and JSON output.

A user's mistake (a bad value, a missing or malformed file) is reported on one line as
``lmsel: error: ...`` with exit status 2 and no traceback.
"""

from __future__ import annotations

import argparse
import sys

from lmsel import __version__
from lmsel.cli import (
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
from lmsel.cli.common import Parser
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


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit status, 2 for a user error, 130 when interrupted.

    The parsed namespace also carries ``argv``, the command's words (``sys.argv[1:]`` when
    None), which ``lmsel reproduce`` records; it is set before parsing, never after.
    """
    words = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(words, namespace=argparse.Namespace(argv=words))
    handlers = {command.NAME: command.run for command in COMMANDS}
    try:
        return handlers[args.command](args)
    except UserError as exc:
        print(f"lmsel: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lmsel: interrupted", file=sys.stderr)
        return 130
