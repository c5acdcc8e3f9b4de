"""Leave-one-robot-out cross-validation of the k-NN policy learned on the MRCLAM logs.

Per fold, robot r held out: ``lmsel train --data`` on the other robots' windows (the training
horizon and stride, one run, the training capacity), then every policy on robot r's windows
(``lmsel.evaluation.realdata.evaluate_horizon`` on r's log alone) at each capacity: odometry
alone, every landmark, the heuristics, the simulation-trained shipped policy and the fold's
log-trained one. The held-out windows of the five folds are pooled and tested with the block
t-test (``lmsel.evaluation.realdata.pool_folds``). ``--ship`` also trains on every robot, the
policy a user gets as the real-data reference.

Nothing is fitted on the held-out robot here: N_visible and R_prior are calibrated on the
fold's training windows, the heuristics in the matched simulation. The filter's noise scale
(4.0 in lmsel/data/mrclam.toml) was fitted on robots 1-4 before this script existed, so for
the folds that hold out robots 1-4 it has seen the test robot, unless ``--refit-noise``:
then each fold fits the filter again on its own training robots, with the fit that chose
4.0 (scripts/diagnose_realdata.py's ``fit``: its grid of observation noise scale,
initialisation noise scale and robust update, lowest mean error with every landmark at
180 and 300 s), and trains, compresses and tests with that filter. ``--start-from POLICY``
trains a second policy per fold that begins with a (simulation-trained) k-NN policy's points
(``lmsel train --start-from``), tested beside the first; ``--replacement RULE`` one that
learns to replace landmarks (``lmsel train --replacement``; not compressed); ``--baselines``
adds issue 15's strong baselines (spread, track-length, anticipatory; tuned in the matched
simulation).

    python scripts/realdata_loro.py --data ../shared/data/mrclam/Dataset7 \
        --out results/realdata-loro --episodes 1000 --ship
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from diagnose_realdata import GRID, GRID_FIELDS, fit
from joblib import Parallel, delayed

from lmsel import __version__
from lmsel.cli import main as lmsel_main
from lmsel.cli.common import shipped
from lmsel.config import load, to_toml
from lmsel.evaluation.realdata import Fold, evaluate_horizon, pool_folds
from lmsel.io import write_text
from lmsel.tasks.replay import one_blas_thread
from lmsel.world.mrclam import load_run

SIM_POLICY = "mrclam_policy.json"
HEURISTICS = ["none", "all", "m-first", "equidistant", "random"]
BASELINES = ["spread", "track-length", "anticipatory"]
SIM = "sim-trained (mrclam_policy.json)"
LEARNED = "log-trained (LORO)"
COMPRESSED = "log-trained 4-3-1 (LORO)"
STARTED = "log-trained from sim k-NN (LORO)"
STARTED_COMPRESSED = "from sim k-NN, 4-3-1 (LORO)"
REPLACING = "log-trained replacing (LORO)"


@dataclass(frozen=True)
class Variant:
    """A log training per fold besides the one from scratch: its directory suffix, extra
    ``lmsel train`` arguments and table labels (the k-NN's, then its 4-3-1's or None)."""

    suffix: str
    argv: tuple[str, ...]
    label: str
    compressed: str | None


def variants(args) -> list[Variant]:
    """The trainings of each fold: from scratch, and those the flags ask for."""
    out = [Variant("", (), LEARNED, COMPRESSED)]
    if args.start_from is not None:
        out.append(Variant("-start", ("--start-from", args.start_from), STARTED,
                           STARTED_COMPRESSED))  # fmt: skip
    if args.replacement is not None:  # its compression from logs is not built
        out.append(Variant("-replacing", ("--replacement", args.replacement), REPLACING, None))
    return out


def labels(baselines: bool, kinds: list[Variant]) -> list[str]:
    """The table's rows, in the order _evaluate runs their policies."""
    rows = [*HEURISTICS, *(BASELINES if baselines else []), SIM]
    for kind in kinds:
        rows += [kind.label] + ([kind.compressed] if kind.compressed else [])
    return rows


REFIT_HORIZONS = [180.0, 300.0]  # the horizons of the fit that chose the shipped filter


