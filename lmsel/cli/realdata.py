"""``lmsel realdata``: landmark selection on the MRCLAM logs, every policy on the same segments."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from lmsel import __version__
from lmsel.cli.common import (
    HEURISTIC_NAMES,
    command_inputs,
    input_file,
    positive_int,
    robot_list,
    seconds,
    seconds_list,
    seed,
    shipped,
    split_policies,
)
from lmsel.cli.output import Column, header, interval, print_json, print_tests, row

NAME = "realdata"
# In lmsel.data: the default policy, the k-NN trained on the logs of all five robots of
# MRCLAM Dataset 7 (scripts/realdata_loro.py --ship; in leave-one-robot-out cross-validation
# it was not worse than the simulation-trained mrclam_policy.json, README "Learning from the
# logs"). mrclam_policy.json, the compressed policy of the matched simulation, stays shipped.
REFERENCE_POLICY = "mrclam_log_policy"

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
        "reference policy for real data, the k-NN trained on Dataset 7's logs; the "
        "simulation-trained one is lmsel/data/mrclam_policy.json)",
    )
    parser.add_argument("--config", metavar="FILE", help="matched simulation (default: shipped)")
    parser.add_argument("--seed", type=seed, default=0)
    parser.add_argument(
        "--segment-seconds",
        type=seconds,
        metavar="S",
        help="consecutive segments of S seconds, paired t-tests (the default protocol, S = 60)",
    )
    parser.add_argument(
        "--horizon",
        type=seconds_list,
        metavar="S[,S...]",
        help="windows of S seconds, one every --stride seconds per robot; windows observing no "
        "landmark in their selection part are left out; block t-tests and block CIs. Several "
        "horizons: one table each, and --plot draws the error against the horizon",
    )
    parser.add_argument(
        "--stride",
        type=seconds_list,
        metavar="S[,S...]",
        help="seconds between window starts: one value, or one per --horizon (default: the "
        "horizon, windows that do not overlap)",
    )
    parser.add_argument(
        "--robots", type=robot_list, metavar="R[,R...]", help="only these robots (default: all)"
    )
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--out", metavar="FILE.json")
    parser.add_argument("--plot", metavar="DIR", help="plot a segment's trajectories into DIR")
    parser.add_argument(
        "--trajectories",
        metavar="DIR",
        help="write every window's Vicon truth and each policy's estimate in the TUM format "
        "into DIR, for evo_ape / evo_rpe / evo_traj",
    )
    return parser


def _protocol(args: argparse.Namespace) -> list[tuple[float, float]] | None:
    """[(horizon, stride), ...] for --horizon, None for the consecutive segments; a
    UserError naming the flags when they contradict each other."""
    from lmsel.errors import UserError

    if args.horizon is None:
        if args.stride is not None:
            raise UserError("--stride: needs --horizon (the window length it steps)")
        return None
    if args.segment_seconds is not None:
        raise UserError(
            "--segment-seconds: give it or --horizon/--stride, not both (--segment-seconds S "
            "is consecutive segments; --horizon S --stride S the same windows, tested in blocks)"
        )
    strides = args.stride if args.stride is not None else list(args.horizon)
    if len(strides) == 1:
        strides = strides * len(args.horizon)
    if len(strides) != len(args.horizon):
        raise UserError(
            f"--stride: give one value or one per --horizon ({len(args.horizon)}), "
            f"got {len(strides)}"
        )
    protocol = list(zip(args.horizon, strides, strict=True))
    for i, pair in enumerate(protocol):
        if pair in protocol[:i]:  # the same windows twice: the same table twice
            raise UserError(f"--horizon: {pair[0]:g} s with --stride {pair[1]:g} s is given twice")
    return protocol


def run(args: argparse.Namespace) -> int:
    """Replay --data's segments with every policy; print a table or JSON, write --out."""
    from lmsel.config import load
    from lmsel.errors import UserError
    from lmsel.io import input_folder, output_dir, output_file
    from lmsel.selectors.registry import HEURISTICS
    from lmsel.tasks.replay import one_blas_thread
    from lmsel.world.mrclam import load_run

    output_file(args.out, "--out", command_inputs(args))
    output_dir(args.plot, "--plot")
    output_dir(args.trajectories, "--trajectories")
    for flag, folder in (("--trajectories", args.trajectories), ("--plot", args.plot)):
        if args.out and folder and Path(folder).absolute() in Path(args.out).absolute().parents:
            raise UserError(f"--out {args.out}: inside {flag} {folder}, whose files lmsel writes")
    input_folder(args.data, "--data", "MRCLAM logs")
    protocol = _protocol(args)
    config_file = input_file(args.config, "--config")
    config = load(config_file if config_file is not None else shipped("mrclam.toml"))
    config = config.with_overrides(**{"filter.capacity": args.capacity})
    policies = (
        split_policies(args.policy) if args.policy else [*HEURISTICS, shipped(REFERENCE_POLICY)]
    )
    logs = load_run(args.data, args.robots)
    with one_blas_thread():  # every replay of every policy: BLAS threads only cost there
        if protocol is None:
            return _run_segments(args, config, logs, policies)
        return _run_horizons(args, config, logs, policies, protocol)


