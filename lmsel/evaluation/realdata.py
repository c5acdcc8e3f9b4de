"""Landmark selection on real data: every policy on the same MRCLAM segments, paired.

Each robot's log is cut into segments (:func:`lmsel.tasks.replay.segments`: consecutive, the
``--segment-seconds`` protocol, or windows of a horizon every stride seconds, which overlap,
:func:`lmsel.tasks.replay.cut_windows`); every policy
replays every segment with the same selector coins (from ``Purpose.REPLAY`` streams, per robot
and segment), so the comparisons are paired, as in simulation. Heuristics are calibrated in
the configuration's matched simulation (the robot knows its environment's statistics from
there, not from the test data). Learned policies keep their weights but normalise d_est by
each segment's own selection distance, the bound that scales with the scenario.

Consecutive segments are compared with paired t-tests, as before; overlapping windows are
not independent, so their comparisons and confidence intervals are block t-tests over time
blocks within robots (:func:`lmsel.evaluation.stats.block_test`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.evaluation.policies import resolve
from lmsel.evaluation.stats import (
    block_summary,
    block_test,
    paired_test,
    summarize,
    time_blocks,
    windows_per_block,
)
from lmsel.native.planner import PLANNER
from lmsel.seeding import Purpose, Stream, stream
from lmsel.selectors.registry import effective_config, is_heuristic
from lmsel.tasks.replay import (
    SELECTION_FRACTION,
    ReplayResult,
    Segment,
    Windows,
    cut_run,
    cut_windows,
    rescale_features,
    run_replay,
)
from lmsel.world.mrclam import RobotLog

SEGMENT_SECONDS = 60.0
TRAINING_TASK = "round-trip"  # the matched simulation's task: a trajectory-mean error, like eq. 7


@dataclass
class PolicyOnRealData:
    label: str
    errors: np.ndarray  # per segment, m
    integrated: np.ndarray
    gated: np.ndarray
    per_robot_gated: dict[int, int] = field(default_factory=dict)
    replays: list[ReplayResult] = field(default_factory=list, repr=False)  # per segment
    tuning: object = None  # a tuned baseline's lmsel.selectors.tuning.Tuning (in simulation)

    def to_dict(self, blocks=None) -> dict:
        """The row of the table; ``blocks``: the time block of each segment, for a CI that
        respects overlapping windows (None: the t-interval of independent segments)."""
        summary = summarize(self.errors) if blocks is None else block_summary(self.errors, blocks)
        return {
            "policy": self.label,
            **summary.to_dict(),
            "mean_integrated": float(np.mean(self.integrated)),
            "gated": int(self.gated.sum()),
            "gated_per_robot": self.per_robot_gated,
            **({"tuning": self.tuning.to_dict()} if self.tuning is not None else {}),
        }


def segment_uniforms(seed: int, segment: Segment, n_ids: int) -> np.ndarray:
    sequence = np.random.SeedSequence(
        seed, spawn_key=(int(Purpose.REPLAY), segment.robot, segment.index)
    )
    return stream(sequence, Stream.DECISIONS).random((n_ids, 3))


def _replayable(policy: str, config: Config, seed: int):
    """The policy group ``policy`` names, refused (before any tuning) if it cannot decide on
    a replayed log."""
    if policy.partition(":")[0] == PLANNER:
        raise UserError(
            f"--policy {policy}: the planner draws simulated futures; a replayed log has none"
        )
    return resolve(policy, config, TRAINING_TASK, seed)


def evaluate_policy_on(
    config: Config, cut: list[Segment], policy: str, seed: int
) -> list[PolicyOnRealData]:
    group = _replayable(policy, config, seed)
    out = []
    for name, selector in group.members:
        run_config = effective_config(selector, config)
        errors, integrated, gated, replays = [], [], [], []
        per_robot: dict[int, int] = {}
        for segment in cut:
            rescale_features(selector, run_config, segment)
            result = run_replay(
                run_config,
                segment,
                selector,
                segment_uniforms(seed, segment, config.world.n_landmarks),
            )
            errors.append(result.error)
            replays.append(result)
            integrated.append(result.integrated)
            gated.append(result.gated)
            per_robot[segment.robot] = per_robot.get(segment.robot, 0) + result.gated
        label = group.label if len(group.members) == 1 else f"{group.label}/{name}"
        out.append(
            PolicyOnRealData(
                label,
                np.array(errors),
                np.array(integrated),
                np.array(gated),
                per_robot,
                replays,
                getattr(selector, "tuning", None),
            )
        )
    return out


def _compare(config: Config, cut: list[Segment], policies: list[str], seed: int, blocks=None):
    """Every policy on every segment, and the paired tests of each learned policy against
    each heuristic (and of the heuristics against equidistant): t-tests, or block t-tests
    when ``blocks`` labels the segments' time blocks."""
    results: list[PolicyOnRealData] = []
    for policy in policies:
        results += evaluate_policy_on(config, cut, policy, seed)
    tests = []
    for first in results:
        for second in results:
            if first is second:
                continue
            learned = not is_heuristic(first.label) and is_heuristic(second.label)
            baseline = is_heuristic(first.label) and second.label == "equidistant"
            if learned or baseline:
                test = (
                    paired_test(first.errors, second.errors)
                    if blocks is None
                    else block_test(first.errors, second.errors, blocks)
                )
                tests.append({"first": first.label, "second": second.label, **test.to_dict()})
    return results, tests


