"""Why integrating every landmark can hurt on the MRCLAM logs, measured; and the filter's fit.

Three parts, each written to OUT/<part>.json (observations, filter-before, filter-oracle,
filter-after, fit; ``--parts filter`` is the three filter runs), and OUT/diagnosis.md from
every part's file found in OUT:

1. **Observations against the truth** (Vicon poses, surveyed landmark positions), per robot:
   range and bearing errors (median = bias, robust std 1.4826 MAD, 90th percentile, share
   beyond 0.5 m / 0.1 rad: the tail), the correlation of a landmark's consecutive errors less
   than 1 s apart (a white-noise filter assumes 0), the errors of a landmark's first reading
   after 5 s unseen (what a one-shot initialisation is built from) against the later ones,
   the camera-odometry time offset (the slope of bearing error on turn rate: a frame
   stamped dt late reads -omega dt), and readings that lie nearer another landmark than the
   labelled one (mislabelled targets).
2. **The filter with every landmark** (M = N) on windows of each horizon: mean position
   error, position NEES against Vicon (2 degrees of freedom: 2 when consistent), gated
   observations, and the landmarks' errors where they were placed; beside it the same run
   with the landmarks placed at their surveyed positions (an oracle map), which separates
   the mapping from everything else.
3. **The fit**: a grid over the filter options that answer part 1 (observation noise
   scale, initialisation noise scale, robust update), every landmark integrated, on the
   *training* robots only; the chosen point is the lowest mean all-landmark error over the
   horizons. The test robots' numbers are printed for the report, never used to choose.

Usage (from the repository root; ~15 min on one free core):
    python scripts/diagnose_realdata.py --data ../shared/data/mrclam/Dataset7 \
        --train-robots 1,2,3,4 --out results/realdata-diagnosis
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from lmsel.config import load as load_config
from lmsel.evaluation.policies import resolve
from lmsel.evaluation.realdata import TRAINING_TASK, segment_uniforms
from lmsel.io import write_text
from lmsel.selectors.registry import effective_config
from lmsel.slam import UkfSlam
from lmsel.tasks.replay import cut_run, mean_controls, run_replay
from lmsel.world.mrclam import load_run

ROOT = Path(__file__).resolve().parent.parent
SELECTION_FRACTION = 1.0 / 3.0
GAP = 5.0  # s unseen before a reading counts as a first reading
LAG = 1.0  # s: consecutive readings closer than this are paired for the correlation


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def robust_std(x: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if x.size else math.nan


def observation_errors(log):
    pose = log.pose_at(log.times)
    target = log.landmarks[log.landmark_ids]
    dx, dy = target[:, 0] - pose[:, 0], target[:, 1] - pose[:, 1]
    range_error = log.ranges - np.hypot(dx, dy)
    bearing_error = wrap(log.bearings - (np.arctan2(dy, dx) - pose[:, 2]))
    return pose, range_error, bearing_error


def observation_statistics(log) -> dict:
    pose, er, eb = observation_errors(log)
    pairs_r, pairs_b, first = [], [], np.zeros(er.size, dtype=bool)
    for j in range(log.landmarks.shape[0]):
        rows = np.flatnonzero(log.landmark_ids == j)
        if rows.size == 0:
            continue
        gaps = np.diff(log.times[rows])
        near = gaps < LAG
        pairs_r.append(np.stack([er[rows[:-1]][near], er[rows[1:]][near]]))
        pairs_b.append(np.stack([eb[rows[:-1]][near], eb[rows[1:]][near]]))
        first[rows[np.concatenate(([True], gaps > GAP))]] = True
    pr, pb = np.concatenate(pairs_r, axis=1), np.concatenate(pairs_b, axis=1)
    # the time offset: bearing error ~ -omega * offset, on readings taken while turning
    window = np.stack([log.times - 0.05, log.times + 0.05], axis=1).ravel()
    omega = mean_controls(log.odometry, window)[0::2, 1]
    turning = np.abs(omega) > 0.1
    slope = float(np.polyfit(omega[turning], eb[turning], 1)[0]) if turning.sum() > 10 else 0.0
    # mislabelled: the reading's point lies > 0.5 m from its landmark and nearer another one
    heading = pose[:, 2] + log.bearings
    seen = pose[:, :2] + log.ranges[:, None] * np.stack([np.cos(heading), np.sin(heading)], 1)
    distance = np.linalg.norm(seen[:, None, :] - log.landmarks[None, :, :], axis=2)
    own = distance[np.arange(er.size), log.landmark_ids]
    mislabelled = (own > 0.5) & (distance.argmin(axis=1) != log.landmark_ids)
    return {
        "observations": int(er.size),
        "range_bias": float(np.median(er)),
        "range_robust_std": robust_std(er),
        "range_p90_abs": float(np.percentile(np.abs(er), 90)),
        "range_beyond_0.5m": float(np.mean(np.abs(er) > 0.5)),
        "bearing_bias": float(np.median(eb)),
        "bearing_robust_std": robust_std(eb),
        "bearing_beyond_0.1rad": float(np.mean(np.abs(eb) > 0.1)),
        "range_lag_correlation": float(np.corrcoef(pr)[0, 1]),
        "bearing_lag_correlation": float(np.corrcoef(pb)[0, 1]),
        "lag_pairs": int(pr.shape[1]),
        "first_readings": int(first.sum()),
        "first_range_robust_std": robust_std(er[first]),
        "first_range_p90_abs": float(np.percentile(np.abs(er[first]), 90)),
        "later_range_robust_std": robust_std(er[~first]),
        "later_range_p90_abs": float(np.percentile(np.abs(er[~first]), 90)),
        "time_offset_s": -slope,
        "mislabelled_share": float(np.mean(mislabelled)),
        "mislabelled": int(mislabelled.sum()),
    }


class RecordingSlam(UkfSlam):
    """The numpy filter, recording where each landmark was placed and which were gated;
    with ``truth`` given, each landmark is placed at its surveyed position instead (the
    oracle map: 1 mm standard deviation, uncorrelated with the pose)."""

    truth: np.ndarray | None = None

    def start(self, truth=None):
        self.truth = truth
        self.placed: dict[int, np.ndarray] = {}
        self.gated_by: dict[int, int] = {}
        return self

    def add_landmark(self, landmark, rng, bearing):
        slot = super().add_landmark(landmark, rng, bearing)
        i, n = 3 + 2 * slot, self.dim
        if self.truth is not None:
            self.mean[i : i + 2] = self.truth[landmark]
            self.cov[:n, i : i + 2] = 0.0
            self.cov[i : i + 2, :n] = 0.0
            self.cov[i : i + 2, i : i + 2] = np.eye(2) * 1e-6
        self.placed[int(landmark)] = self.mean[i : i + 2].copy()
        return slot

    def _update_batch(self, ids, z, gate=True):
        # the gate's second pass (gate=False) fuses the kept observations: the rest was refused
        if not gate:
            self._kept = list(ids)
            return super()._update_batch(ids, z, gate)
        self._kept = []
        before = self.n_gated
        super()._update_batch(ids, z, gate)
        if self.n_gated > before:
            for landmark in ids:
                if landmark not in self._kept:
                    self.gated_by[int(landmark)] = self.gated_by.get(int(landmark), 0) + 1


def nees(result, after: slice) -> np.ndarray:
    e = (result.true_xy - result.est_xy)[after]
    return np.einsum("ki,kij,kj->k", e, np.linalg.inv(result.position_cov[after]), e)


def filter_diagnosis(config, logs, horizon: float, oracle: bool) -> dict:
    full = config.with_overrides(**{"filter.capacity": config.world.n_landmarks})
    selector = resolve("all", full, TRAINING_TASK, 0).members[0][1]
    landmarks = logs[0].landmarks
    per_robot: dict[int, dict] = {}
    for segment in cut_run(logs, full, horizon, SELECTION_FRACTION):
        estimator = RecordingSlam.from_config(full)
        estimator.start(landmarks if oracle else None)
        uniforms = segment_uniforms(0, segment, config.world.n_landmarks)
        result = run_replay(full, segment, selector, uniforms, estimator=estimator)
        after = slice(segment.selection_periods, None)
        row = per_robot.setdefault(
            segment.robot,
            {"errors": [], "nees": [], "gated": 0, "placed": [], "gated_after_bad": 0},
        )
        row["errors"].append(result.error)
        row["nees"].append(float(np.mean(nees(result, after))))
        row["gated"] += result.gated
        for landmark, where in estimator.placed.items():
            miss = float(np.hypot(*(where - landmarks[landmark])))
            row["placed"].append(miss)
            if miss > 0.5:
                row["gated_after_bad"] += estimator.gated_by.get(landmark, 0)
    out = {}
    for robot, row in sorted(per_robot.items()):
        placed = np.array(row["placed"]) if row["placed"] else np.zeros(1)
        out[robot] = {
            "windows": len(row["errors"]),
            "error": float(np.mean(row["errors"])),
            "nees_mean": float(np.mean(row["nees"])),
            "nees_median": float(np.median(row["nees"])),
            "gated": row["gated"],
            "gated_of_landmarks_placed_over_0.5m_off": row["gated_after_bad"],
            "placement_error_median": float(np.median(placed)),
            "placement_error_p90": float(np.percentile(placed, 90)),
            "placement_error_max": float(placed.max()),
        }
    return out


def policy_errors(config, cut, policy: str, capacity: int) -> dict:
    run_config = config.with_overrides(**{"filter.capacity": capacity})
    selector = resolve(policy, run_config, TRAINING_TASK, 0).members[0][1]
    run_config = effective_config(selector, run_config)
    results = [
        run_replay(run_config, s, selector, segment_uniforms(0, s, config.world.n_landmarks))
        for s in cut
    ]
    errors = np.array([r.error for r in results])
    values = [nees(r, slice(s.selection_periods, None)) for r, s in zip(results, cut, strict=True)]
    return {
        "error": float(np.mean(errors)),
        "nees_mean": float(np.mean([np.mean(v) for v in values])),
        "gated": int(sum(r.gated for r in results)),
        "inflated": int(sum(r.inflated for r in results)),
    }


# (observation noise scale, initialisation noise scale, robust update probability); the
# first point is the filter before the fit
GRID = [
    (1.0, 1.0, 0.0),
    (3.0, 1.0, 0.0),
    (4.0, 1.0, 0.0),
    (5.0, 1.0, 0.0),
    (6.0, 1.0, 0.0),
    (4.0, 2.0, 0.0),
    (4.0, 1.0, 0.9),
]
GRID_FIELDS = (
    "filter.observation_noise_scale",
    "filter.init_noise_scale",
    "filter.robust_probability",
)


def fit(config, logs, train: list[int], horizons: list[float], grid: list) -> dict:
    """Every grid point on the training robots' windows, every landmark integrated."""
    train_logs = [log for log in logs if log.robot in train]
    cuts = {h: cut_run(train_logs, config, h, SELECTION_FRACTION) for h in horizons}
    rows = []
    for values in grid:
        point = dict(zip(GRID_FIELDS, values, strict=True))
        candidate = config.with_overrides(**point)
        row = {"point": point, "horizons": {}}
        for h, cut in cuts.items():
            row["horizons"][str(h)] = {
                "all": policy_errors(candidate, cut, "all", config.world.n_landmarks),
            }
        row["all_mean_error"] = float(
            np.mean([v["all"]["error"] for v in row["horizons"].values()])
        )
        print(json.dumps(row), flush=True)
        rows.append(row)
    best = min(rows, key=lambda r: r["all_mean_error"])
    return {"train_robots": train, "horizons": horizons, "rows": rows, "chosen": best["point"]}


