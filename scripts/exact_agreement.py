"""How closely the exact engine (the firmware model) follows the numpy research engine.

Runs the same evaluation episodes through both, with the reference compressed policy, and
reports: the share of episodes whose decision sequences are identical, the share of
decisions that agree (compared in order, up to the first difference in each episode), the
episode errors' differences, and the largest difference of the pose estimates (x, y, theta)
at any step of the episodes whose decisions all agree. The two engines differ in arithmetic
(float32 or float64 with own transcendentals and fixed summation order, against float64
with libm and LAPACK) in the filter and in the world's sensing and motion.
Usage: python scripts/exact_agreement.py --episodes 1000 --jobs 2
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from joblib import Parallel, delayed

from lmsel.compression.mlp_policy import MlpPolicy
from lmsel.config import Config
from lmsel.exact.episode import run_firmware_episode
from lmsel.exact.firmware import FirmwareModel
from lmsel.native.request import spec_from_request
from lmsel.seeding import Purpose, episode_seed
from lmsel.tasks import run_episode


def compare(scalar: str, indices, seed: int):
    spec = spec_from_request(Config(), None, scalar)
    model = FirmwareModel(spec)
    selector = MlpPolicy("reference", np.array(spec.theta), spec.features)
    rows = []
    for i in indices:
        s = episode_seed(seed, Purpose.EVALUATION, i)
        a = run_episode(spec.config, spec.task, selector, s, record=True)
        poses = []
        b = run_firmware_episode(
            spec.config,
            spec.task,
            model,
            s,
            on_step=lambda step, inputs, out, poses=poses: poses.append((out.x, out.y, out.theta)),
        )
        da = list(zip(a.decision_ids.tolist(), a.accepted.tolist(), strict=True))
        db = list(zip(b.decision_ids.tolist(), b.accepted.tolist(), strict=True))
        agree = 0
        for x, y in zip(da, db, strict=False):
            if x != y:
                break
            agree += 1
        pose_gap = (np.nan, np.nan)
        if da == db and a.steps == b.steps:
            ours = np.array(poses, dtype=float)
            theirs = a.trace.est_pose
            dtheta = ours[:, 2] - theirs[:, 2]
            dtheta -= 2 * np.pi * np.round(dtheta / (2 * np.pi))
            pose_gap = (
                float(np.max(np.hypot(*(ours[:, :2] - theirs[:, :2]).T))),
                float(np.max(np.abs(dtheta))),
            )
        rows.append((da == db, agree, max(len(da), len(db)), abs(a.error - b.error), *pose_gap))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--scalar", choices=("float", "double"), default="float")
    args = parser.parse_args()
    chunks = np.array_split(np.arange(args.episodes), args.jobs * 4)
    parts = Parallel(n_jobs=args.jobs)(delayed(compare)(args.scalar, c, args.seed) for c in chunks)
    rows = [r for p in parts for r in p]
    same = sum(r[0] for r in rows)
    agree = sum(r[1] for r in rows)
    total = sum(r[2] for r in rows)
    errors = np.array([r[3] for r in rows])
    print(
        json.dumps(
            {
                "scalar": args.scalar,
                "episodes": args.episodes,
                "identical_decision_sequences": same / len(rows),
                "decisions_agreeing": agree / total,
                "decisions": total,
                "episode_error_difference_median_m": float(np.median(errors)),
                "episode_error_difference_max_m": float(errors.max()),
                "pose_estimate_difference_max_m": float(np.nanmax([r[4] for r in rows])),
                "heading_estimate_difference_max_rad": float(np.nanmax([r[5] for r in rows])),
            }
        )
    )


if __name__ == "__main__":
    main()
