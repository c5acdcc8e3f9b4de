"""``lmsel config``: print the resolved configuration as TOML."""

from __future__ import annotations

import argparse
import sys

NAME = "config"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The config command's options."""
    parser = subparsers.add_parser(NAME, help="print the resolved configuration as TOML")
    parser.add_argument("--config", metavar="FILE", help="TOML file overriding the defaults")
    parser.add_argument("--out", metavar="FILE.toml", help="write to a file instead of stdout")
    return parser


def run(args: argparse.Namespace) -> int:
    """The defaults with --config applied, as TOML on stdout or in --out."""
    from lmsel.config import Config, load, to_toml

    text = to_toml(load(args.config) if args.config else Config())
    if args.out:
        from lmsel.io import write_text

        write_text(args.out, text)
    else:
        sys.stdout.write(text)
    return 0
