"""Landmark selection on real data: every policy on the same MRCLAM segments, paired.

Each robot's log is cut into segments (:func:`lmsel.tasks.replay.segments`); every policy
replays every segment with the same selector coins (from ``Purpose.REPLAY`` streams, per robot
and segment), so the comparisons are paired, as in simulation. Heuristics are calibrated in
the configuration's matched simulation (the robot knows its environment's statistics from
there, not from the test data). Learned policies keep their weights but normalise d_est by
each segment's own selection distance, the bound that scales with the scenario.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lmsel.config import Config
from lmsel.evaluation.policies import resolve
from lmsel.evaluation.stats import paired_test, summarize
from lmsel.features import FeatureSpec
from lmsel.seeding import Purpose, Stream, stream
from lmsel.selectors.registry import effective_config, is_heuristic
from lmsel.tasks import Task
from lmsel.tasks.replay import Segment, cut_run, run_replay
from lmsel.world.mrclam import RobotLog

SEGMENT_SECONDS = 60.0
SELECTION_FRACTION = 1.0 / 3.0
TRAINING_TASK = "round-trip"  # the matched simulation's task: a trajectory-mean error, like eq. 7


@dataclass
class PolicyOnRealData:
    label: str
    errors: np.ndarray  # per segment, m
    integrated: np.ndarray
    gated: np.ndarray
    per_robot_gated: dict[int, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "policy": self.label,
            **summarize(self.errors).to_dict(),
            "mean_integrated": float(np.mean(self.integrated)),
            "gated": int(self.gated.sum()),
            "gated_per_robot": self.per_robot_gated,
        }


def segment_uniforms(seed: int, segment: Segment, n_ids: int) -> np.ndarray:
    sequence = np.random.SeedSequence(
        seed, spawn_key=(int(Purpose.REPLAY), segment.robot, segment.index)
    )
    return stream(sequence, Stream.DECISIONS).random((n_ids, 3))


def _segment_features(selector, config: Config, segment: Segment) -> None:
    """Rescale a learned policy's d_est bound to this segment's selection distance."""
    features = getattr(selector, "features", None)
    if not isinstance(features, FeatureSpec):
        return
    start = segment.initial_pose[:2]
    task = Task("replay", (segment.subgoal,), selection_legs=1, start=start)
    if task.first_leg_length <= 0:
        task = Task("replay", ((start[0] + 1e-3, start[1]),), selection_legs=1, start=start)
    selector.features = FeatureSpec.for_scenario(features.names, config, task)


def evaluate_policy_on(
    config: Config, cut: list[Segment], policy: str, seed: int
) -> list[PolicyOnRealData]:
    group = resolve(policy, config, TRAINING_TASK, seed)
    out = []
    for name, selector in group.members:
        run_config = effective_config(selector, config)
        errors, integrated, gated = [], [], []
        per_robot: dict[int, int] = {}
        for segment in cut:
            _segment_features(selector, run_config, segment)
            result = run_replay(
                run_config,
                segment,
                selector,
                segment_uniforms(seed, segment, config.world.n_landmarks),
            )
            errors.append(result.error)
            integrated.append(result.integrated)
            gated.append(result.gated)
            per_robot[segment.robot] = per_robot.get(segment.robot, 0) + result.gated
        label = group.label if len(group.members) == 1 else f"{group.label}/{name}"
        out.append(
            PolicyOnRealData(
                label, np.array(errors), np.array(integrated), np.array(gated), per_robot
            )
        )
    return out


def evaluate_realdata(
    config: Config,
    logs: list[RobotLog],
    policies: list[str],
    seed: int = 0,
    length: float = SEGMENT_SECONDS,
    selection_fraction: float = SELECTION_FRACTION,
) -> dict:
    """Every policy on every segment; the table rows, and paired tests of each learned policy
    against each heuristic (and of the heuristics against equidistant)."""
    cut = cut_run(logs, config, length, selection_fraction)
    results: list[PolicyOnRealData] = []
    for policy in policies:
        results += evaluate_policy_on(config, cut, policy, seed)
    by_label = {r.label: r for r in results}
    tests = []
    for first in results:
        for second in results:
            if first is second:
                continue
            learned = not is_heuristic(first.label) and is_heuristic(second.label)
            baseline = is_heuristic(first.label) and second.label == "equidistant"
            if learned or baseline:
                test = paired_test(first.errors, second.errors)
                tests.append({"first": first.label, "second": second.label, **test.to_dict()})
    return {
        "capacity": config.filter.capacity,
        "segments": len(cut),
        "segment_seconds": length,
        "selection_fraction": selection_fraction,
        "robots": sorted({s.robot for s in cut}),
        "results": [r.to_dict() for r in results],
        "tests": tests,
        "seed": seed,
        "labels": list(by_label),
        "finite": all(math.isfinite(e) for r in results for e in r.errors),
    }


def plot_segment(
    config: Config,
    logs: list[RobotLog],
    policies: list[str],
    seed: int,
    directory,
    length: float = SEGMENT_SECONDS,
    segment_index: int = 0,
) -> list:
    """True, estimated (each policy) and odometry-only trajectories of one segment of the
    first robot in the run that has one."""
    from pathlib import Path

    from lmsel.evaluation.plots import plot_replay

    cut = cut_run(logs, config, length, SELECTION_FRACTION)
    segment = [s for s in cut if s.robot == cut[0].robot][segment_index]
    log = next(log for log in logs if log.robot == segment.robot)
    runs = {}
    for policy in [*policies, "none"]:
        group = resolve(policy, config, TRAINING_TASK, seed)
        selector = group.members[0][1]
        label = "odometry only (none)" if policy == "none" else group.label
        run_config = effective_config(selector, config)
        _segment_features(selector, run_config, segment)
        runs[label] = run_replay(
            run_config, segment, selector, segment_uniforms(seed, segment, config.world.n_landmarks)
        )
    path = Path(directory) / f"robot{segment.robot}-segment{segment.index}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    title = f"MRCLAM robot {segment.robot}, segment {segment.index}, M={config.filter.capacity}"
    return [plot_replay(segment, log.landmarks, runs, path, title, {"seed": seed})]
