"""``lmsel export``: generate the firmware, C headers and sources."""

from __future__ import annotations

import argparse

from lmsel.cli.common import add_firmware, firmware_spec

NAME = "export"


def add_target(parser: argparse.ArgumentParser) -> None:
    """--target: a code generation backend of lmsel.codegen.backends (checked in run, so that
    an unknown one is the backend registry's one-line error listing the known ones)."""
    from lmsel.codegen.backends import BACKENDS, DEFAULT_BACKEND

    parser.add_argument(
        "--target",
        default=DEFAULT_BACKEND,
        metavar="NAME",
        help=f"code generation backend: {', '.join(BACKENDS)} (default {DEFAULT_BACKEND})",
    )


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The export command's options."""
    parser = subparsers.add_parser(NAME, help="generate the firmware: C headers and sources")
    add_target(parser)
    add_firmware(parser)
    parser.add_argument("--out", default="lmsel-firmware", metavar="DIR", help="output directory")
    return parser


def run(args: argparse.Namespace) -> int:
    """Write the firmware of the requested policy and scenario into --out."""
    from lmsel.codegen.backends import get_backend
    from lmsel.codegen.generate import write
    from lmsel.io import output_dir

    backend = get_backend(args.target)  # before any work: an unknown target is a user error
    output_dir(args.out, "--out")
    spec = firmware_spec(args)
    paths = write(spec, args.out, backend)
    info = spec.describe()
    print(
        f"wrote {len(paths)} files to {args.out}: {info['scalar']}, M={info['capacity']}, "
        f"task {info['task']}, selector {info['selector']} (fingerprint {spec.fingerprint()})"
    )
    return 0
