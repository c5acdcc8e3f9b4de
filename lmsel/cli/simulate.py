"""``lmsel simulate``: run one episode, optionally plot it."""

from __future__ import annotations

import argparse
from pathlib import Path

from lmsel import __version__
from lmsel.cli.common import (
    HEURISTIC_NAMES,
    add_scenario,
    command_inputs,
    scenario_config,
    split_policies,
)
from lmsel.cli.output import print_json
from lmsel.errors import UserError

NAME = "simulate"
DEFAULT_POLICY = "equidistant"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The simulate command's options."""
    parser = subparsers.add_parser(NAME, help="run one episode, optionally plot it")
    add_scenario(parser)
    parser.add_argument(
        "--policy",
        default=DEFAULT_POLICY,
        help=f"policy name: {HEURISTIC_NAMES} (default {DEFAULT_POLICY})",
    )
    parser.add_argument("--plot", metavar="OUT.png", help="save a picture of the episode")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def run(args: argparse.Namespace) -> int:
    """Run evaluation episode 0 of --seed with --policy; print it, plot it to --plot."""
    from lmsel.io import output_file

    output_file(args.plot, "--plot", command_inputs(args))
    if args.plot is not None and Path(args.plot).suffix.lower() != ".png":
        raise UserError(
            f"--plot {args.plot}: lmsel draws PNG; give the file a name that ends in .png "
            "(e.g. episode.png)"
        )
    config, policy, result, runs = _episode(args)
    summary = {
        "task": config.task.name,
        "policy": policy,
        "error": result.error,
        "success": result.success,
        "steps": result.steps,
        "integrated": result.n_integrated,
        "decisions": int(result.accepted.size),
        "seed": args.seed,
        "version": __version__,
    }
    record = {**summary, "config": config.to_dict()}
    if args.plot:
        from lmsel.evaluation.plots import plot_episode  # matplotlib only when it draws

        plot_episode(result, config, args.plot, f"{config.task.name}, {policy}", record)
    if args.json:
        print_json(record)
        return 0
    outcome = "reached the goal" if result.success else "FAILED: hit the step cap"
    which = f" (the first of {runs} runs; name a run's folder to play another)" if runs > 1 else ""
    print(
        f"{config.task.name} / {policy}{which}: error {result.error:.3f} m, {result.steps} "
        f"steps, {result.n_integrated} landmarks integrated, {outcome}"
    )
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _episode(args: argparse.Namespace):
    """(the config it ran under, the policy's label, the recorded episode result, and how
    many runs the named policy holds: the first is played)."""
    from lmsel.evaluation.policies import resolve
    from lmsel.seeding import Purpose, episode_seed
    from lmsel.selectors.registry import effective_config
    from lmsel.tasks import make_task, run_episode

    config = scenario_config(args)
    policies = split_policies([args.policy])
    if len(policies) != 1:
        raise UserError(
            f"--policy: simulate runs one policy, got {len(policies)} ({', '.join(policies)}); "
            "use lmsel evaluate to compare several"
        )
    (policy,) = policies
    group = resolve(policy, config, config.task.name, args.seed)
    policy, selector = group.members[0] if group.learned else (policy, group.members[0][1])
    config = effective_config(selector, config)
    task = make_task(config)
    result = run_episode(
        config, task, selector, episode_seed(args.seed, Purpose.EVALUATION, 0), record=True
    )
    return config, policy, result, len(group.members) if group.learned else 1
