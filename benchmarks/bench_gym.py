"""The cost of one Gymnasium step (one decision) of lmsel.gym, on the numpy and c engines.

For each engine, three ways to run the same evaluation episodes with the same decisions
(accept when the landmark's first reserved uniform is below 0.3), taking turns per episode
so that machine noise hits them alike, on one core:

* ``engine``: the engine's own episode loop calling a Python selector (what ``lmsel
  evaluate`` does); its time per decision is the engine's per-decision time, the floor;
* ``gym``: ``LandmarkSelectionEnv`` reset + one ``step`` per decision (the episode paused in
  a greenlet at each decision);
* ``thread`` (c only): the alternative design, the compiled episode in a worker thread whose
  decide callback hands the features over a queue and waits for the action.

Per decision = the total time over the total number of decisions (the episode's simulation
between decisions included). Usage: python benchmarks/bench_gym.py [--episodes 200]
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import sys
import threading
import time

import _single_core  # noqa: F401  (first: BLAS on one thread)
import numpy as np

from lmsel.features import FeatureSpec
from lmsel.gym import LandmarkSelectionEnv
from lmsel.native.engine import FirmwareRunner
from lmsel.seeding import Purpose, episode_seed
from lmsel.tasks import episode_function


def rule(uniforms) -> bool:
    return bool(uniforms[0] < 0.3)


class RuleSelector:
    name = "rule"

    def __init__(self, features: FeatureSpec, answer=None):
        self.features = features
        self.answer = answer or (lambda state, uniforms: rule(uniforms))

    def reset(self, info) -> None:
        pass

    def decide(self, context) -> bool:
        return self.answer(self.features(context), context.uniforms)

    def decide_state(self, state, uniforms) -> bool:
        return self.answer(state, uniforms)


class ThreadedEpisodes:
    """The compiled episodes in one worker thread; each decision crosses to the caller and
    back through two queues (a wait on each side, the GIL handed over twice)."""

    def __init__(self, env: LandmarkSelectionEnv):
        self.to_agent: queue.SimpleQueue = queue.SimpleQueue()
        self.to_episode: queue.SimpleQueue = queue.SimpleQueue()
        selector = RuleSelector(env.features, self._ask)
        runner = FirmwareRunner(env.engine, env.scalar)
        self.run = episode_function(env.config, env.task, selector, runner)
        self.seeds: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=self._work, daemon=True).start()

    def _ask(self, state, uniforms) -> bool:
        self.to_agent.put(("decision", np.array(state, dtype=float), np.array(uniforms)))
        return self.to_episode.get()

    def _work(self) -> None:
        while True:
            seed = self.seeds.get()
            self.to_agent.put(("end", self.run(seed), None))

    def play(self, seed) -> int:
        """One episode with the rule as the agent; returns its number of decisions."""
        self.seeds.put(seed)
        decisions = 0
        while True:
            kind, _, uniforms = self.to_agent.get()
            if kind == "end":
                return decisions
            decisions += 1
            self.to_episode.put(rule(uniforms))


def play_gym(env: LandmarkSelectionEnv, index: int) -> int:
    _, info = env.reset(seed=index)
    while True:
        action = int(rule(info["uniforms"])) if info["decision"] >= 0 else 0
        _, _, terminated, _, info = env.step(action)
        if terminated:
            return len(info["accepted"])


def measure(engine: str, scalar: str, episodes: int) -> dict:
    env = LandmarkSelectionEnv(engine=engine, scalar=scalar)
    runner = None if engine == "numpy" else FirmwareRunner(engine, scalar)
    own = episode_function(env.config, env.task, RuleSelector(env.features), runner)
    ways = {
        "engine": lambda i: own(episode_seed(0, Purpose.EVALUATION, i)).decision_ids.size,
        "gym": lambda i: play_gym(env, i),
    }
    if engine == "c":
        threaded = ThreadedEpisodes(env)
        ways["thread"] = lambda i: threaded.play(episode_seed(0, Purpose.EVALUATION, i))
    seconds = dict.fromkeys(ways, 0.0)
    decisions = dict.fromkeys(ways, 0)
    for i in range(-3, episodes):  # three warm-up episodes
        for name, way in ways.items():
            start = time.perf_counter()
            count = way(max(i, 0))
            if i >= 0:
                seconds[name] += time.perf_counter() - start
                decisions[name] += count
    assert len(set(decisions.values())) == 1, decisions  # the same decisions every way
    count = decisions["engine"]
    result = {
        "engine": engine if engine == "numpy" else f"{engine}-{scalar}",
        "episodes": episodes,
        "decisions": count,
    }
    for name in ways:
        result[f"{name}_us_per_decision"] = 1e6 * seconds[name] / count
    for name in ways:
        if name != "engine":
            result[f"{name}_overhead_us"] = 1e6 * (seconds[name] - seconds["engine"]) / count
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200, help="c-engine episodes")
    parser.add_argument("--numpy-episodes", type=int, default=20)
    parser.add_argument("--scalar", choices=("float", "double"), default="double")
    parser.add_argument("--out", default="results/bench-gym.json")
    args = parser.parse_args()
    rows = [
        measure("numpy", args.scalar, args.numpy_episodes),
        measure("c", args.scalar, args.episodes),
    ]
    print(json.dumps(rows, indent=1))
    with open(args.out, "w") as handle:
        record = {
            "command": "python benchmarks/bench_gym.py " + " ".join(sys.argv[1:]),
            "load_average_1_5_15_min": os.getloadavg(),  # the machine is shared
            "rows": rows,
        }
        json.dump(record, handle, indent=1)


if __name__ == "__main__":
    main()
