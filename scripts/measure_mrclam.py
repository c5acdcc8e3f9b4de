"""Measure, from the MRCLAM logs, what a simulation matched to them must use.

From every robot of a run: the observation errors against the range and bearing predicted
from the Vicon poses (median, robust standard deviation 1.4826 MAD, 90th percentile), the
sensor's observed range and bearing extents, the odometry's speed and turn-rate limits, the
odometry's errors over control periods of dt against the Vicon motion (speed error relative
to speed, turn error per period, and the mean heading drift per metre), and the landmark
layout. Prints a JSON report; with --toml, also writes the matched simulation's
config.
Usage (from the repository root):
    python scripts/measure_mrclam.py --data ../shared/data/mrclam/Dataset7 \
        --toml configs/mrclam.toml
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from lmsel.config import Config, to_toml
from lmsel.io import write_text
from lmsel.tasks.replay import mean_controls
from lmsel.world.mrclam import load_run


def robust_std(values: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def observation_errors(log):
    pose = log.pose_at(log.times)
    target = log.landmarks[log.landmark_ids]
    dx, dy = target[:, 0] - pose[:, 0], target[:, 1] - pose[:, 1]
    return log.ranges - np.hypot(dx, dy), wrap(log.bearings - (np.arctan2(dy, dx) - pose[:, 2]))


def odometry_errors(log, dt: float):
    start, stop = max(log.odometry[0, 0], log.groundtruth[0, 0]), log.odometry[-1, 0]
    edges = np.arange(start, stop, dt)
    controls = mean_controls(log.odometry, edges)
    truth = log.pose_at(edges)
    step = truth[1:, :2] - truth[:-1, :2]
    heading = truth[:-1, 2] + 0.5 * wrap(truth[1:, 2] - truth[:-1, 2])
    forward = step[:, 0] * np.cos(heading) + step[:, 1] * np.sin(heading)  # m per period
    turn = wrap(truth[1:, 2] - truth[:-1, 2])  # rad per period
    v, w = controls[:, 0], controls[:, 1]
    moving = v > 0.02
    speed_rel = (forward[moving] / dt - v[moving]) / v[moving]
    turn_err = turn - w * dt
    distance = np.abs(forward).sum()
    return {
        "speed_error_relative_std": robust_std(speed_rel),
        "turn_error_std_per_period": robust_std(turn_err),
        "turn_error_std_per_metre_moving": robust_std(turn_err[moving] / (v[moving] * dt)),
        "drift_rad_per_m": float(turn_err.sum() / max(distance, 1e-9)),
        "distance_m": float(distance),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, type=Path)
    parser.add_argument("--dt", type=float, default=0.5)
    parser.add_argument("--toml", type=Path, default=None)
    args = parser.parse_args()
    logs = load_run(args.data)
    report = {"robots": {}}
    all_range, all_bearing = [], []
    for log in logs:
        dr, db = observation_errors(log)
        good = (np.abs(dr) < 1.0) & (np.abs(db) < 0.2)  # leave the misidentified targets out
        all_range.append(dr[good])
        all_bearing.append(db[good])
        report["robots"][log.robot] = {
            "observations": len(dr),
            "outliers": int((~good).sum()),
            "range_error_median": float(np.median(dr[good])),
            "range_error_robust_std": robust_std(dr[good]),
            "range_error_p90_abs": float(np.percentile(np.abs(dr[good]), 90)),
            "bearing_error_median": float(np.median(db[good])),
            "bearing_error_robust_std": robust_std(db[good]),
            "bearing_error_p90_abs": float(np.percentile(np.abs(db[good]), 90)),
            "max_speed": float(log.odometry[:, 1].max()),
            "max_turn_rate": float(np.abs(log.odometry[:, 2]).max()),
            "range_min_max": [float(log.ranges.min()), float(log.ranges.max())],
            "bearing_min_max": [float(log.bearings.min()), float(log.bearings.max())],
            **odometry_errors(log, args.dt),
            "dropped": log.dropped,
        }
    rows = list(report["robots"].values())
    dr, db = np.concatenate(all_range), np.concatenate(all_bearing)
    lm = logs[0].landmarks
    # The noise std for the simulation: the Gaussian that has the pooled 90th percentile of the
    # absolute error (1.645 std), wider than the robust std because the errors have heavy tails
    # and per-robot biases (Robot4's bearings, for one).
    pooled = {
        "range_noise": float(np.percentile(np.abs(dr), 90) / 1.645),
        "bearing_noise": float(np.percentile(np.abs(db), 90) / 1.645),
        "range_error_robust_std": robust_std(dr),
        "bearing_error_robust_std": robust_std(db),
        "max_range": max(r["range_min_max"][1] for r in rows),
        "min_range": min(r["range_min_max"][0] for r in rows),
        "fov": 2 * max(max(abs(b) for b in r["bearing_min_max"]) for r in rows),
        "max_speed": max(r["max_speed"] for r in rows),
        "max_turn_rate": max(r["max_turn_rate"] for r in rows),
        "speed_noise": float(np.median([r["speed_error_relative_std"] for r in rows])),
        "turn_noise_per_metre": float(
            np.median([r["turn_error_std_per_metre_moving"] for r in rows])
        ),
        "drift": float(np.median([r["drift_rad_per_m"] for r in rows])),
        "landmarks_x": [float(lm[:, 0].min()), float(lm[:, 0].max())],
        "landmarks_y": [float(lm[:, 1].min()), float(lm[:, 1].max())],
    }
    report["pooled"] = pooled
    print(json.dumps(report, indent=1))
    if args.toml:
        # The room, shifted so that the simulated arena starts at (0, 0) with a 0.5 m margin.
        width = pooled["landmarks_x"][1] - pooled["landmarks_x"][0] + 1.0
        height = pooled["landmarks_y"][1] - pooled["landmarks_y"][0] + 1.0
        config = Config().with_overrides(
            **{
                "world.width": round(width, 2),
                "world.height": round(height, 2),
                "world.n_landmarks": len(lm),
                "world.start": (round(width / 2, 2), 1.0),
                "world.goal": (round(width / 2, 2), round(height - 1.0, 2)),
                "sensor.max_range": round(pooled["max_range"], 2),
                "sensor.min_range": round(pooled["min_range"], 2),
                "sensor.fov": round(pooled["fov"], 3),
                "sensor.range_noise": round(pooled["range_noise"], 3),
                "sensor.bearing_noise": round(pooled["bearing_noise"], 4),
                "robot.dt": args.dt,
                "robot.max_speed": round(pooled["max_speed"], 3),
                "robot.max_turn_rate": round(pooled["max_turn_rate"], 3),
                "robot.speed_noise": round(pooled["speed_noise"], 3),
                "robot.turn_noise_per_metre": round(pooled["turn_noise_per_metre"], 3),
                "robot.drift": round(pooled["drift"], 4),
                "filter.gate_probability": 0.999,
            }
        )
        write_text(args.toml, to_toml(config))
        print(f"wrote {args.toml}")


if __name__ == "__main__":
    main()