def _run_segments(args: argparse.Namespace, config, logs, policies: list[str]) -> int:
    """The consecutive segments of --segment-seconds (default 60 s), paired t-tests."""
    from lmsel.evaluation.realdata import SEGMENT_SECONDS, evaluate_segments
    from lmsel.tasks.replay import Windows

    length = args.segment_seconds if args.segment_seconds is not None else SEGMENT_SECONDS
    report, (cut, results) = evaluate_segments(
        config, logs, policies, seed=args.seed, length=length
    )
    report.update(version=__version__, data=str(args.data), config=config.to_dict())
    with _outputs(args, report, [(Windows(length, length, cut, {}), results)]):
        if args.plot:
            _plot(args, config, logs, policies, length)
    if args.json:
        print_json(report)
        return 0
    _print_report(args, report, length)
    return 0


def _run_horizons(args, config, logs, policies: list[str], protocol) -> int:
    """Windows of each --horizon every --stride seconds, block t-tests; with several
    horizons, --plot also draws the error against the horizon."""
    from lmsel.evaluation.realdata import evaluate_horizon

    reports, replayed = [], []
    for horizon, stride in protocol:
        report, windows = evaluate_horizon(
            config, logs, policies, horizon, stride, seed=args.seed, data=args.data
        )
        reports.append(report)
        replayed.append(windows)
    payload = {
        "horizons": reports,
        "version": __version__,
        "data": str(args.data),
        "config": config.to_dict(),
    }
    with _outputs(args, payload, replayed):
        if args.plot:
            _plot(args, config, logs, policies, protocol[0][0])
            if len(reports) > 1:
                from lmsel.evaluation.plots import plot_error_against_horizon

                plot_error_against_horizon(
                    reports,
                    Path(args.plot) / f"error-vs-horizon-M{args.capacity}.png",
                    f"MRCLAM {Path(args.data).name}, M={args.capacity}",
                    {"seed": args.seed, "version": __version__, "data": str(args.data)},
                )
    if args.json:
        print_json(payload)
        return 0
    for report in reports:
        _print_horizon(args, report)
    return 0


@contextlib.contextmanager
def _outputs(args: argparse.Namespace, payload: dict, replayed):
    """The figures the block draws into --plot, the trajectories of ``replayed`` into
    --trajectories and ``payload`` into --out, written together at the end of the block:
    all of them or (a full disk, a refusal, Ctrl-C) none, so that an earlier run's outputs
    never end up half replaced by this one's."""
    from lmsel.cli.output import standard_json
    from lmsel.evaluation.plots import figures_deferred
    from lmsel.evaluation.trajectories import stage_trajectories
    from lmsel.io import atomic_write_all, json_writer

    with figures_deferred() as figures:
        yield
    items, stale, entries = list(figures), None, []
    if args.trajectories:
        staged, entries, stale = stage_trajectories(args.trajectories, replayed)
        items += staged
    if args.out:
        items.append((Path(args.out), json_writer(standard_json(payload))))
    atomic_write_all(items)
    if stale is not None:
        stale.remove()
        print(f"wrote {len(entries)} windows' trajectories (TUM) into {args.trajectories}")
    for path, _ in figures:
        print(f"wrote {path}")


def _plot(args: argparse.Namespace, config, logs, policies: list[str], length: float) -> None:
    """Plot one segment's trajectories, every policy, into --plot."""
    from lmsel.evaluation.realdata import plot_segment

    plot_segment(config, logs, policies, args.seed, Path(args.plot), length=length)


def _print_table(report: dict) -> None:
    """The table of policies, the gated observations per robot, and what tuning chose."""
    from lmsel.selectors.tuning import Tuning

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
    tuned = [result for result in report["results"] if "tuning" in result]
    if tuned:
        print("tuned in the matched simulation, on calibration episodes:")
    for result in tuned:
        print(f"  {Tuning.from_dict(result['tuning']).describe()}")


def _print_report(args: argparse.Namespace, report: dict, length: float) -> None:
    """The consecutive segments' table and paired t-tests."""
    print(
        f"real data {args.data}: {report['segments']} segments of {length:g} s "
        f"(robots {report['robots']}), M={args.capacity}, selection in the first third"
    )
    _print_table(report)
    print_tests("paired t-tests (first - second):", report["tests"], first_width=22, named=False)


def _print_horizon(args: argparse.Namespace, report: dict) -> None:
    """One horizon's windows: the table with block CIs and the block t-tests."""
    skipped = ", ".join(f"robot {r}: {n}" for r, n in report["skipped_windows"].items() if n)
    print(
        f"real data {args.data}: {report['windows']} windows of {report['horizon_seconds']:g} s "
        f"every {report['stride_seconds']:g} s (robots {report['robots']}), M={args.capacity}, "
        "selection in the first third"
    )
    if skipped:
        print(f"left out, no landmark observed in the selection part: {skipped}")
    print(
        f"95% CIs and tests over {report['blocks']} time blocks of {report['windows_per_block']} "
        "consecutive windows within robots (block t-test, t with blocks - 1 df)"
    )
    _print_table(report)
    print_tests("block t-tests (first - second):", report["tests"], first_width=22, named=False)
