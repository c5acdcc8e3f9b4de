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

Training runs through :func:`lmsel.learning.training.train`, as in simulation: runs in
parallel (``jobs``), checkpoints and ``resume``, the same identity checks. What makes the
episodes windows is the runner, :class:`LogEpisodes`; numpy engine, BLAS held to one thread
(:func:`lmsel.tasks.replay.one_blas_thread`) in the calling process and in every worker.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.learning.training import LOG_FORMAT, TrainingSpec
from lmsel.seeding import Purpose, Stream, episode_seed, stream
from lmsel.tasks.episode import EpisodeResult
from lmsel.tasks.replay import (
    FEATURE_ATTRIBUTES,
    SELECTION_FRACTION,
    Segment,
    cut_windows,
    one_blas_thread,
    rescale_features,
    run_replay,
)
from lmsel.world.mrclam import load_run

# The policy manifest's task: the task whose return (eq. 7, a trajectory-mean error) the
# windows' returns are; training.json says that the episodes were windows of a log.
TASK = "round-trip"
FORMAT = LOG_FORMAT  # training.json's format: the episodes were windows of a log


class LogEpisodes:
    """The runner of a training on logs: ``runner(config, task, selector)`` gives
    ``seed -> EpisodeResult`` where the episode is a window of ``windows`` drawn by the seed's
    LANDMARKS stream and replayed with its DECISIONS stream's coins (see the module's doc).

    Picklable (the windows travel to the workers of parallel runs). ``name`` is the engine the
    windows are replayed on, the numpy one. ``source`` describes the windows (data, robots,
    horizon and stride) for the training's identity and records."""

    name = "numpy"

    def __init__(self, windows: tuple[Segment, ...], source: dict):
        if not windows:
            raise UserError("--data: no window to train on")
        self.windows = tuple(windows)
        self.source = dict(source)

    def calibration_episodes(self, requested: int) -> int:
        """Calibration replays at most every window once on average: a log holds only so
        many, and drawing more repeats them."""
        return min(requested, len(self.windows))

    def __call__(self, config: Config, task, selector):
        windows = self.windows
        # a learned policy's bounds are those of the first training window (what its file
        # records); every replay rescales d_est to the window at hand, then puts them back
        rescale_features(selector, config, windows[0])
        recorded = {name: getattr(selector, name, None) for name in FEATURE_ATTRIBUTES}

        def episode(seed) -> EpisodeResult:
            window = windows[int(stream(seed, Stream.LANDMARKS).integers(len(windows)))]
            coins = window_coins_of(seed, config)
            rescale_features(selector, config, window)
            with one_blas_thread():  # ~0.8 ms, against 50-250 ms for a 300 s window
                result = run_replay(config, window, selector, coins)
            for name, features in recorded.items():
                if features is not None:
                    setattr(selector, name, features)
            # eq. 7's analogue: minus the mean error from each decision's period on
            returns = task.decision_returns(result.decision_steps, result.true_xy, result.est_xy)
            return EpisodeResult(
                task=task.name,
                error=result.error,
                success=True,
                steps=window.periods,
                decision_steps=result.decision_steps,
                decision_ids=result.decision_ids,
                accepted=result.accepted,
                returns=returns,
                n_integrated=result.integrated,
            )

        return episode


def window_coins_of(sequence: np.random.SeedSequence, config: Config) -> np.ndarray:
    """The selector's coins (N, 3) of an episode: its DECISIONS stream."""
    return stream(sequence, Stream.DECISIONS).random((config.world.n_landmarks, 3))


def window_coins(seed: int, purpose: Purpose, index: int, run: int, config: Config) -> np.ndarray:
    """The selector's coins (N, 3) of episode ``index`` of ``purpose``: those a training
    episode's window is replayed with, or (``Purpose.DECISION_LOG``) a compression's."""
    return window_coins_of(episode_seed(seed, purpose, index, run=run), config)


def training_windows(training_dir: Path, config: Config) -> tuple[Segment, ...]:
    """The windows a log training in ``training_dir`` drew its episodes from, cut again from
    the data, robots, horizon and stride its ``training.json`` records."""
    from lmsel.io import read_json

    path = Path(training_dir) / "training.json"
    record = read_json(path)
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise UserError(f"{path}: not the record of a training on logs (lmsel train --data)")
    try:
        data, robots = record["data"], [int(r) for r in record["robots"]]
        horizon, stride = float(record["horizon_seconds"]), float(record["stride_seconds"])
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{path}: lacks the windows' description ({exc})") from None
    try:
        logs = load_run(data, robots)
    except UserError as exc:  # a relative data path recorded before they were made absolute
        raise UserError(f"{path}: the log it records: {exc}") from None
    windows = tuple(_cut(logs, config, horizon, stride, data).windows)
    recorded = record.get("windows")
    if type(recorded) is int and recorded != len(windows):
        # the folder's logs changed since: a compression would distil other episodes
        raise UserError(
            f"{path}: its training drew from {recorded} windows of {horizon:g} s, but {data} "
            f"now gives {len(windows)}: the logs changed since the training"
        )
    return windows


def _cut(logs, config: Config, horizon: float, stride: float, data):
    """The windows of ``horizon`` s every ``stride`` s of ``logs``, selection in their
    first third: a training's episodes."""
    return cut_windows(logs, config, horizon, stride, SELECTION_FRACTION, data)


def log_training(config: Config, data, robots, horizon: float, stride: float, seed: int,
                 runs: int, out: Path, start: dict | None = None):  # fmt: skip
    """The :class:`lmsel.learning.training.TrainingSpec` of a training on windows of the
    logs of ``robots`` (None: every robot) in the run folder ``data``; its runner is a
    :class:`LogEpisodes`, its source what the windows are; ``start``: the policy the runs
    begin with (``training.starting_policy``), e.g. a simulation-trained one."""
    logs = load_run(data, robots)
    cut = _cut(logs, config, horizon, stride, data)
    source = {
        # absolute: compress and --resume cut the windows again from any directory
        "data": str(Path(data).resolve()),
        "robots": [log.robot for log in logs],
        "horizon_seconds": float(horizon),
        "stride_seconds": float(stride),
        "windows": len(cut.windows),
    }
    return TrainingSpec(config, TASK, seed, runs, Path(out), LogEpisodes(cut.windows, source),
                        start)  # fmt: skip
