"""Training throughput of the numpy and c engines, and the fixed cost of a training command.

    python benchmarks/bench_training.py [--rounds 2] [--out results/bench_training.json]

Throughput: one training run (single-goal, N=50, M=10, 4-D features, one core) per engine,
the engines taking turns for ``--rounds`` rounds so that machine noise hits them alike; the
median episodes per second of each. The calibration rollouts are left out (they are the
fixed cost).

Fixed cost: whole ``lmsel train`` commands in fresh processes, a short and a long one per
engine, taking turns; the intercept of the line through their wall times is what a command
spends before its first episode (interpreter, imports, calibration, compile-cache lookup;
the cache is warm: the first round compiles, and is not counted).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import _single_core  # noqa: F401  (must precede numpy)

from lmsel.config import Config
from lmsel.learning import training
from lmsel.native.engine import FirmwareRunner

ENGINES = {"numpy": None, "c": FirmwareRunner("c", "float")}
# the paper trains 1000 episodes (the Q-function, and so a decision, grows as it learns)
EPISODES = {"numpy": 200, "c": 1000}
COMMAND_EPISODES = {"numpy": (1, 101), "c": (1, 1001)}


def config(episodes: int) -> Config:
    return Config().with_overrides(
        **{
            "learning.episodes": episodes,
            "learning.features": 4,
            "filter.capacity": 10,
            "learning.checkpoint_every": 10**9,
        }
    )


def throughput(rounds: int) -> dict:
    rates: dict[str, list[float]] = {name: [] for name in ENGINES}
    calibrated = {}
    for round_ in range(rounds + 1):  # round 0 warms up (compiles the c engine)
        for name, runner in ENGINES.items():
            episodes = EPISODES[name] if round_ else 5
            with TemporaryDirectory() as tmp:
                spec = training.TrainingSpec(
                    config(episodes), "single-goal", 0, 1, Path(tmp), runner
                )
                if name not in calibrated:
                    calibrated[name] = training.calibrate(spec)
                start = time.perf_counter()
                training.train_run(spec, 0, *calibrated[name])
                elapsed = time.perf_counter() - start
            if round_:
                rates[name].append(episodes / elapsed)
    result = {name: round(statistics.median(r), 1) for name, r in rates.items()}
    return {
        "episodes_per_s_per_core": result,
        "ms_per_episode": {name: round(1e3 / rate, 3) for name, rate in result.items()},
        "c_over_numpy": round(result["c"] / result["numpy"], 1),
        "episodes": EPISODES,
        "rounds": rounds,
    }


def command_seconds(engine: str, episodes: int) -> float:
    with TemporaryDirectory() as tmp:
        command = [
            sys.executable, "-m", "lmsel", "train", "--task", "single-goal", "--features",
            "4", "--episodes", str(episodes), "--runs", "1", "--seed", "1", "--out",
            str(Path(tmp) / "out"), "--engine", engine, "--quiet", "--jobs", "1",
        ]  # fmt: skip
        start = time.perf_counter()
        subprocess.run(command, check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
        return time.perf_counter() - start


def fixed_cost(rounds: int) -> dict:
    walls = {(name, n): [] for name in ENGINES for n in COMMAND_EPISODES[name]}
    for round_ in range(rounds + 1):
        for name in ENGINES:
            for n in COMMAND_EPISODES[name]:
                wall = command_seconds(name, n)
                if round_:
                    walls[name, n].append(wall)
    out = {}
    for name in ENGINES:
        short, long = COMMAND_EPISODES[name]
        t_short = statistics.median(walls[name, short])
        t_long = statistics.median(walls[name, long])
        per_episode = (t_long - t_short) / (long - short)
        out[name] = {
            "command_s": {str(short): round(t_short, 2), str(long): round(t_long, 2)},
            "before_first_episode_s": round(t_short - short * per_episode, 2),
            "per_episode_ms": round(1e3 * per_episode, 3),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", default="results/bench_training.json")
    args = parser.parse_args()
    result = {
        "scenario": "single-goal N=50 M=10, 4-D features, one core",
        "throughput": throughput(args.rounds),
        "fixed_cost": fixed_cost(args.rounds),
        "load_average_at_end": round(os.getloadavg()[0], 2),
    }
    text = json.dumps(result, indent=1)
    Path(args.out).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
