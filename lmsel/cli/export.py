"""``lmsel export``: generate the firmware, C headers and sources."""

from __future__ import annotations

import argparse

from lmsel.cli.common import add_firmware, firmware_spec

NAME = "export"

# The code generation backends --target accepts, and the one it defaults to. This is the
# one place that knows them: add_target parses the name, generator() maps it to code.
TARGETS = ("c",)
DEFAULT_TARGET = "c"


def add_target(parser: argparse.ArgumentParser) -> None:
    """--target: the code generation backend, one of TARGETS."""
    parser.add_argument(
        "--target", choices=TARGETS, default=DEFAULT_TARGET, help="code generation backend"
    )


def generator(target: str):
    """The function that writes a --target's files: ``write(spec, out) -> list of paths``."""
    if target == "c":
        from lmsel.codegen.generate import write_c

        return write_c
    raise ValueError(f"no generator for target {target!r}")  # add_target refuses the rest


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The export command's options."""
    parser = subparsers.add_parser(NAME, help="generate the firmware: C headers and sources")
    add_target(parser)
    add_firmware(parser)
    parser.add_argument("--out", default="lmsel-firmware", metavar="DIR", help="output directory")
    return parser


def run(args: argparse.Namespace) -> int:
    """Write the firmware of the requested policy and scenario into --out."""
    spec = firmware_spec(args)
    paths = generator(args.target)(spec, args.out)
    info = spec.describe()
    print(
        f"wrote {len(paths)} files to {args.out}: {info['scalar']}, M={info['capacity']}, "
        f"task {info['task']}, selector {info['selector']} (fingerprint {spec.fingerprint()})"
    )
    return 0
