"""Q-function query time against 100k points per action tree.

    python benchmarks/bench_qfunction.py [--points 100000 [26000 ...]] [--dim 4]

The insertion buffer cycles between empty and 10% of the tree (then the tree is rebuilt), so
the query is timed with the buffer empty, at 5% (the average) and at 9.5%. Reported: one
state against both actions (what a decision costs), per (state, action), and per state in a
batch of 256; and one state asked through the batched ``query`` (what ``query_one`` cost
before it had a path of its own, returning the same bits), timed alongside on the same
states. Best of 7 rounds, interleaved, so a noisy machine slows both alike.
"""

import argparse
import json
import time

import _single_core  # noqa: F401  (must precede numpy)
import numpy as np

from lmsel.learning.qfunction import KnnQ


def via_batch(q: KnnQ, state: np.ndarray) -> tuple[float, float]:
    """One state through the batched query: query_one's former body."""
    row = q.query(np.asarray(state, dtype=float)[None, :])[0]
    return float(row[0]), float(row[1])


def bench(n: int, dim: int) -> None:
    rng = np.random.default_rng(0)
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
    for q in cases.values():  # same answers, and the buffer's tree built before timing
        assert all(q.query_one(state) == via_batch(q, state) for state in states[:100])
    best = {share: [float("inf")] * 3 for share in cases}
    for _ in range(7):
        for share, q in cases.items():
            start = time.perf_counter()
            for state in states:
                q.query_one(state)
            best[share][0] = min(best[share][0], (time.perf_counter() - start) / len(states))
            start = time.perf_counter()
            for state in states:
                via_batch(q, state)
            best[share][1] = min(best[share][1], (time.perf_counter() - start) / len(states))
            start = time.perf_counter()
            q.query(batch)
            best[share][2] = min(best[share][2], (time.perf_counter() - start) / len(batch))
    for share, (one, one_batched, batched) in best.items():
        print(
            json.dumps(
                {
                    "points_per_tree": n,
                    "dim": dim,
                    "buffer_share": share,
                    "one_state_both_actions_us": round(one * 1e6, 1),
                    "per_state_action_us": round(one * 1e6 / 2, 1),
                    "one_state_via_batch_us": round(one_batched * 1e6, 1),
                    "speedup": round(one_batched / one, 2),
                    "batched_256_per_state_us": round(batched * 1e6, 1),
                }
            ),
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, nargs="+", default=[100_000])
    parser.add_argument("--dim", type=int, default=4)
    args = parser.parse_args()
    for n in args.points:
        bench(n, args.dim)


if __name__ == "__main__":
    main()
