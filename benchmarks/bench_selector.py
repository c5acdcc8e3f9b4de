"""Per-decision cost and size: the k-NN policy against its 19-parameter compression (and,
with --policy, any policy beside them: issue 15's baselines with their parameters fixed,
e.g. --policy anticipatory:horizon=16:threshold=1, so that nothing is tuned here, or the
online planner, --policy planner:samples=16).

    python benchmarks/bench_selector.py --knn RUN_DIR --network RUN.json [--decisions 2000]
        [--policy SPEC ...]

Decision contexts are captured from real single-goal episodes (the filter is copied at each
first sighting), then both selectors decide on the same contexts: features plus k-NN
queries, against features plus the network. Best of 7 interleaved rounds.
"""

import argparse
import dataclasses
import json
import time
from pathlib import Path

import _single_core  # noqa: F401  (must precede numpy)

from lmsel.compression.mlp_policy import MlpPolicy, load_compressed
from lmsel.config import Config, from_mapping
from lmsel.evaluation.policies import resolve
from lmsel.features import FeatureSpec
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.policy_file import load_policy
from lmsel.native.engine import FirmwareRunner
from lmsel.native.planner import firmware_state
from lmsel.seeding import Purpose, episode_seed
from lmsel.tasks import EpisodeInfo, make_task, run_episode


class Capture:
    name = "capture"

    def __init__(self):
        self.contexts = []

    def reset(self, info):
        self.info = info

    def decide(self, context):
        self.contexts.append(dataclasses.replace(context, estimator=context.estimator.copy()))
        return context.uniforms[0] < 0.3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--knn", required=True, type=Path)
    parser.add_argument("--network", required=True, type=Path)
    parser.add_argument("--decisions", type=int, default=2000)
    parser.add_argument("--policy", action="append", default=[], help="a policy to time too")
    args = parser.parse_args()
    knn = load_policy(args.knn)
    network = load_compressed(args.network)
    config = (
        from_mapping(knn.manifest["training_config"])
        if knn.manifest.get("training_config")
        else Config()
    )
    task = make_task(config, "single-goal")
    features = FeatureSpec.for_scenario(knn.features.names, config, task)
    capture = Capture()
    i = 0
    while len(capture.contexts) < args.decisions:
        run_episode(config, task, capture, episode_seed(0, Purpose.CALIBRATION, i))
        i += 1
    contexts = capture.contexts[: args.decisions]
    info = EpisodeInfo(
        config.filter.capacity, config.world.n_landmarks, task.first_leg_length, task.name
    )
    selectors = {
        "knn": KnnPolicy("knn", knn.q, features, float(knn.manifest["n_visible"])),
        "network": MlpPolicy("network", network.theta, features),
    }
    for spec in args.policy:
        selectors[spec] = resolve(spec, config, "single-goal", 0).members[0][1]
    # the network as the firmware runs it: lmsel_features and lmsel_select in C (float), on
    # each context's filter loaded into an lmsel_state (two cffi calls per decision)
    firmware = FirmwareRunner("c", "float")(config, task, selectors["network"]).engine
    ffi, lib = firmware.ffi, firmware.lib
    states = []
    for context in contexts:
        state = ffi.new("lmsel_state *")
        data = firmware_state(ffi, lib, firmware.spec.n_ids, context, ())
        ffi.memmove(state, data, len(data))
        states.append((state, context.range, context.bearing))
    features = ffi.new(f"lmsel_scalar[{firmware.spec.feature_count}]")
    accept = ffi.new("int32_t *")

    class FirmwareNetwork:
        def reset(self, info):
            self.index = 0

        def decide(self, context):
            state, rng, bearing = states[self.index]
            self.index += 1
            lib.lmsel_features(state, rng, bearing, features)
            lib.lmsel_select(features, accept)
            return bool(accept[0])

    selectors["network (firmware, C float)"] = FirmwareNetwork()
    best = dict.fromkeys(selectors, float("inf"))
    for _ in range(7):
        for name, selector in selectors.items():
            selector.reset(info)
            start = time.perf_counter()
            for context in contexts:
                selector.decide(context)
            best[name] = min(best[name], (time.perf_counter() - start) / len(contexts))
    points = knn.q.total
    npz = Path(knn.name) / "policy.npz"
    print(
        json.dumps(
            {
                "decisions": len(contexts),
                "per_decision_us": {k: round(v * 1e6, 1) for k, v in best.items()},
                "knn_points": points,
                "knn_parameters_states": points * knn.features.count,
                "knn_parameters_with_returns": points * (knn.features.count + 1),
                "knn_npz_bytes": npz.stat().st_size,
                "network_parameters": len(network.theta),
                "network_bytes_float32": 4 * len(network.theta),
                "network_json_bytes": args.network.stat().st_size,
            }
        )
    )


if __name__ == "__main__":
    main()
