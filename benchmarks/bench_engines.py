"""Episodes per second of the numpy, exact and c engines, side by side in one process.

Whole single-goal episodes (N=50, M=10) with the reference compressed policy, world
included, on one core; the engines take turns on the same episode indices so that machine
noise hits them alike. Usage: python benchmarks/bench_engines.py [--episodes 60]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from lmsel.compression.mlp_policy import MlpPolicy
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
    parser.add_argument("--out", default="results/bench-engines.json")
    args = parser.parse_args()
    spec = spec_from_request(Config(), None, args.scalar)
    selector = MlpPolicy("reference", np.array(spec.theta), spec.features)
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
    for i in range(args.episodes):
        seed = episode_seed(0, Purpose.EVALUATION, i)
        for name, run in engines.items():
            if name == "exact" and i % 5:  # the model is slow: every fifth episode
                continue
            start = time.perf_counter()
            run(seed)
            times[name].append(time.perf_counter() - start)
    result = {
        name: {
            "episodes": len(t),
            "median_ms": 1e3 * float(np.median(t)),
            "episodes_per_s": 1.0 / float(np.median(t)),
        }
        for name, t in times.items()
    }
    for name in ("exact", "c-stepped", "c"):
        result[f"{name}_over_numpy"] = (
            result[name]["episodes_per_s"] / result["numpy"]["episodes_per_s"]
        )
    result["scalar"] = args.scalar
    print(json.dumps(result, indent=1))
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
