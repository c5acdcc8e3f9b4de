"""Q-function query time against 100k points per action tree.

    python benchmarks/bench_qfunction.py [--points 100000] [--dim 4]

The insertion buffer cycles between empty and 10% of the tree (then the tree is rebuilt), so
the query is timed with the buffer empty, at 5% (the average) and at 9.5%. Reported: one
state against both actions (what a decision costs), per (state, action), and per state in a
batch of 256. Best of 7 rounds, interleaved.
"""

import argparse
import json
import time

import _single_core  # noqa: F401  (must precede numpy)
import numpy as np

from lmsel.learning.qfunction import KnnQ


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--dim", type=int, default=4)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    n, dim = args.points, args.dim
    base = KnnQ(dim)
    base.insert(rng.random((2 * n, dim)), np.arange(2 * n) % 2 == 0, rng.normal(size=2 * n))
    cases = {}
    for share in (0.0, 0.05, 0.095):
        q = KnnQ.from_arrays(base.to_arrays(), dim=dim)
        extra = int(share * n)
        if extra:
            q.insert(
                rng.random((2 * extra, dim)),
                np.arange(2 * extra) % 2 == 0,
                rng.normal(size=2 * extra),
            )
        cases[share] = q
    states = rng.random((2000, dim))
    batch = rng.random((256, dim))
    best = {share: [float("inf"), float("inf")] for share in cases}
    for _ in range(7):
        for share, q in cases.items():
            start = time.perf_counter()
            for state in states:
                q.query_one(state)
            best[share][0] = min(best[share][0], (time.perf_counter() - start) / len(states))
            start = time.perf_counter()
            q.query(batch)
            best[share][1] = min(best[share][1], (time.perf_counter() - start) / len(batch))
    for share, (one, batched) in best.items():
        print(
            json.dumps(
                {
                    "points_per_tree": n,
                    "dim": dim,
                    "buffer_share": share,
                    "one_state_both_actions_us": round(one * 1e6, 1),
                    "per_state_action_us": round(one * 1e6 / 2, 1),
                    "batched_256_per_state_us": round(batched * 1e6, 1),
                }
            )
        )


if __name__ == "__main__":
    main()
