"""``lmsel reproduce``: every simulated experiment of the paper, cached and resumable."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from lmsel.cli.common import add_engine, add_jobs, firmware_engines_flag, seed

NAME = "reproduce"
BACKENDS = ("loky", "dask")  # as lmsel.reproduce.backends.BACKENDS, which would import joblib


def add_parser(subparsers) -> argparse.ArgumentParser:
    """The reproduce command's options."""
    parser = subparsers.add_parser(
        NAME, help="every simulated experiment of the paper: figures, report, claims"
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="results, figures and cache")
    parser.add_argument(
        "--quick", action="store_true", help="every figure and claim, fewer runs and episodes"
    )
    add_jobs(
        parser,
        default=2,
        help_text="local workers (loky, or the LocalCluster's); results do not depend on it",
    )
    add_engine(
        parser,
        engine="c",
        scalar="double",
        engine_help_text="engine for training and learned policies (default c: the generated C)",
        scalar_help_text=f"firmware scalar for {firmware_engines_flag()} (default double)",
    )
    parser.add_argument(
        "--replacement",
        action="store_true",
        help="add issue 17's comparison of accept-only and replacing policies (the replacing "
        "k-NN learns on the numpy engine: hours at the full size, 46 min with --quick on 2 "
        "busy cores)",
    )
    parser.add_argument("--backend", choices=BACKENDS, default="loky")
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler (tcp://host:8786); default: a LocalCluster of --jobs workers",
    )
    parser.add_argument("--seed", type=seed, default=0)
    parser.add_argument("--config", metavar="FILE", help="TOML base config for every scenario")
    parser.add_argument("--quiet", action="store_true")
    return parser


def run(args: argparse.Namespace) -> int:
    """Compute what the cache lacks, then print each claim's verdict (130 if interrupted).

    ``args.argv``, the command's words as main() received them, goes into the record.
    """
    from lmsel.cli.common import input_file
    from lmsel.io import output_dir
    from lmsel.native.build import BuildError
    from lmsel.reproduce.plan import FULL, QUICK, load_base
    from lmsel.reproduce.run import command_line, reproduce

    input_file(args.config, "--config")
    output_dir(args.out, "--out")  # as typed: Path("") would be the working folder
    stored = []
    try:
        record = reproduce(
            Path(args.out),
            dataclasses.replace(QUICK if args.quick else FULL, replacement=args.replacement),
            jobs=args.jobs,
            engine=args.engine,
            scalar=args.scalar,
            backend=args.backend,
            scheduler=args.scheduler,
            seed=args.seed,
            base=load_base(args.config),
            quiet=args.quiet,
            on_stored=stored.append,
            command=command_line(args.argv),
        )
    except BuildError as exc:
        raise BuildError(f"{exc}; --engine numpy needs no compiler") from None
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (lmsel.cli.main's Terminated)
        from lmsel.cli.common import Terminated

        what, code = (
            ("terminated (SIGTERM)", 143) if isinstance(exc, Terminated) else ("interrupted", 130)
        )
        print(
            f"lmsel reproduce: {what}; {len(stored)} pieces computed now are kept in "
            f"{Path(args.out) / 'cache'}: run the same command to resume",
            file=sys.stderr,
        )
        return code
    _print_claims(record, Path(args.out))
    return 0


def _print_claims(record: dict, out: Path) -> None:
    """One line per claim with its verdict, then the count, the wall time and the report."""
    claims = record["results"]["claims"]
    for claim in claims:
        print(f"  {claim['verdict']:>15}  {claim['figure']}: {claim['claim']}")
    reproduced = sum(c["verdict"] == "reproduced" for c in claims)
    timing = record["timing"]
    print(
        f"{reproduced}/{len(claims)} claims reproduced; {timing['wall_seconds']:.0f} s; "
        f"report: {out / 'report.md'}"
    )
