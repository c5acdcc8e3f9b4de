"""Measure the distillation weightings on decision-log episodes (never test episodes).

For every run of the given training directories: log the greedy k-NN's decisions over
ROLLOUTS decision-log rollouts (as ``lmsel compress`` does), distil the network once per
weighting (no search), and evaluate each network and the k-NN on the guard's decision-log
episodes of that run, paired. Writes one JSON with the per-run means and the paired
network - k-NN differences; the README's weighting choice quotes it.

    python scripts/choose_weighting.py runs/knn-a runs/knn-b \\
        --out results/compression-small/weighting.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

from lmsel.compression.compress import (
    GUARD_FIRST,
    episode_errors,
    fit_network,
    knn_values,
    log_decisions,
    paired_difference,
)
from lmsel.compression.mlp_policy import MlpPolicy
from lmsel.compression.weighting import UNIFORM, WEIGHTINGS, decision_weights
from lmsel.config import from_mapping
from lmsel.io import write_json
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.policy_file import load_policy, run_dirs
from lmsel.native.search_runner import SearchRunner
from lmsel.tasks import make_task


def measure_run(run_dir: Path, rollouts: int, episodes: int, scalar: str) -> dict:
    loaded = load_policy(run_dir)
    m = loaded.manifest
    config, task_name = from_mapping(m["training_config"]), m["task"]
    seed, run, n_visible = int(m["seed"]), int(m["run"]), float(m["n_visible"])
    runner = SearchRunner("c", scalar)
    recording = KnnPolicy("knn", loaded.q, loaded.features, n_visible, epsilon=0.0, record=True)
    states, actions = log_decisions(config, task_name, recording, seed, run, rollouts, runner)
    values = knn_values(loaded.q, states)
    task = make_task(config, task_name)
    knn = KnnPolicy("knn", loaded.q, loaded.features, n_visible, epsilon=0.0)
    knn_errors = episode_errors(config, task, knn, runner, seed, run, GUARD_FIRST, episodes)
    record = {"run": str(run_dir), "task": task_name, "decisions": len(states)}
    record["knn"] = float(knn_errors.mean())
    for weighting in WEIGHTINGS:
        weights = decision_weights(weighting, values)
        theta, fit = fit_network(
            states, actions, seed, run, weights=None if weighting == UNIFORM else weights
        )
        network = MlpPolicy(weighting, theta, loaded.features)
        errors = episode_errors(config, task, network, runner, seed, run, GUARD_FIRST, episodes)
        record[weighting] = {
            "mean": float(errors.mean()),
            "minus_knn": paired_difference(errors, knn_errors),
            "train_accuracy": fit["train_accuracy"],
        }
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("training_dirs", nargs="+")
    parser.add_argument("--out", required=True)
    parser.add_argument("--rollouts", type=int, default=1000)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--scalar", default="float")
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args()
    runs = [run for folder in args.training_dirs for run in run_dirs(Path(folder))]
    start = time.perf_counter()
    records = Parallel(n_jobs=args.jobs, backend="loky")(
        delayed(measure_run)(run, args.rollouts, args.episodes, args.scalar) for run in runs
    )
    summary = {
        weighting: {
            "mean_minus_knn": float(np.mean([r[weighting]["minus_knn"]["mean"] for r in records])),
            "worst_minus_knn": float(max(r[weighting]["minus_knn"]["mean"] for r in records)),
        }
        for weighting in WEIGHTINGS
    }
    write_json(
        Path(args.out),
        {
            "rollouts": args.rollouts,
            "episodes": args.episodes,
            "scalar": args.scalar,
            "episode_indices": f"decision-log {GUARD_FIRST} + i",
            "runs": records,
            "summary": summary,
            "seconds": time.perf_counter() - start,
        },
    )
    for r in records:
        cells = "  ".join(
            f"{w} {r[w]['mean']:.3f} ({r[w]['minus_knn']['mean']:+.3f})" for w in WEIGHTINGS
        )
        print(f"{r['task']:12s} {Path(r['run']).name}: k-NN {r['knn']:.3f}  {cells}")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
