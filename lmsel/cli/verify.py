"""``lmsel verify``: check the compiled C against the exact engine, bit for bit."""

from __future__ import annotations

import argparse

from lmsel.cli.common import (
    add_firmware,
    command_inputs,
    episode_count,
    episodes,
    firmware_spec,
    seconds,
)

NAME = "verify"
# simulated episodes, and then episodes with forget calls (no default with --data, which
# replays every segment of its run)
EPISODES, FORGET_EPISODES = 10, 2


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The verify command's options."""
    parser = subparsers.add_parser(
        NAME, help="check the compiled C against the exact engine, bit for bit"
    )
    add_firmware(parser)
    parser.add_argument(
        "--episodes", type=episodes, metavar="E", help=f"simulated episodes (default {EPISODES})"
    )
    parser.add_argument(
        "--forget-episodes",
        type=episode_count,
        metavar="F",
        help="then F episodes with an lmsel_forget call after every 9th step "
        f"(default {FORGET_EPISODES})",
    )
    parser.add_argument(
        "--golden",
        metavar="FILE.c",
        help="also write golden vectors, and beside them their harness (replay.c, "
        "golden_vectors.h)",
    )
    parser.add_argument(
        "--data",
        metavar="PATH",
        help="replay the segments of an MRCLAM run instead of simulated episodes "
        "(default config and policy: the shipped MRCLAM-matched ones)",
    )
    parser.add_argument(
        "--segment-seconds", type=seconds, metavar="S", help="with --data (default 60)"
    )
    return parser


def run(args: argparse.Namespace) -> int:
    """Lock-step the C and the exact engine; exit 1 on the first difference."""
    from lmsel.codegen.generate import ours_or_absent
    from lmsel.errors import UserError
    from lmsel.io import input_folder, output_file
    from lmsel.native.golden import GoldenRecorder, harness_files
    from lmsel.native.verify import DivergenceError

    inputs = command_inputs(args)
    golden = output_file(args.golden, "--golden", inputs)
    if golden is not None:
        if golden.name in harness_files():
            raise UserError(
                f"--golden {golden}: {golden.name} is the harness's own file, written beside "
                "the vectors; name them otherwise (golden.c)"
            )
        for name in harness_files():  # written beside FILE
            output_file(golden.parent / name, "--golden", inputs)
            if not ours_or_absent(golden.parent / name):
                raise UserError(
                    f"--golden {golden}: {golden.parent / name} is there already and lmsel did "
                    "not write it (no lmsel banner); the harness goes beside the vectors, so "
                    "move it or write the vectors to another folder"
                )
    if args.data is None and args.segment_seconds is not None:
        raise UserError("--segment-seconds: only applies with --data (real segments)")
    for flag, value in (("--episodes", args.episodes), ("--forget-episodes", args.forget_episodes)):
        if args.data is not None and value is not None:
            raise UserError(
                f"{flag}: only applies to simulated episodes; --data replays every segment of "
                "the run"
            )
    input_folder(args.data, "--data", "MRCLAM logs")
    if args.segment_seconds is None:
        args.segment_seconds = 60.0
    args.episodes = EPISODES if args.episodes is None else args.episodes
    args.forget_episodes = FORGET_EPISODES if args.forget_episodes is None else args.forget_episodes
    spec = firmware_spec(args, real_data=bool(args.data))
    recorder = GoldenRecorder(spec.scalar) if args.golden else None
    try:
        report = _replay(args, spec, recorder) if args.data else _episodes(args, spec, recorder)
    except DivergenceError as exc:
        print(f"DIVERGED: {exc}")
        return 1
    if recorder is not None:
        try:
            recorder.write(args.golden)
        except UserError as exc:  # the harness's files beside it are named by their own path
            raise UserError(f"--golden {args.golden}: {exc}") from None
    _print_report(args, spec, report)
    if recorder is not None:
        print(
            f"wrote golden vectors to {args.golden}, and beside it their harness "
            f"{', '.join(harness_files())}"
        )
    return 0


def _episodes(args: argparse.Namespace, spec, recorder):
    """Verify --episodes simulated closed-loop episodes of --seed."""
    from lmsel.native.verify import verify

    return verify(
        spec, args.episodes, args.seed, recorder=recorder, forget_episodes=args.forget_episodes
    )


def _replay(args: argparse.Namespace, spec, recorder):
    """Verify the replayed segments of the MRCLAM run in --data."""
    from lmsel.native.verify import verify_replay
    from lmsel.tasks.replay import cut_run
    from lmsel.world.mrclam import load_run

    cut = cut_run(load_run(args.data), spec.config, args.segment_seconds, 1.0 / 3.0, args.data)
    return verify_replay(spec, cut, recorder=recorder)


def _print_report(args: argparse.Namespace, spec, report) -> None:
    """What was compared, and that it was bit-identical."""
    if args.data:
        print(
            f"bit-identical on real data: {report.episodes} replayed segments of "
            f"{args.segment_seconds:g} s, {report.steps} firmware calls, {report.gated} "
            "observations gated"
            + (f", {report.evicted} landmarks replaced" if spec.replaces else "")
            + f", no fault; {spec.scalar}, M={spec.capacity}, the C (cffi) vs "
            "the exact engine"
        )
    else:
        print(
            f"bit-identical: {report.episodes} episodes, {report.steps} steps, "
            f"{report.decisions} decisions ({report.accepted} accepted"
            + (f", {report.evicted} of them replacing a landmark" if spec.replaces else "")
            + f", {report.full_episodes} "
            f"episodes filled all {spec.capacity} slots; {report.gated} observations gated); "
            f"then {report.forget_episodes} episodes, {report.forget_steps} steps with "
            f"{report.forgets} forget calls ({report.forgotten} landmarks forgotten); "
            f"{spec.scalar}, task {spec.task.name}, "
            "the C stepped through cffi and its compiled episode loop (the forget episodes: "
            "call by call) vs the exact engine"
        )
    # the comparison is only as wide as the paths the episodes took: say which they never took
    if not args.data and report.decisions == 0:
        print(
            "note: no landmark was sighted for a decision, so the selector was not compared; "
            "more episodes (--episodes) or a scenario with landmarks in reach would"
        )
    elif spec.replaces and report.evicted == 0:
        print(
            "note: no episode replaced a landmark, so the build's replacement path was not "
            "compared; more episodes (--episodes) or a scenario that fills the filter would"
        )