def evaluate_realdata(
    config: Config,
    logs: list[RobotLog],
    policies: list[str],
    seed: int = 0,
    length: float = SEGMENT_SECONDS,
    selection_fraction: float = SELECTION_FRACTION,
) -> dict:
    """Every policy on every consecutive segment (the --segment-seconds protocol); the table
    rows and the paired t-tests."""
    report, _ = evaluate_segments(config, logs, policies, seed, length, selection_fraction)
    return report


def evaluate_segments(
    config: Config,
    logs: list[RobotLog],
    policies: list[str],
    seed: int = 0,
    length: float = SEGMENT_SECONDS,
    selection_fraction: float = SELECTION_FRACTION,
) -> tuple[dict, tuple[list[Segment], list[PolicyOnRealData]]]:
    """:func:`evaluate_realdata`'s report, and the segments with every policy's replays."""
    cut = cut_run(logs, config, length, selection_fraction)
    results, tests = _compare(config, cut, policies, seed)
    report = {
        "capacity": config.filter.capacity,
        "segments": len(cut),
        "segment_seconds": length,
        "selection_fraction": selection_fraction,
        **_report_common(cut, results, [r.to_dict() for r in results], tests, seed),
    }
    return report, (cut, results)


def _report_common(cut, results, rows: list[dict], tests, seed: int) -> dict:
    """What a segment report and a window report both hold about their cut and policies."""
    return {
        "robots": sorted({s.robot for s in cut}),
        "results": rows,
        "tests": tests,
        "seed": seed,
        "labels": list(dict.fromkeys(r.label for r in results)),
        "finite": all(math.isfinite(e) for r in results for e in r.errors),
    }