def _filter_for(data: str, robots: list[int], out: Path) -> tuple[Path, dict]:
    """The filter fitted on ``robots`` alone, as a config file in ``out`` (kept if there)."""
    path = out / "filter.toml"
    record = out / "filter-fit.json"
    if path.exists() and record.exists():
        return path, json.loads(record.read_text())
    shipped_config = load(shipped("mrclam.toml"))
    before = shipped_config.with_overrides(**dict(zip(GRID_FIELDS, GRID[0], strict=True)))
    with one_blas_thread():
        fitted = fit(before, load_run(data), robots, REFIT_HORIZONS, GRID)
    out.mkdir(parents=True, exist_ok=True)
    write_text(path, to_toml(before.with_overrides(**fitted["chosen"])))
    write_text(record, json.dumps(fitted, indent=1) + "\n")
    return path, fitted


def _train(
    data: str, robots: list[int], out: Path, args, config: Path | None, extra: tuple = ()
) -> tuple[Path, float]:
    """One training into ``out`` (kept if it is already complete); its policy and seconds."""
    policy = out / "run-00" / "policy.json"
    if policy.exists() and policy.with_suffix(".npz").exists():
        return policy, 0.0
    start = time.perf_counter()
    argv = ["train", "--data", data, "--robots", ",".join(map(str, robots)),
            "--horizon", str(args.horizon), "--stride", str(args.train_stride),
            "--capacity", str(args.train_capacity), "--episodes", str(args.episodes),
            "--runs", "1", "--seed", str(args.seed), "--out", str(out), "--quiet"]  # fmt: skip
    if config is not None:
        argv += ["--config", str(config)]
    argv += list(extra)
    if lmsel_main(argv) != 0:
        raise SystemExit(f"training {out} failed")
    return policy, time.perf_counter() - start


def _compress(policy: Path) -> Path:
    """The run's 4-3-1 network, distilled on its training windows (kept if already made)."""
    from lmsel.compression.from_logs import compress_log_run

    out = policy.parent.parent / "compressed.json"
    return out if out.exists() else compress_log_run(policy.parent, out)


def _evaluate(
    data: str, robot: int, capacity: int, learned: tuple[Path, ...], args, config: Path | None
):
    """Every policy on the held-out robot's test windows at one capacity, with the fold's
    filter (``config``; None: the shipped one)."""
    base = load(config if config is not None else shipped("mrclam.toml"))
    config = base.with_overrides(**{"filter.capacity": capacity})
    baselines = BASELINES if args.baselines else []
    policies = [*HEURISTICS, *baselines, str(shipped(SIM_POLICY)), *map(str, learned)]
    with one_blas_thread():
        report, (windows, results) = evaluate_horizon(
            config, load_run(data, [robot]), policies, args.horizon, args.test_stride,
            seed=args.seed, data=data,
        )  # fmt: skip
    return capacity, Fold(robot, windows, results), report


