"""``lmsel export``: generate the firmware, C headers and sources."""

from __future__ import annotations

import argparse
from pathlib import Path

from lmsel.cli.common import add_firmware, command_inputs, firmware_spec

NAME = "export"
CHECK_EPISODES = 2  # golden episodes in --with-check's check/golden_vectors.c
CHECK_FORGET_EPISODES = 1  # and after them, episodes with lmsel_forget calls interleaved
CHECK_VECTORS = "golden_vectors.c"  # in check/, beside the harness (golden.harness_files)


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
    parser.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="export a policy trained for another target (capacity, landmarks, dt, sensor "
        "range or field of view, task) without refusing it; its feature set must still be "
        "the configuration's (learning.features, by --config), and the bounds of features "
        "that depend on the sensor (d_l) the configuration's; the firmware normalises the "
        "other features by the target's scenario, as lmsel evaluate does there",
    )
    parser.add_argument(
        "--with-check",
        action="store_true",
        help="add check/: replay.c and golden vectors, to see on your own board that the "
        "build is bit-identical to lmsel's model",
    )
    parser.add_argument(
        "--prefix",
        default="lmsel",
        metavar="NAME",
        help="symbol and file prefix instead of lmsel (NAME_step, NAME.h, NAME_CAPACITY), so "
        "that two exports link into one image",
    )
    parser.add_argument(
        "--id-map",
        metavar="FILE",
        help="sensor ids of the landmarks (entry i: the marker id of landmark i, separated by "
        "commas or white space); lmsel_landmark_index maps them to 0..N-1",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    """Write the firmware of the requested policy and scenario into --out."""
    from lmsel.codegen.backends import get_backend
    from lmsel.codegen.generate import check_prefix, write
    from lmsel.io import output_dir

    backend = get_backend(args.target)  # before any work: an unknown target is a user error
    check_prefix(args.prefix)
    output_dir(args.out, "--out")
    spec = firmware_spec(args)
    from lmsel.native.request import with_id_map

    spec = with_id_map(spec, args.id_map)
    if not args.allow_mismatch and args.selector is None:  # a heuristic is made for the target
        from lmsel.native.request import check_policy_target

        check_policy_target(spec.config, args.policy, args.config)
    recorder = None
    if args.with_check:
        from lmsel.native.golden import GoldenRecorder
        from lmsel.native.verify import verify

        recorder = GoldenRecorder(spec.scalar)
        verify(
            spec, episodes=CHECK_EPISODES, seed=0, recorder=recorder,
            forget_episodes=CHECK_FORGET_EPISODES,
        )  # fmt: skip
    steps = len(recorder.steps) if recorder else 0
    check = {}
    if recorder:
        vectors = recorder.files(CHECK_VECTORS, prefix=args.prefix)
        check = {f"check/{name}": text for name, text in vectors.items()}
    paths = write(spec, Path(args.out), backend, package=True, check_steps=steps,
                  prefix=args.prefix, extra=check, inputs=command_inputs(args))  # fmt: skip
    info = spec.describe()
    print(
        f"wrote {len(paths)} files to {args.out}: {info['scalar']}, M={info['capacity']}, "
        f"task {info['task']}, selector {info['selector']}"
        + (" with its replacement network (it evicts in a full filter)" if spec.replaces else "")
        + f" (fingerprint {spec.fingerprint()})"
    )
    return 0
