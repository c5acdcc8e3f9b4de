"""Median wall time of one whole episode (world + filter + controller + selector), one core.

    python benchmarks/bench_episode.py [--episodes 200] [--task single-goal]

Each policy runs the same episodes (seeds 0..E-1 of evaluation seed 0); the policies are
interleaved episode by episode so that machine noise hits them alike.
"""

import argparse
import json
import platform
import time

import _single_core  # noqa: F401  (must precede numpy)
import numpy as np

from lmsel import __version__
from lmsel.config import Config
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors import build_selector
from lmsel.selectors.registry import effective_config
from lmsel.tasks import make_task, run_episode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--task", default="single-goal")
    parser.add_argument("--policies", default="m-first,equidistant,random,none")
    args = parser.parse_args()
    base = Config().with_overrides(**{"task.name": args.task})
    policies = args.policies.split(",")
    runners = []
    for name in policies:
        selector = build_selector(name, base, args.task, 0)
        config = effective_config(selector, base)
        runners.append((name, config, make_task(config), selector))
    times = {name: [] for name in policies}
    for _name, config, task, selector in runners:  # warm-up
        run_episode(config, task, selector, episode_seed(0, Purpose.CALIBRATION, 0))
    for i in range(args.episodes):
        seed = episode_seed(0, Purpose.EVALUATION, i)
        for name, config, task, selector in runners:
            start = time.perf_counter()
            run_episode(config, task, selector, seed)
            times[name].append(time.perf_counter() - start)
    report = {
        "benchmark": "episode",
        "task": args.task,
        "episodes": args.episodes,
        "landmarks": base.world.n_landmarks,
        "capacity": base.filter.capacity,
        "version": __version__,
        "machine": platform.processor() or platform.machine(),
        "median_ms": {n: round(1e3 * float(np.median(t)), 2) for n, t in times.items()},
        "p90_ms": {n: round(1e3 * float(np.percentile(t, 90)), 2) for n, t in times.items()},
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
