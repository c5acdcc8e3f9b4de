"""``lmsel realdata``: landmark selection on the MRCLAM logs, every policy on the same segments."""

from __future__ import annotations

import argparse

from lmsel import __version__
from lmsel.cli.common import (
    HEURISTIC_NAMES,
    input_file,
    positive_int,
    seconds,
    seed,
    shipped,
    split_policies,
)
from lmsel.cli.output import Column, header, interval, print_json, print_tests, row, save_json

NAME = "realdata"
REFERENCE_POLICY = "mrclam_policy.json"  # in lmsel.data: the MRCLAM-matched compressed policy

COLUMNS = (
    Column("policy", "<24"),
    Column("mean error [m]", ">15", ".3f"),
    Column("95% CI", ">20"),
    Column("integrated", ">12", ".1f"),
    Column("gated", ">8"),
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The realdata command's options."""
    parser = subparsers.add_parser(NAME, help="landmark selection on the MRCLAM logs, paired")
    parser.add_argument("--data", required=True, metavar="PATH", help="an MRCLAM run folder")
    parser.add_argument("--capacity", type=positive_int, required=True, metavar="M")
    parser.add_argument(
        "--policy",
        action="append",
        help=f"policies (default: the heuristics {HEURISTIC_NAMES} and the shipped "
        "reference policy)",
    )
    parser.add_argument("--config", metavar="FILE", help="matched simulation (default: shipped)")
    parser.add_argument("--seed", type=seed, default=0)
    parser.add_argument("--segment-seconds", type=seconds, default=60.0, metavar="S")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--out", metavar="FILE.json")
    parser.add_argument("--plot", metavar="DIR", help="plot a segment's trajectories into DIR")
    return parser


def run(args: argparse.Namespace) -> int:
    """Replay --data's segments with every policy; print a table or JSON, write --out."""
    from lmsel.config import load
    from lmsel.errors import UserError
    from lmsel.evaluation.realdata import evaluate_realdata
    from lmsel.io import output_dir, output_file
    from lmsel.selectors.registry import HEURISTICS
    from lmsel.world.mrclam import load_run

    output_file(args.out, "--out")
    output_dir(args.plot, "--plot")
    if args.data.strip() == "":
        raise UserError("--data: the path is empty")
    config_file = input_file(args.config, "--config")
    config = load(config_file if config_file is not None else shipped("mrclam.toml"))
    config = config.with_overrides(**{"filter.capacity": args.capacity})
    policies = (
        split_policies(args.policy) if args.policy else [*HEURISTICS, shipped(REFERENCE_POLICY)]
    )
    logs = load_run(args.data)
    report = evaluate_realdata(config, logs, policies, seed=args.seed, length=args.segment_seconds)
    report.update(version=__version__, data=str(args.data), config=config.to_dict())
    save_json(args.out, report)
    if args.plot:
        _plot(args, config, logs, policies)
    if args.json:
        print_json(report)
        return 0
    _print_report(args, report)
    return 0


def _plot(args: argparse.Namespace, config, logs, policies: list[str]) -> None:
    """Plot one segment's trajectories, every policy, into --plot."""
    from pathlib import Path

    from lmsel.evaluation.realdata import plot_segment

    paths = plot_segment(
        config, logs, policies, args.seed, Path(args.plot), length=args.segment_seconds
    )
    for path in paths:
        print(f"wrote {path}")


def _print_report(args: argparse.Namespace, report: dict) -> None:
    """The table of policies, the gated observations per robot and the paired tests."""
    print(
        f"real data {args.data}: {report['segments']} segments of {args.segment_seconds:g} s "
        f"(robots {report['robots']}), M={args.capacity}, selection in the first third"
    )
    print(header(COLUMNS))
    for result in report["results"]:
        values = (
            result["policy"],
            result["mean"],
            interval(result["ci95"]),
            result["mean_integrated"],
            result["gated"],
        )
        print(row(COLUMNS, values))
    print("observations refused by the innovation gate, per robot:")
    for result in report["results"]:
        per_robot = ", ".join(
            f"{robot}: {n}" for robot, n in sorted(result["gated_per_robot"].items())
        )
        print(f"  {result['policy']:<22} {per_robot}")
    print_tests("paired t-tests (first - second):", report["tests"], first_width=22, named=False)
