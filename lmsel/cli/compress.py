"""``lmsel compress``: compress learned runs into 19-parameter networks."""

from __future__ import annotations

import argparse
import json

from lmsel.cli.common import add_jobs, positive_int

NAME = "compress"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The compress command's options."""
    parser = subparsers.add_parser(NAME, help="compress learned runs into 19-parameter networks")
    parser.add_argument("policy_dir", metavar="POLICY_DIR", help="a training directory or one run")
    parser.add_argument("--out", required=True, metavar="OUT", help="directory for run-XX.json")
    parser.add_argument(
        "--rollouts",
        type=positive_int,
        default=1000,
        help="greedy rollouts whose decisions are logged (default 1000)",
    )
    add_jobs(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    """Compress every run of POLICY_DIR into --out and print how each network fits."""
    from pathlib import Path

    from lmsel.compression.compress import compress

    paths = compress(Path(args.policy_dir), Path(args.out), rollouts=args.rollouts, jobs=args.jobs)
    for path in paths:
        training = json.loads(path.read_text())["training"]
        print(
            f"{path}: {training['decisions']} decisions, accuracy "
            f"{training['train_accuracy']:.3f}, loss {training['final_loss']:.4f}, "
            f"{training['epochs']} epochs"
        )
    return 0
