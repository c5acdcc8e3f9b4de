"""Training throughput and the learning overhead.

    python benchmarks/bench_training.py [--episodes 1000] [--features 4]

One training run (one core). Time is split into the learning part (feature extraction and
Q-queries at every decision, insertion and tree rebuilds after every episode) and the rest of
the episode (world, filter, controller): the overhead is learning / rest.
"""

import argparse
import json
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import _single_core  # noqa: F401  (must precede numpy)

from lmsel.config import Config
from lmsel.learning import training
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.qfunction import KnnQ

clock = {"decide": 0.0, "insert": 0.0}


class TimedPolicy(KnnPolicy):
    def decide(self, context):
        start = time.perf_counter()
        answer = super().decide(context)
        clock["decide"] += time.perf_counter() - start
        return answer


class TimedQ(KnnQ):
    def insert(self, *args):
        start = time.perf_counter()
        super().insert(*args)
        clock["insert"] += time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--features", type=int, default=4)
    parser.add_argument("--task", default="single-goal")
    args = parser.parse_args()
    config = Config().with_overrides(
        **{
            "learning.episodes": args.episodes,
            "learning.features": args.features,
            "learning.checkpoint_every": 10**9,
        }
    )
    training.KnnPolicy = TimedPolicy
    training.KnnQ = TimedQ
    with TemporaryDirectory() as tmp:
        spec = training.TrainingSpec(config, args.task, 0, 1, Path(tmp))
        n_visible, r_prior = training.calibrate(spec)
        start = time.perf_counter()
        training.train_run(spec, 0, n_visible, r_prior)
        total = time.perf_counter() - start
    learning = clock["decide"] + clock["insert"]
    print(
        json.dumps(
            {
                "task": args.task,
                "features": args.features,
                "episodes": args.episodes,
                "episodes_per_s_per_core": round(args.episodes / total, 1),
                "total_s": round(total, 1),
                "decisions_s": round(clock["decide"], 2),
                "inserts_s": round(clock["insert"], 2),
                "learning_overhead_vs_simulation": round(learning / (total - learning), 3),
            }
        )
    )


if __name__ == "__main__":
    main()
