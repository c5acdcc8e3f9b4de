"""Fig. 7 per run at a small scale: each run's k-NN, distilled and searched network on the
same test episodes, on the firmware's c engine.

TRAINING is a training directory (``lmsel train``), COMPRESSED its ``lmsel compress`` output.
The distilled network is the one the compressed file records in ``training.distilled_parameters``
(the search's start). Per run: mean errors, network - k-NN with its 95% t-interval over the
paired test episodes, and the verdict (lost / tie / better beyond the interval).

    python scripts/compression_check.py runs/knn runs/mlp --episodes 200 --out check.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

from lmsel.compression.compress import paired_difference, verdict
from lmsel.compression.mlp_policy import MlpPolicy, load_compressed
from lmsel.config import from_mapping
from lmsel.evaluation.evaluate import run_episodes
from lmsel.features import FeatureSpec
from lmsel.io import write_json
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.policy_file import load_policy, run_dirs
from lmsel.tasks import make_task


def _theta(parameters: dict) -> np.ndarray:
    values = [v for row in parameters["w1"] for v in row] + parameters["b1"] + parameters["w2"]
    return np.array([float.fromhex(v) for v in [*values, parameters["b2"]]])


def check_run(run_dir: Path, compressed_path: Path, episodes: int, scalar: str) -> dict:
    loaded = load_policy(run_dir)
    m = loaded.manifest
    config, task_name = from_mapping(m["training_config"]), m["task"]
    task = make_task(config, task_name)
    compressed = load_compressed(compressed_path)
    features = FeatureSpec.for_scenario(compressed.features.names, config, task)
    training = compressed.manifest["training"]
    selectors = {
        "knn": KnnPolicy("knn", loaded.q, loaded.features, float(m["n_visible"]), epsilon=0.0),
        "distilled": MlpPolicy("distilled", _theta(training["distilled_parameters"]), features),
        "searched": MlpPolicy("searched", compressed.theta, features),
    }
    errors = {
        name: np.array(
            [row[0] for row in run_episodes(config, task_name, s, 0, range(episodes), "c", scalar)]
        )
        for name, s in selectors.items()
    }
    record = {"run": run_dir.name, "task": task_name, "knn": float(errors["knn"].mean())}
    for name in ("distilled", "searched"):
        difference = paired_difference(errors[name], errors["knn"])
        record[name] = {
            "mean": float(errors[name].mean()),
            "minus_knn": difference,
            "verdict": verdict(difference),
        }
    record["guard"] = training.get("guard")
    record["search"] = {k: training["search"][k] for k in ("start_error", "final_error")}
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("training")
    parser.add_argument("compressed")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--scalar", default="float")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    runs = run_dirs(Path(args.training))
    start = time.perf_counter()
    compressed = Path(args.compressed)
    records = Parallel(n_jobs=args.jobs, backend="loky")(
        delayed(check_run)(run, compressed / f"{run.name}.json", args.episodes, args.scalar)
        for run in runs
    )
    write_json(
        Path(args.out),
        {"episodes": args.episodes, "scalar": args.scalar, "seed": 0, "runs": records,
         "seconds": time.perf_counter() - start},
    )  # fmt: skip
    for r in records:
        cells = "  ".join(
            f"{n} {r[n]['mean']:.3f} {r[n]['minus_knn']['mean']:+.3f} "
            f"[{r[n]['minus_knn']['ci95'][0]:+.3f}, {r[n]['minus_knn']['ci95'][1]:+.3f}] "
            f"{r[n]['verdict']}"
            for n in ("distilled", "searched")
        )
        print(f"{r['task']:12s} {r['run']}: k-NN {r['knn']:.3f}  {cells}")
    print(json.dumps({"seconds": time.perf_counter() - start}))


if __name__ == "__main__":
    main()
