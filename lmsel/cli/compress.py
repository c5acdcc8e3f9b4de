"""``lmsel compress``: compress learned runs into 19-parameter networks."""

from __future__ import annotations

import argparse
import json

from lmsel.cli.common import add_jobs, rollouts
from lmsel.errors import UserError

NAME = "compress"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The compress command's options."""
    parser = subparsers.add_parser(NAME, help="compress learned runs into 19-parameter networks")
    parser.add_argument("policy_dir", metavar="POLICY_DIR", help="a training directory or one run")
    parser.add_argument("--out", required=True, metavar="OUT", help="directory for run-XX.json")
    parser.add_argument(
        "--rollouts",
        type=rollouts,
        default=1000,
        help="greedy rollouts whose decisions are logged (default 1000)",
    )
    add_jobs(parser)
    return parser


def run(args: argparse.Namespace) -> int:
    """Compress every run of POLICY_DIR into --out and print how each network fits."""
    from pathlib import Path

    from lmsel.compression.compress import compress
    from lmsel.io import output_dir

    output_dir(args.out, "--out")
    _refuse_overwrite(args.policy_dir, Path(args.out))
    paths = compress(Path(args.policy_dir), Path(args.out), rollouts=args.rollouts, jobs=args.jobs)
    for path in paths:
        training = json.loads(path.read_text())["training"]
        print(
            f"{path}: {training['decisions']} decisions, accuracy "
            f"{training['train_accuracy']:.3f}, loss {training['final_loss']:.4f}, "
            f"{training['epochs']} epochs"
        )
    return 0


def _refuse_overwrite(policy_dir, out) -> None:
    """Like train, compress never writes over an earlier result: an --out that already holds
    one of the files it would write (run-XX.json) is refused before any work."""
    from pathlib import Path

    from lmsel.learning.policy_file import run_dirs

    if policy_dir.strip() == "":
        raise UserError("POLICY_DIR: the path is empty")
    policy_dir = Path(policy_dir)
    if not policy_dir.is_dir():
        what = "no such directory" if not policy_dir.exists() else "not a directory"
        raise UserError(f"POLICY_DIR {policy_dir}: {what} (a training directory or one run)")
    runs = [policy_dir] if (policy_dir / "policy.json").exists() else run_dirs(policy_dir)
    for run in runs:
        target = out / f"{run.name}.json"
        if target.exists() or target.is_symlink():
            raise UserError(
                f"--out {out}: already holds {target.name}; choose another --out or remove it"
            )