def evaluate_horizon(
    config: Config,
    logs: list[RobotLog],
    policies: list[str],
    horizon: float,
    stride: float,
    seed: int = 0,
    selection_fraction: float = SELECTION_FRACTION,
    data=None,
) -> tuple[dict, tuple[Windows, list[PolicyOnRealData]]]:
    """Every policy on the windows of ``horizon`` seconds every ``stride`` seconds: the
    table rows with block CIs and the block t-tests, and the windows with the replays."""
    windows = cut_windows(logs, config, horizon, stride, selection_fraction, data)
    cut = windows.windows
    per_block = windows_per_block(horizon, windows.stride)
    blocks = time_blocks([s.robot for s in cut], [s.index for s in cut], per_block)
    results, tests = _compare(config, cut, policies, seed, blocks)
    report = {
        "capacity": config.filter.capacity,
        "horizon_seconds": horizon,
        "stride_seconds": windows.stride,
        "windows": len(cut),
        "skipped_windows": {str(r): n for r, n in windows.skipped.items()},
        "selection_fraction": selection_fraction,
        "windows_per_block": per_block,
        "blocks": int(np.unique(blocks).size),
        **_report_common(cut, results, [r.to_dict(blocks) for r in results], tests, seed),
    }
    return report, (windows, results)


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
        group = _replayable(policy, config, seed)
        selector = group.members[0][1]
        label = "odometry only (none)" if policy == "none" else group.label
        run_config = effective_config(selector, config)
        rescale_features(selector, run_config, segment)
        runs[label] = run_replay(
            run_config, segment, selector, segment_uniforms(seed, segment, config.world.n_landmarks)
        )
    path = Path(directory) / f"robot{segment.robot}-segment{segment.index}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    title = f"MRCLAM robot {segment.robot}, segment {segment.index}, M={config.filter.capacity}"
    return [plot_replay(segment, log.landmarks, runs, path, title, {"seed": seed})]


@dataclass(frozen=True)
class Fold:
    """One fold of a leave-one-robot-out cross-validation: every policy on the windows of
    the robot held out (``evaluate_horizon`` on that robot's log alone), the policies in the
    order of the pooled labels; the fold's own learned policy among them."""

    held_out: int
    windows: Windows
    results: list[PolicyOnRealData]


def gap_closed(none: float, every: float, value: float) -> float:
    """The share of the gap between odometry alone and every landmark that ``value``
    closes: 0 at odometry alone, 1 at every landmark."""
    return (none - value) / (none - every) if none != every else math.nan


def pool_folds(folds: list[Fold], labels: list[str], learned: str, none: str, every: str) -> dict:
    """The held-out windows of every fold, pooled: each window's errors under each policy
    (the learned label: each fold's own policy, trained without the window's robot), the
    rows with block CIs, the block t-tests of ``learned`` against every other label, and
    each policy's share of the gap between ``none`` and ``every``. The blocks are those of
    the horizon's protocol, within robots, as for one run's windows."""
    if not folds or any(len(f.results) != len(labels) for f in folds):
        raise ValueError("every fold needs one result per label")
    cut = [s for f in folds for s in f.windows.windows]
    horizon, stride = folds[0].windows.horizon, folds[0].windows.stride
    per_block = windows_per_block(horizon, stride)
    blocks = time_blocks([s.robot for s in cut], [s.index for s in cut], per_block)
    errors = {
        label: np.concatenate([f.results[i].errors for f in folds])
        for i, label in enumerate(labels)
    }
    means = {label: float(np.mean(e)) for label, e in errors.items()}
    rows = []
    for i, label in enumerate(labels):
        rows.append(
            {
                "policy": label,
                **block_summary(errors[label], blocks).to_dict(),
                "mean_integrated": float(
                    np.mean(np.concatenate([f.results[i].integrated for f in folds]))
                ),
                "gap_closed": gap_closed(means[none], means[every], means[label]),
                "per_robot": {str(f.held_out): float(np.mean(f.results[i].errors)) for f in folds},
            }
        )
    tests = [
        {
            "first": learned,
            "second": label,
            **block_test(errors[learned], errors[label], blocks).to_dict(),
        }
        for label in labels
        if label != learned
    ]
    return {
        "horizon_seconds": horizon,
        "stride_seconds": stride,
        "folds": [f.held_out for f in folds],
        "windows": len(cut),
        "windows_per_block": per_block,
        "blocks": int(np.unique(blocks).size),
        "results": rows,
        "tests": tests,
        "errors": {label: e.tolist() for label, e in errors.items()},
        "window_robots": [s.robot for s in cut],
        "window_starts": [s.start for s in cut],
    }
