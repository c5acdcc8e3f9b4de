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
    from lmsel.cli.common import command_inputs, input_file
    from lmsel.config import Config, load, to_toml
    from lmsel.io import output_file, write_text

    output_file(args.out, "--out", command_inputs(args))
    config_file = input_file(args.config, "--config")
    text = to_toml(load(config_file) if config_file is not None else Config())
    if args.out is not None:
        write_text(args.out, text)
    else:
        sys.stdout.write(text)
    return 0