def _table(pooled: dict, capacity: int) -> str:
    lines = [
        f"M = {capacity}: {pooled['windows']} held-out windows of {pooled['horizon_seconds']:g} s "
        f"every {pooled['stride_seconds']:g} s, {pooled['blocks']} blocks (block t-test, "
        f"{pooled['blocks'] - 1} df)",
        f"{'policy':<34}{'mean [m]':>10}{'95% block CI':>20}{'gap closed':>12}  per held-out robot",
    ]
    for row in pooled["results"]:
        low, high = row["ci95"]
        robots = ", ".join(f"{r}: {e:.3f}" for r, e in row["per_robot"].items())
        lines.append(
            f"{row['policy']:<34}{row['mean']:>10.3f}{f'[{low:.3f}, {high:.3f}]':>20}"
            f"{row['gap_closed']:>12.2f}  {robots}"
        )
    lines.append("block t-tests (first - second):")
    for test in pooled["tests"] + pooled["tests_variants"]:
        lines.append(
            f"  {test['first']} - {test['second']}: {test['mean_difference']:+.3f} m, "
            f"p = {test['p_value']:.2g}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--episodes", type=int, default=1000, help="training windows per fold")
    parser.add_argument("--horizon", type=float, default=300.0)
    parser.add_argument("--train-stride", type=float, default=60.0)
    parser.add_argument("--test-stride", type=float, default=100.0)
    parser.add_argument("--train-capacity", type=int, default=5)
    parser.add_argument("--capacities", default="3,5")
    parser.add_argument("--folds", default="1,2,3,4,5", help="the robots, each held out once")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--ship", action="store_true", help="also train on every robot")
    parser.add_argument(
        "--start-from",
        metavar="POLICY",
        help="also train, per fold, a policy that begins with this k-NN policy's points",
    )
    parser.add_argument(
        "--replacement",
        metavar="RULE",
        help="also train, per fold, a policy that learns to replace (lmsel train --replacement)",
    )
    parser.add_argument(
        "--baselines", action="store_true", help="also test spread, track-length, anticipatory"
    )
    parser.add_argument(
        "--refit-noise",
        action="store_true",
        help="fit the filter on each fold's training robots (the fit that chose the shipped "
        "mrclam.toml on robots 1-4), instead of the shipped filter",
    )
    args = parser.parse_args(argv)
    robots = [int(r) for r in args.folds.split(",")]
    capacities = [int(m) for m in args.capacities.split(",")]
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()

    jobs = [
        (robots[:i] + robots[i + 1 :], args.out / "train" / f"fold-{r}")
        for i, r in enumerate(robots)
    ]
    if args.ship:
        jobs.append((robots, args.out / "train" / "all-robots"))
    filters = [None] * len(jobs)
    fits = {}
    if args.refit_noise:
        fitted = Parallel(n_jobs=args.jobs)(
            delayed(_filter_for)(args.data, train, out) for train, out in jobs
        )
        filters = [path for path, _ in fitted]
        fits = {str(out): f["chosen"] for (_, out), (_, f) in zip(jobs, fitted, strict=True)}
        print(f"fitted {len(jobs)} filters ({time.perf_counter() - started:.0f} s): {fits}")
    # (variant, fold robot or None for --ship's, training robots, out, filter)
    kinds = variants(args)
    trainings = [
        (kind, robots[i] if i < len(robots) else None, train,
         out.with_name(out.name + kind.suffix), config)
        for kind in kinds
        for i, ((train, out), config) in enumerate(zip(jobs, filters, strict=True))
        if kind.suffix == "" or i < len(robots)  # --ship trains from scratch only
    ]  # fmt: skip
    trained = Parallel(n_jobs=args.jobs)(
        delayed(_train)(args.data, train, out, args, config, kind.argv)
        for kind, _, train, out, config in trainings
    )
    training_seconds = {
        str(t[3]): seconds for t, (_, seconds) in zip(trainings, trained, strict=True)
    }
    print(f"trained {len(trainings)} policies ({time.perf_counter() - started:.0f} s)", flush=True)
    to_compress = [i for i, t in enumerate(trainings) if t[0].compressed is not None]
    compressed = dict(zip(to_compress, Parallel(n_jobs=args.jobs)(
        delayed(_compress)(trained[i][0]) for i in to_compress), strict=True))  # fmt: skip
    policies: dict[int, tuple] = {r: () for r in robots}
    for i, (_, robot, *_) in enumerate(trainings):  # in variant order, as labels() rows
        if robot is not None:
            policies[robot] += (trained[i][0],) + ((compressed[i],) if i in compressed else ())
    print(f"compressed them ({time.perf_counter() - started:.0f} s)", flush=True)

    evaluated = Parallel(n_jobs=args.jobs)(
        delayed(_evaluate)(args.data, r, m, policies[r], args, filters[i])
        for m in capacities
        for i, r in enumerate(robots)
    )
    record = {
        "format": "lmsel-realdata-loro",
        "lmsel_version": __version__,
        "argv": sys.argv[1:] if argv is None else argv,
        "filters": fits or "the shipped lmsel/data/mrclam.toml",
        "variants": [kind.label for kind in kinds],
        "training_seconds": training_seconds,
        "capacities": {},
    }
    text = []
    for m in capacities:
        folds = [fold for capacity, fold, _ in evaluated if capacity == m]
        rows = labels(args.baselines, kinds)
        pooled = pool_folds(folds, rows, LEARNED, "none", "all")
        pooled["tests_variants"] = [
            test
            for kind in kinds[1:]
            for test in pool_folds(folds, rows, kind.label, "none", "all")["tests"]
        ]
        pooled["fold_reports"] = [report for capacity, _, report in evaluated if capacity == m]
        record["capacities"][str(m)] = pooled
        text.append(_table(pooled, m))
    record["wall_seconds"] = time.perf_counter() - started
    (args.out / "loro.json").write_text(json.dumps(record, indent=1, default=str) + "\n")
    (args.out / "loro.txt").write_text("\n\n".join(text) + "\n")
    print("\n\n".join(text))
    print(f"wall {record['wall_seconds']:.0f} s; wrote {args.out / 'loro.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