def markdown(report: dict) -> str:
    lines = [
        "# Real-data diagnosis (MRCLAM)",
        "",
        f"Data: `{report['data']}`; training robots "
        f"{report['train_robots']} (fits use only these); test robots {report['test_robots']}.",
        "",
    ]
    if "observations" not in report:
        report["observations"] = {}
    lines += [
        "## 1. Observations against Vicon and the surveyed landmarks",
        "",
        "| robot | obs | range bias | range rstd | p90 | >0.5 m | bearing bias | bearing rstd "
        "| lag-1 s corr. range / bearing | first reading rstd / p90 | later rstd / p90 "
        "| time offset | mislabelled |",
        "|" + "---|" * 13,
    ]
    for robot, s in report["observations"].items():
        lines.append(
            f"| {robot} | {s['observations']} | {s['range_bias']:+.3f} "
            f"| {s['range_robust_std']:.3f} "
            f"| {s['range_p90_abs']:.3f} | {100 * s['range_beyond_0.5m']:.1f}% "
            f"| {s['bearing_bias']:+.4f} | {s['bearing_robust_std']:.4f} "
            f"| {s['range_lag_correlation']:.2f} / {s['bearing_lag_correlation']:.2f} "
            f"| {s['first_range_robust_std']:.3f} / {s['first_range_p90_abs']:.3f} "
            f"| {s['later_range_robust_std']:.3f} / {s['later_range_p90_abs']:.3f} "
            f"| {s['time_offset_s']:+.3f} s "
            f"| {s['mislabelled']} ({100 * s['mislabelled_share']:.1f}%) |"
        )
    lines += ["", "## 2. The filter with every landmark (M = N), before and after the fit", ""]
    for name, block in report.get("filter", {}).items():
        lines += [
            f"### {name}",
            "",
            "| horizon | robot | windows | error [m] | NEES mean / median "
            "| gated | gated of landmarks placed > 0.5 m off "
            "| placement error median / p90 / max |",
            "|" + "---|" * 8,
        ]
        for h, robots in block.items():
            for robot, r in robots.items():
                lines.append(
                    f"| {h} s | {robot} | {r['windows']} | {r['error']:.3f} "
                    f"| {r['nees_mean']:.1f} / {r['nees_median']:.1f} | {r['gated']} "
                    f"| {r['gated_of_landmarks_placed_over_0.5m_off']} "
                    f"| {r['placement_error_median']:.2f} / {r['placement_error_p90']:.2f} / "
                    f"{r['placement_error_max']:.2f} |"
                )
        lines.append("")
    if "fit" in report:
        f = report["fit"]
        lines += [
            "## 3. The fit on the training robots",
            "",
            "| observation noise scale | init noise scale | robust p | "
            + " | ".join(f"all: error / NEES / gated at {h:g} s" for h in f["horizons"])
            + " | all, mean |",
            "|" + "---|" * (4 + len(f["horizons"])),
        ]
        for row in f["rows"]:
            p = row["point"]
            cells = [
                f"{v['all']['error']:.3f} / {v['all']['nees_mean']:.1f} / {v['all']['gated']}"
                for v in row["horizons"].values()
            ]
            lines.append(
                f"| {p['filter.observation_noise_scale']:g} | {p['filter.init_noise_scale']:g} "
                f"| {p['filter.robust_probability']:g} | "
                + " | ".join(cells)
                + f" | {row['all_mean_error']:.3f} |"
            )
        lines += [
            "",
            f"Chosen (lowest mean all-landmark error on the training robots): "
            f"`{json.dumps(f['chosen'])}`",
            "",
        ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, type=Path)
    parser.add_argument(
        "--config",
        type=Path,
        default=ROOT / "lmsel" / "data" / "mrclam.toml",
        help="the filter after the fit (part 2 also runs it with the options "
        "of the fit at their defaults)",
    )
    parser.add_argument("--train-robots", default="1,2,3,4")
    parser.add_argument("--horizons", default="180,300")
    parser.add_argument(
        "--parts", default="observations,filter,fit",
        help="which parts to run (each writes OUT/<part>.json; the report is rebuilt from "
        "every part's file in OUT)",
    )  # fmt: skip
    parser.add_argument(
        "--points", default=None, help="the fit's grid points to run, by index (default: all)"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "realdata-diagnosis")
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    train = [int(r) for r in args.train_robots.split(",")]
    horizons = [float(h) for h in args.horizons.split(",")]
    logs = load_run(args.data)
    fitted = load_config(args.config)
    before = fitted.with_overrides(**dict(zip(GRID_FIELDS, GRID[0], strict=True)))
    args.out.mkdir(parents=True, exist_ok=True)
    if "observations" in parts:
        stats = {log.robot: observation_statistics(log) for log in logs}
        write_text(args.out / "observations.json", json.dumps(stats, indent=1) + "\n")
    runs = {
        "filter-before": ("before (the fit's options at their defaults)", before, False),
        "filter-oracle": (
            "before, with an oracle map (landmarks placed at the survey)",
            before,
            True,
        ),
        "filter-after": (f"after ({args.config.name} as shipped)", fitted, False),
    }
    for part, (name, config, oracle) in runs.items():
        if part in parts or "filter" in parts:
            block = {f"{h:g}": filter_diagnosis(config, logs, h, oracle) for h in horizons}
            write_text(args.out / f"{part}.json", json.dumps({name: block}, indent=1) + "\n")
            print(name, json.dumps(block), flush=True)
    if "fit" in parts:  # one file per grid point, so that points can run in parallel
        points = range(len(GRID)) if args.points is None else map(int, args.points.split(","))
        for index in points:
            row = fit(before, logs, train, horizons, [GRID[index]])["rows"][0]
            write_text(args.out / f"fit-{index}.json", json.dumps(row, indent=1) + "\n")
    report = {
        "data": str(args.data),
        "train_robots": train,
        "test_robots": [log.robot for log in logs if log.robot not in train],
    }
    if (args.out / "observations.json").exists():
        report["observations"] = json.loads((args.out / "observations.json").read_text())
    rows = [
        json.loads((args.out / f"fit-{i}.json").read_text())
        for i in range(len(GRID))
        if (args.out / f"fit-{i}.json").exists()
    ]
    if rows:
        best = min(rows, key=lambda r: r["all_mean_error"])
        report["fit"] = {"horizons": horizons, "rows": rows, "chosen": best["point"]}
    report["filter"] = {}
    for part in runs:
        if (args.out / f"{part}.json").exists():
            report["filter"].update(json.loads((args.out / f"{part}.json").read_text()))
    write_text(args.out / "diagnosis.md", markdown(report))
    print(f"wrote {args.out}/diagnosis.md")


if __name__ == "__main__":
    main()
