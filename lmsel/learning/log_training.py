"""Monte-Carlo learning on logs (issue 16, item 3): the k-NN policy trained on real windows.

A log is a world in which every selection policy replays exactly: the robot's motion does not
depend on the estimate, so a window of a logged run can be replayed with any decisions, as
often as training needs. An episode is one window of the training robots
(:func:`lmsel.tasks.replay.cut_windows`), drawn uniformly; the soft policy of eq. 14 decides
with the episode's own coins; each decision at period k is labelled with the analogue of
eq. 7, minus the mean position error against Vicon from period k to the window's end, and
inserted into the k-NN Q-function, as in :mod:`lmsel.learning.training`.

Seeds. Run r, episode i: ``episode_seed(S, TRAINING, i, run=r)``; its LANDMARKS stream
draws the window (in a log the window is the world), its DECISIONS stream the coins.
Calibration (N_visible: the mean first sightings while selection is allowed; R_prior: the
mean return of a decision of the random policy) replays up to
``learning.calibration_episodes`` windows of the training robots drawn from
``episode_seed(S, CALIBRATION, i)``: nothing is fitted on a robot that is not trained on.

Runs one process, numpy engine, BLAS held to one thread
(:func:`lmsel.tasks.replay.one_blas_thread`). Not built
yet: checkpoints and --resume, parallel runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmsel import __version__
from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.features import FEATURE_SETS, FeatureSpec
from lmsel.io import make_dir, write_json
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.policy_file import save_policy
from lmsel.learning.qfunction import KnnQ
from lmsel.learning.training import _save_errors, run_manifest
from lmsel.seeding import Purpose, Stream, episode_seed, stream
from lmsel.selectors.heuristics import NoneSelector, RandomSelector
from lmsel.tasks.replay import Segment, one_blas_thread, rescale_features, run_replay
from lmsel.tasks.tasks import Task

# The policy manifest's task: the task whose return (eq. 7, a trajectory-mean error) the
# windows' returns are; training.json says that the episodes were windows of a log.
TASK = "round-trip"
FORMAT = "lmsel-log-training"  # training.json's format: episodes were windows of a log


@dataclass(frozen=True)
class LogTrainingSpec:
    config: Config
    windows: tuple[Segment, ...]  # the training robots' windows
    seed: int
    runs: int
    out: Path
    describe: dict  # what the windows are (data, robots, horizon, stride), for the records

    @property
    def episodes(self) -> int:
        return self.config.learning.episodes


class _StepRecorder:
    """The k-NN policy, recording the period of each decision it makes (for its return)."""

    def __init__(self, policy):
        self.policy = policy
        self.name = policy.name
        self.steps: list[int] = []

    @property
    def features(self):
        return self.policy.features

    @features.setter
    def features(self, value) -> None:
        self.policy.features = value

    def reset(self, info) -> None:
        self.policy.reset(info)
        self.steps = []

    def decide(self, context) -> bool:
        self.steps.append(context.step)
        return self.policy.decide(context)


def window_returns(result, steps) -> np.ndarray:
    """Eq. 7's analogue: minus the mean error from each decision's period to the end."""
    errors = np.hypot(*(result.true_xy - result.est_xy).T)
    tail_sums = np.cumsum(errors[::-1])[::-1]
    tail_counts = np.arange(errors.size, 0, -1)
    return -(tail_sums / tail_counts)[np.asarray(steps, dtype=int)]


def _episode(spec: LogTrainingSpec, purpose: Purpose, index: int, run: int = 0):
    """(window, coins) of one episode."""
    sequence = episode_seed(spec.seed, purpose, index, run=run)
    window = spec.windows[int(stream(sequence, Stream.LANDMARKS).integers(len(spec.windows)))]
    return window, _coins(sequence, spec.config)


def _coins(sequence, config: Config) -> np.ndarray:
    return stream(sequence, Stream.DECISIONS).random((config.world.n_landmarks, 3))


def window_coins(seed: int, purpose: Purpose, index: int, run: int, config: Config) -> np.ndarray:
    """The selector's coins (N, 3) of episode ``index`` of ``purpose``: those a training
    episode's window is replayed with, or (``Purpose.DECISION_LOG``) a compression's."""
    return _coins(episode_seed(seed, purpose, index, run=run), config)


def training_windows(training_dir: Path, config: Config) -> tuple[Segment, ...]:
    """The windows a log training in ``training_dir`` drew its episodes from, cut again from
    the data, robots, horizon and stride its ``training.json`` records."""
    from lmsel.io import read_json
    from lmsel.tasks.replay import SELECTION_FRACTION, cut_windows
    from lmsel.world.mrclam import load_run

    path = Path(training_dir) / "training.json"
    record = read_json(path)
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise UserError(f"{path}: not the record of a training on logs (lmsel train --data)")
    try:
        data, robots = record["data"], [int(r) for r in record["robots"]]
        horizon, stride = float(record["horizon_seconds"]), float(record["stride_seconds"])
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{path}: lacks the windows' description ({exc})") from None
    cut = cut_windows(load_run(data, robots), config, horizon, stride, SELECTION_FRACTION, data)
    return tuple(cut.windows)


def calibrate_on_logs(spec: LogTrainingSpec) -> tuple[float, float]:
    """(N_visible, R_prior) on calibration windows of the training robots."""
    count = min(spec.config.learning.calibration_episodes, max(len(spec.windows), 1))
    episodes = [_episode(spec, Purpose.CALIBRATION, i) for i in range(count)]
    sightings = [
        run_replay(spec.config, window, NoneSelector(), coins).decisions
        for window, coins in episodes
    ]
    n_visible = max(float(np.mean(sightings)), 1.0)
    returns = []
    for window, coins in episodes:
        recorder = _StepRecorder(RandomSelector(n_visible))
        result = run_replay(spec.config, window, recorder, coins)
        returns.append(window_returns(result, recorder.steps))
    returns = np.concatenate(returns) if returns else np.empty(0)
    if returns.size == 0:
        raise UserError("--data: no landmark is offered to the selector in any training window")
    return n_visible, float(returns.mean())


def _features(config: Config, window: Segment) -> FeatureSpec:
    start = window.initial_pose[:2]
    task = Task(TASK, (window.subgoal,), selection_legs=1, start=start)
    return FeatureSpec.for_scenario(config.learning.features, config, task)


def train_run_on_logs(spec: LogTrainingSpec, run: int, n_visible: float, r_prior: float) -> Path:
    """Run ``run``: ``spec.episodes`` windows, eq. 14 exploration; returns its policy.json."""
    config, lc = spec.config, spec.config.learning
    dim = len(FEATURE_SETS[lc.features])  # the set's key is its name, not its size
    q = KnnQ(dim, k=lc.k, k_min=lc.k_min, radius=lc.radius, r_prior=r_prior,
             rebuild_fraction=lc.rebuild_fraction)  # fmt: skip
    features = _features(config, spec.windows[0])
    policy = KnnPolicy(f"run-{run:02d}", q, features, n_visible, epsilon=lc.epsilon, record=True)
    recorder = _StepRecorder(policy)
    errors = []
    for index in range(spec.episodes):
        window, coins = _episode(spec, Purpose.TRAINING, index, run)
        rescale_features(recorder, config, window)
        result = run_replay(config, window, recorder, coins)
        if policy.states:
            returns = window_returns(result, recorder.steps)
            q.insert(np.array(policy.states), np.array(policy.actions), returns)
        errors.append(result.error)
    directory = make_dir(spec.out / f"run-{run:02d}", "--out")
    manifest = run_manifest(TASK, spec.seed, run, spec.episodes, n_visible, errors, "numpy",
                            config)  # fmt: skip
    path = save_policy(directory, q, features, manifest)
    _save_errors(directory, errors)
    return path


def train_on_logs(spec: LogTrainingSpec) -> list[Path]:
    """Every run, one after another; ``training.json`` records the invocation."""
    make_dir(spec.out)
    record = spec.out / "training.json"
    if record.exists() or record.is_symlink():
        raise UserError(f"{spec.out}: already holds a training; choose another --out")
    write_json(
        record,
        {
            "format": FORMAT,
            "lmsel_version": __version__,
            "runs": spec.runs,
            "episodes": spec.episodes,
            "seed": spec.seed,
            "windows": len(spec.windows),
            **spec.describe,
            "config": spec.config.to_dict(),
        },
    )
    with one_blas_thread():
        n_visible, r_prior = calibrate_on_logs(spec)
        return [train_run_on_logs(spec, r, n_visible, r_prior) for r in range(spec.runs)]
