"""The network fit's allocations: page faults and CPU of one iRprop+ restart, side by side.

    python benchmarks/bench_compression_fit.py [--decisions 40000] [--rounds 2] [--no-dask]

The loss as plain numpy expressions (fresh temporaries every epoch) against ``CrossEntropy``
(intermediates written in place; the same bits), each in this process and in a Dask worker
(a LocalCluster of one single-threaded worker process), interleaved round by round. Page
faults and CPU come from getrusage, so a busy machine changes them little. One JSON line per
measurement.
"""

import argparse
import json

import _single_core  # noqa: F401  (must precede numpy)


def fit_once(decisions: int, in_place: bool) -> dict:
    """One restart of the compression fit on synthetic decisions; its getrusage deltas."""
    import resource

    import numpy as np

    from lmsel.compression.network import (
        CrossEntropy,
        parameter_count,
        reference_loss_and_gradient,
    )
    from lmsel.compression.rprop import irprop_plus

    rng = np.random.default_rng(np.random.SeedSequence(0))
    x = rng.random((decisions, 4))
    t = ((x[:, 0] + 0.3 * rng.standard_normal(decisions)) < 0.5).astype(float)

    def plain(theta):
        return reference_loss_and_gradient(theta, x, t)

    objective = CrossEntropy(x, t) if in_place else plain
    theta = rng.uniform(-0.5, 0.5, parameter_count(4))
    before = resource.getrusage(resource.RUSAGE_SELF)
    result = irprop_plus(objective, theta)
    after = resource.getrusage(resource.RUSAGE_SELF)
    return {
        "epochs": result.epochs,
        "loss_hex": float(result.loss).hex(),
        "page_faults": after.ru_minflt - before.ru_minflt,
        "user_s": round(after.ru_utime - before.ru_utime, 2),
        "system_s": round(after.ru_stime - before.ru_stime, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=40000)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--no-dask", action="store_true")
    args = parser.parse_args()
    client = None
    if not args.no_dask:
        from distributed import Client, LocalCluster

        cluster = LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
            silence_logs=40,
        )  # fmt: skip
        client = Client(cluster)
    try:
        for round_ in range(args.rounds):
            for in_place in (False, True):
                places = [("process", lambda ip=in_place: fit_once(args.decisions, ip))]
                if client is not None:
                    places.append(
                        ("dask worker", lambda ip=in_place: client.submit(
                            fit_once, args.decisions, ip, pure=False).result())
                    )  # fmt: skip
                for where, run in places:
                    record = {"round": round_, "loss": "in place" if in_place else "plain"}
                    record.update(where=where, decisions=args.decisions, **run())
                    print(json.dumps(record), flush=True)
    finally:
        if client is not None:
            client.close()
            cluster.close()


if __name__ == "__main__":
    main()
