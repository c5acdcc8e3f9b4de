"""``lmsel train``: learn selection policies by Monte-Carlo reinforcement learning."""

from __future__ import annotations

import argparse

from lmsel.cli.common import (
    add_engine,
    add_jobs,
    add_scenario,
    episodes,
    positive_int,
    runs,
    scenario_config,
)
from lmsel.config import FEATURE_SETS, Config

NAME = "train"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The train command's options; the defaults named in the help are the config's."""
    learning = Config().learning
    parser = subparsers.add_parser(NAME, help="learn selection policies by Monte-Carlo RL")
    add_scenario(parser)
    parser.add_argument(
        "--features",
        type=int,
        choices=FEATURE_SETS,
        help=f"state features (default {learning.features})",
    )
    parser.add_argument(
        "--episodes", type=episodes, help=f"episodes per run (default {learning.episodes})"
    )
    parser.add_argument("--runs", type=runs, default=10, help="independent runs (default 10)")
    parser.add_argument("--out", required=True, metavar="DIR", help="training directory")
    add_engine(parser)
    add_jobs(parser)
    parser.add_argument(
        "--checkpoint-every",
        type=positive_int,
        metavar="K",
        help=f"episodes between checkpoints (default {learning.checkpoint_every})",
    )
    parser.add_argument("--resume", action="store_true", help="continue an interrupted training")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def run(args: argparse.Namespace) -> int:
    """Train --runs independent runs into --out (resumable from their checkpoints)."""
    from pathlib import Path

    from lmsel.io import output_dir
    from lmsel.learning.training import TrainingSpec, train

    output_dir(args.out, "--out")
    config = scenario_config(args).with_overrides(
        **{
            "learning.features": args.features,
            "learning.episodes": args.episodes,
            "learning.checkpoint_every": args.checkpoint_every,
        }
    )
    spec = TrainingSpec(
        config=config,
        task=config.task.name,
        seed=args.seed,
        runs=args.runs,
        out=Path(args.out),
        runner=_runner(args.engine, args.scalar),
    )
    paths = train(spec, jobs=args.jobs, resume=args.resume, quiet=args.quiet)
    if not args.quiet:
        print(f"trained {len(paths)} runs of {spec.episodes} episodes into {spec.out}")
    return 0


def _runner(engine: str, scalar: str):
    """The episode function of a firmware engine, or None for the numpy one."""
    if engine == "numpy":
        return None
    from lmsel.native.engine import FirmwareRunner

    return FirmwareRunner(engine, scalar)
