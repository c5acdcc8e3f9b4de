"""``lmsel train``: learn selection policies by Monte-Carlo reinforcement learning."""

from __future__ import annotations

import argparse

from lmsel.cli.common import (
    add_engine,
    add_jobs,
    add_scenario,
    episodes,
    positive_int,
    robot_list,
    runs,
    scenario_config,
    seconds,
)
from lmsel.config import FEATURE_SETS, REPLACEMENT, Config

NAME = "train"


def feature_set(text: str):
    """A feature set's key as the command line writes it: 4 is the int key 4, 4g a name."""
    return int(text) if text.isascii() and text.isdigit() else text  # not U+0664 as 4


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The train command's options; the defaults named in the help are the config's."""
    learning = Config().learning
    parser = subparsers.add_parser(NAME, help="learn selection policies by Monte-Carlo RL")
    add_scenario(parser)
    parser.add_argument(
        "--features",
        type=feature_set,
        choices=FEATURE_SETS,
        help=f"state features (default {learning.features}; 4g: 4 and the anticipatory "
        "baseline's score, numpy engine only)",
    )
    parser.add_argument(
        "--episodes", type=episodes, help=f"episodes per run (default {learning.episodes})"
    )
    parser.add_argument(
        "--replacement",
        choices=REPLACEMENT,
        help="learn to replace landmarks in a full filter too: 'behind' proposes the one "
        "farthest behind on the route, a second k-NN learns whether it goes (numpy engine; "
        f"default {learning.replacement})",
    )
    parser.add_argument(
        "--start-from",
        metavar="POLICY",
        help="a k-NN policy file (or run directory) whose points every run begins with, e.g. "
        "a simulation-trained policy for a training on logs (default: empty)",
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
    logs = parser.add_argument_group(
        "learning from logs (an MRCLAM run folder; numpy engine; --jobs, --resume and "
        "--checkpoint-every as in simulation)"
    )
    logs.add_argument(
        "--data", metavar="DIR", help="train on windows of this run's logs (config default: "
        "the shipped mrclam.toml)",
    )  # fmt: skip
    logs.add_argument("--robots", type=robot_list, metavar="R[,R...]", help="training robots")
    logs.add_argument("--horizon", type=seconds, metavar="S", help="window length (default 300)")
    logs.add_argument(
        "--stride", type=seconds, metavar="S", help="window step (default: --horizon)"
    )
    return parser


def run(args: argparse.Namespace) -> int:
    """Train --runs independent runs into --out (resumable from their checkpoints)."""
    from pathlib import Path

    from lmsel.io import output_dir
    from lmsel.learning.training import TrainingSpec, train

    output_dir(args.out, "--out")
    if args.data is not None:
        return _train_on_logs(args)
    for flag in ("robots", "horizon", "stride"):
        if getattr(args, flag) is not None:
            from lmsel.errors import UserError

            raise UserError(f"--{flag}: only with --data (learning from logs)")
    config = scenario_config(args).with_overrides(
        **{
            "learning.features": args.features,
            "learning.episodes": args.episodes,
            "learning.checkpoint_every": args.checkpoint_every,
            "learning.replacement": args.replacement,
        }
    )
    spec = TrainingSpec(
        config=config,
        task=config.task.name,
        seed=args.seed,
        runs=args.runs,
        out=Path(args.out),
        runner=_runner(args.engine, args.scalar),
        start=_start(args, config),
    )
    paths = train(spec, jobs=args.jobs, resume=args.resume, quiet=args.quiet)
    if not args.quiet:
        print(f"trained {len(paths)} runs of {spec.episodes} episodes into {spec.out}")
    return 0


LOG_HORIZON = 300.0  # s: the horizon at which selection matters on MRCLAM (issue 16)


def _train_on_logs(args: argparse.Namespace) -> int:
    """Train the k-NN policy on windows of --data's robots (--robots)."""
    from lmsel.cli.common import input_file, shipped
    from lmsel.config import load
    from lmsel.errors import UserError
    from lmsel.io import input_folder
    from lmsel.learning.log_training import log_training
    from lmsel.learning.training import train
    from lmsel.tasks.replay import one_blas_thread

    for flag, given in (("--task", args.task), ("--landmarks", args.landmarks)):
        if given is not None:
            raise UserError(f"{flag}: not with --data (the logs are the task and the world)")
    if args.engine != "numpy":
        raise UserError(
            f"--engine {args.engine}: not with --data (the logs are replayed on the numpy engine)"
        )
    input_folder(args.data, "--data", "MRCLAM logs")
    config_file = input_file(args.config, "--config")
    config = load(config_file if config_file is not None else shipped("mrclam.toml"))
    config = config.with_overrides(
        **{
            "filter.capacity": args.capacity,
            "learning.features": args.features,
            "learning.episodes": args.episodes,
            "learning.checkpoint_every": args.checkpoint_every,
            "learning.replacement": args.replacement,
        }
    )
    horizon = args.horizon if args.horizon is not None else LOG_HORIZON
    stride = args.stride if args.stride is not None else horizon
    spec = log_training(config, args.data, args.robots, horizon, stride, args.seed, args.runs,
                        args.out, _start(args, config))  # fmt: skip
    with one_blas_thread():
        paths = train(spec, jobs=args.jobs, resume=args.resume, quiet=args.quiet)
    if not args.quiet:
        source = spec.source
        print(
            f"trained {len(paths)} runs of {spec.episodes} windows of {horizon:g} s (robots "
            f"{source['robots']}, {source['windows']} windows) into {spec.out}"
        )
    return 0


def _start(args: argparse.Namespace, config: Config) -> dict | None:
    """--start-from's record (checked against the training's config), or None."""
    if args.start_from is None:
        return None
    from pathlib import Path

    from lmsel.cli.common import input_file
    from lmsel.errors import UserError
    from lmsel.learning.policy_file import run_dirs
    from lmsel.learning.training import starting_policy

    path = args.start_from
    if path.strip() == "" or not Path(path).is_dir():  # a run directory holds its policy.json
        path = input_file(path, "--start-from")
        if Path(path).suffix in (".npz", ".npy"):  # as --policy says it
            raise UserError(
                f"--start-from {path}: arrays of a k-NN run, not a policy file; name the run's "
                f"folder ({Path(path).parent}) or its policy.json"
            )
    elif not (Path(path) / "policy.json").exists() and (runs := run_dirs(Path(path))):
        raise UserError(
            f"--start-from {path}: a training folder, not a run; name the run to start from "
            f"(e.g. {runs[0]})"
        )
    return starting_policy(path, config)


def _runner(engine: str, scalar: str):
    """The episode function of a firmware engine, or None for the numpy one."""
    if engine == "numpy":
        return None
    from lmsel.native.engine import FirmwareRunner

    return FirmwareRunner(engine, scalar)
