"""Q-function query time against 100k points per action: KnnQ (Python) and CKnnQ (C).

    python benchmarks/bench_qfunction.py [--points 100000 [26000 ...]] [--dim 4] [--leaf 64]

The insertion buffer cycles between empty and 10% of the tree (then the tree is rebuilt), so
the query is timed with the buffer empty, at 5% (the average) and at 9.5%. Reported, per
decision (one state against both actions) and cache-cold (a different random state each
call): KnnQ.query_one; the same state through the batched KnnQ.query; CKnnQ.query_one (the C
through its cffi binding, one call per decision); and the C's own loop over the states
(lmsel_knn_query, no Python in between); and per state in a batch of 256 through KnnQ.query.
Best of 7 rounds, interleaved, so a noisy machine slows all alike. The C's answers are
checked against Python's, bit for bit, before timing.
"""

import argparse
import json
import time

import _single_core  # noqa: F401  (must precede numpy)
import numpy as np

from lmsel.learning.qfunction import KnnQ
from lmsel.native.knn import LEAF_SIZE, CKnnQ


def via_batch(q: KnnQ, state: np.ndarray) -> tuple[float, float]:
    """One state through the batched query."""
    row = q.query(np.asarray(state, dtype=float)[None, :])[0]
    return float(row[0]), float(row[1])


def bench(n: int, dim: int, leaf: int) -> None:
    rng = np.random.default_rng(0)
    base = KnnQ(dim)
    base.insert(rng.random((2 * n, dim)), np.arange(2 * n) % 2 == 0, rng.normal(size=2 * n))
    cases = {}
    for share in (0.0, 0.05, 0.095):
        arrays = base.to_arrays()
        q = KnnQ.from_arrays(arrays, dim=dim)
        c = CKnnQ.from_arrays(arrays, dim=dim, leaf=leaf)
        extra = int(share * n)
        if extra:
            batch = (
                rng.random((2 * extra, dim)),
                np.arange(2 * extra) % 2 == 0,
                rng.normal(size=2 * extra),
            )
            q.insert(*batch)
            c.insert(*batch)
        assert c.static_count == q.static_count and c.total == q.total
        cases[share] = (q, c)
    states = rng.random((2000, dim))
    batch = rng.random((256, dim))
    for q, c in cases.values():  # same answers, and the buffer's tree built before timing
        for state in states[:100]:
            expected = q.query_one(state)
            assert expected == via_batch(q, state)
            assert [v.hex() for v in c.query_one(state)] == [v.hex() for v in expected]
    best = {share: [float("inf")] * 5 for share in cases}

    def timed(slot: int, share: float, run, count: int) -> None:
        start = time.perf_counter()
        run()
        best[share][slot] = min(best[share][slot], (time.perf_counter() - start) / count)

    for _ in range(7):
        for share, (q, c) in cases.items():
            timed(0, share, lambda q=q: [q.query_one(s) for s in states], len(states))
            timed(1, share, lambda q=q: [via_batch(q, s) for s in states], len(states))
            timed(2, share, lambda c=c: [c.query_one(s) for s in states], len(states))
            timed(3, share, lambda c=c: c.query(states), len(states))
            timed(4, share, lambda q=q: q.query(batch), len(batch))
    for share, (one, one_batched, c_one, c_loop, batched) in best.items():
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
                    "c_leaf": leaf,
                    "c_one_state_both_actions_us": round(c_one * 1e6, 2),
                    "c_loop_in_c_per_state_us": round(c_loop * 1e6, 2),
                    "c_speedup": round(one / c_one, 1),
                }
            ),
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, nargs="+", default=[100_000])
    parser.add_argument("--dim", type=int, default=4)
    parser.add_argument("--leaf", type=int, default=LEAF_SIZE)
    args = parser.parse_args()
    for n in args.points:
        bench(n, args.dim, args.leaf)


if __name__ == "__main__":
    main()
