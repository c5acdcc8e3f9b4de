"""``lmsel evaluate``: run policies over many episodes, summarise, compare them paired."""

from __future__ import annotations

import argparse

from lmsel import __version__
from lmsel.cli.common import (
    HEURISTIC_NAMES,
    add_engine,
    add_jobs,
    add_scenario,
    command_inputs,
    episodes,
    scenario_config,
    split_policies,
)
from lmsel.cli.output import Column, header, interval, print_json, print_tests, row, save_json
from lmsel.errors import UserError

NAME = "evaluate"

COLUMNS = (
    Column("policy", "<20"),
    Column("M", ">4"),
    Column("mean error [m]", ">16", ".3f"),
    Column("std", ">8", ".3f"),
    Column("95% CI", ">20"),
    Column("failures", ">10"),
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The evaluate command's options."""
    parser = subparsers.add_parser(NAME, help="run a policy over many episodes and summarise")
    add_scenario(parser)
    parser.add_argument(
        "--policy",
        action="append",
        required=True,
        help=f"policy name: {HEURISTIC_NAMES}; repeat or comma-separate for a paired comparison. "
        "spread, track-length and anticipatory are tuned on calibration episodes; fix a "
        "parameter with NAME:key=value (spread:delta=3, track-length:k=4, "
        "anticipatory:horizon=8:threshold=1). oracle[:base=POLICY] is the hindsight "
        "ceiling over a base (default m-first): it reruns each episode on its own seed. "
        "planner[:samples=K][:seed=S][:margin=Z][:base=POLICY] is the online Monte-Carlo "
        "planner (K futures from the belief per decision, each finished with accept and "
        "reject by the base on the c engine; it leaves the base's answer when the other is "
        "better by more than Z standard errors; the episode itself on the numpy engine)",
    )
    parser.add_argument("--episodes", type=episodes, default=100, metavar="E")
    add_engine(parser)
    add_jobs(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", metavar="FILE.json", help="also write the JSON to this file")
    return parser


def run(args: argparse.Namespace) -> int:
    """Evaluate every --policy on the same episodes; print a table or JSON, write --out."""
    from lmsel.evaluation.evaluate import compare, evaluate
    from lmsel.evaluation.policies import check_engine
    from lmsel.io import output_file

    # before any work: a bad path is refused at once
    output_file(args.out, "--out", command_inputs(args))
    config = scenario_config(args)
    task = config.task.name
    policies = split_policies(args.policy)
    for name in policies:
        check_engine(name, args.engine)
    if len(policies) > 1 and args.episodes < 2:
        raise UserError(
            f"--episodes: comparing {len(policies)} policies needs at least 2 episodes "
            f"(a paired test of one has no variance), got {args.episodes}"
        )
    groups = [
        evaluate(config, task, name, args.episodes, args.seed, args.jobs, args.engine, args.scalar)
        for name in policies
    ]
    tests = compare(groups) if len(groups) > 1 else []
    payload = _payload(args, task, groups, tests)
    save_json(args.out, payload)
    if args.json:
        print_json(payload)
        return 0
    episodes = f"{args.episodes} episode{'s' if args.episodes != 1 else ''}"
    print(f"task {task}, N={config.world.n_landmarks}, {episodes}, seed {args.seed}")
    _print_table(groups)
    if tests:
        print_tests("tests (first - second):", tests, first_width=18, named=True)
    return 0


def _payload(args: argparse.Namespace, task: str, groups: list, tests: list[dict]) -> dict:
    """The JSON result: one policy's own record, or all of them with their tests."""
    if len(groups) == 1:
        payload = groups[0].to_dict()
    else:
        payload = {
            "task": task,
            "episodes": args.episodes,
            "seed": args.seed,
            "version": __version__,
            "results": [g.to_dict() for g in groups],
            "tests": tests,
        }
    payload["engine"] = args.engine if args.engine == "numpy" else f"{args.engine}-{args.scalar}"
    return payload


def _print_table(groups: list) -> None:
    """One line per policy: capacity, mean error, std, CI and failures (CI across runs)."""
    print(header(COLUMNS))
    for g in groups:
        s = g.summary
        values = (
            g.label,
            g.members[0].config.filter.capacity,
            s.mean,
            s.std,
            interval(s.ci95),
            sum(m.failures for m in g.members),
        )
        runs = f"  ({len(g.members)} runs; CI across runs)" if g.across_runs else ""
        print(row(COLUMNS, values) + runs)
    for g in groups:
        if g.members[0].tuning is not None:
            print(f"tuning {g.members[0].tuning.describe()}")
    for g in groups:
        evicted = sum(m.mean_evicted for m in g.members) / len(g.members)
        if evicted > 0:
            print(f"replacements {g.label}: {evicted:.2f} landmarks evicted per episode")
