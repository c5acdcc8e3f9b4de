"""Episodes per second of the numpy, exact and c engines, side by side in one process.

Whole single-goal episodes (N=50, M=10) with the reference compressed policy, world
included, on one core; the engines take turns on the same episode indices so that machine
noise hits them alike. ``--policy FILE --capacity M`` takes another compressed policy (a
replacing one's built-in replacement included). Each engine's mean error and evictions over
the episodes it ran are reported beside its speed, so that agreement is seen too.
Usage: python benchmarks/bench_engines.py [--episodes 60] [--policy FILE --capacity M]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import _single_core  # noqa: F401  (first: BLAS on one thread, as the command line runs it)
import numpy as np

from lmsel.compression.mlp_policy import MlpPolicy, load_compressed, selector_of
from lmsel.config import Config
from lmsel.exact.episode import run_firmware_episode
from lmsel.exact.firmware import FirmwareModel
from lmsel.native.engine import FusedEngine
from lmsel.native.firmware import CFirmware
from lmsel.native.request import spec_from_request
from lmsel.seeding import Purpose, episode_seed
from lmsel.tasks import run_episode


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--scalar", choices=("float", "double"), default="float")
    parser.add_argument("--policy", default=None, help="a compressed policy (default: reference)")
    parser.add_argument("--capacity", type=int, default=None, help="M (default: the config's)")
    parser.add_argument("--out", default="results/bench-engines.json")
    args = parser.parse_args()
    config = Config()
    if args.capacity is not None:
        config = config.with_overrides(**{"filter.capacity": args.capacity})
    spec = spec_from_request(config, args.policy, args.scalar)
    policy = load_compressed(Path(args.policy)) if args.policy else None
    selector = (
        selector_of(policy.name, policy, spec.config, spec.task) if policy
        else MlpPolicy("reference", np.array(spec.theta), spec.features)
    )  # fmt: skip
    model, compiled = FirmwareModel(spec), CFirmware(spec)
    fused = FusedEngine(spec, native=compiled.native)
    engines = {
        "numpy": lambda s: run_episode(spec.config, spec.task, selector, s),
        "exact": lambda s: run_firmware_episode(spec.config, spec.task, model, s),
        # the compiled firmware stepped from Python, the world in Python (lmsel verify's mode)
        "c-stepped": lambda s: run_firmware_episode(spec.config, spec.task, compiled, s),
        # the c engine: whole episodes in C
        "c": fused.run,
    }
    times: dict[str, list[float]] = {name: [] for name in engines}
    outcomes: dict[str, dict] = {name: {} for name in engines}  # index -> (error, evictions)
    for i in range(args.episodes):
        seed = episode_seed(0, Purpose.EVALUATION, i)
        for name, run in engines.items():
            if name == "exact" and i % 5:  # the model is slow: every fifth episode
                continue
            start = time.perf_counter()
            episode = run(seed)
            times[name].append(time.perf_counter() - start)
            outcomes[name][i] = (episode.error, episode.n_evicted)
    result = {
        name: {
            "episodes": len(t),
            "median_ms": 1e3 * float(np.median(t)),
            "episodes_per_s": 1.0 / float(np.median(t)),
            # against numpy on the episodes this engine ran: the largest error difference
            # and whether every episode made as many evictions
            "max_error_difference_vs_numpy": max(
                abs(error - outcomes["numpy"][i][0]) for i, (error, _) in outcomes[name].items()
            ),
            "same_evictions_as_numpy": all(
                n == outcomes["numpy"][i][1] for i, (_, n) in outcomes[name].items()
            ),
            "evictions": int(sum(n for _, n in outcomes[name].values())),
        }
        for name, t in times.items()
    }
    for name in ("exact", "c-stepped", "c"):
        result[f"{name}_over_numpy"] = (
            result[name]["episodes_per_s"] / result["numpy"]["episodes_per_s"]
        )
    result["scalar"] = args.scalar
    result["policy"] = args.policy or "reference"
    result["capacity"] = spec.capacity
    print(json.dumps(result, indent=1))
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
