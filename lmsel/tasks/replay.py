"""The replay task: a logged robot path closes the loop instead of the controller.

A :class:`Segment` is a stretch of one robot's log (:mod:`lmsel.world.mrclam`). It is cut into
control periods of ``robot.dt``; per period k the filter

1. for each camera frame of the period, in time order, predicts up to the frame's timestamp
   with the odometry averaged over that interval (the odometry is piecewise constant between
   its samples: v = (1/dt) integral v, w likewise), then fuses the frame (its observations
   share the timestamp and are put in ascending identity, one reading per landmark); a last
   prediction reaches the period's end. Predicting to each frame's own time matters: at
   0.57 rad/s a frame stamped half a period late would carry a bearing error of 0.14 rad;
3. at a first sighting, asks the selector while selection is allowed: during the first
   ``selection_fraction`` of the segment (like the round-trip task's first leg);
4. records |true - estimated position| at the period's end, the truth interpolated from Vicon.

The error of a segment is the mean of that position error over the periods after the
selection part: the analogue of eq. 7. The robot's "plan" is the logged path: its subgoal, for
the d_est feature and the M-first/equidistant heuristics, is the logged position at the end
of the selection part, and the selection length is the odometry distance of that part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmsel.config import Config
from lmsel.engines import LANDMARK_UNSEEN
from lmsel.errors import InputError
from lmsel.features import FeatureSpec
from lmsel.slam import FilterDivergedError, UkfSlam
from lmsel.tasks.episode import SightingStreaks, fuse_and_select
from lmsel.tasks.selection import DecisionContext, EpisodeInfo, Selector, track_length
from lmsel.tasks.tasks import Task
from lmsel.world.mrclam import RobotLog


@dataclass(frozen=True)
class Frame:
    ids: np.ndarray  # ascending identities
    ranges: np.ndarray
    bearings: np.ndarray


@dataclass(frozen=True)
class Motion:
    """Predict with (v, w) for dt, then fuse ``frame`` (None at a period's end)."""

    v: float
    w: float
    dt: float
    frame: Frame | None


@dataclass(frozen=True)
class Segment:
    robot: int
    index: int
    start: float  # s, log time
    dt: float
    controls: np.ndarray  # (K, 2): mean v, w of each period
    frames: tuple[tuple[Frame, ...], ...]  # per period, in time order
    motions: tuple[tuple[Motion, ...], ...]  # per period: the sub-steps to each frame
    true_xy: np.ndarray  # (K, 2) at each period's end
    initial_pose: tuple[float, float, float]
    selection_periods: int  # periods 0 .. selection_periods - 1 allow selection
    subgoal: tuple[float, float]
    selection_length: float  # m, odometry distance of the selection part
    source: str = ""  # the run folder of the log, for messages
    true_heading: np.ndarray | None = None  # (K,) rad, Vicon, at each period's end

    @property
    def periods(self) -> int:
        return len(self.controls)

    @property
    def period_ends(self) -> np.ndarray:
        """Log time of each period's end, the time of ``true_xy`` and of the estimates."""
        return self.start + self.dt * np.arange(1, self.periods + 1)


class OdometryIntegral:
    """The running integral of piecewise-constant odometry, computed once per log: cutting
    a window asks for the mean controls of every period and of every interval between
    camera frames, and recomputing the integral of the whole log each time made cutting a
    300 s window of MRCLAM cost ~1.5 s."""

    def __init__(self, odometry: np.ndarray):
        self.odometry = odometry
        self.t = odometry[:, 0]
        # integral of each signal from t[0]: exact for a step function held until the next sample
        held = np.diff(self.t, append=self.t[-1])
        self.cumulative = np.concatenate(
            [np.zeros((1, 2)), np.cumsum(odometry[:, 1:3] * held[:, None], axis=0)]
        )

    def _integral(self, at: np.ndarray) -> np.ndarray:
        t = self.t
        i = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 1)
        before = self.cumulative[i]
        return before + self.odometry[i, 1:3] * np.clip(at - t[i], 0.0, None)[:, None]

    def mean(self, edges: np.ndarray) -> np.ndarray:
        """Time-averaged (v, w) over each [edges[k], edges[k+1])."""
        values = self._integral(edges)
        return np.diff(values, axis=0) / np.diff(edges)[:, None]


def mean_controls(odometry: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Time-averaged (v, w) of piecewise-constant odometry over each [edges[k], edges[k+1])."""
    return OdometryIntegral(odometry).mean(edges)


# Selection is allowed in the first third of a segment or window, like the round-trip task's
# first leg; the error is the mean over the rest.
SELECTION_FRACTION = 1.0 / 3.0

MIN_PERIODS = 3  # a segment: at least one period of selection and one after it
MAX_PERIODS = 1e12  # periods of a segment, window or stride: ~10^4 years at robot.dt = 0.5 s


def segment_periods(length: float, dt: float, flag: str = "--segment-seconds") -> int:
    """Control periods in a segment of ``length`` seconds; an InputError naming ``flag`` if
    that is not a finite number of at least MIN_PERIODS periods."""
    if not (isinstance(length, (int, float)) and math.isfinite(length) and length > 0):
        raise InputError(f"{flag}: must be a finite number > 0, got {length!r}")
    periods = _periods(length, dt, flag)
    if periods < MIN_PERIODS:
        raise InputError(
            f"{flag}: {length:g} s is {periods} control periods of robot.dt = "
            f"{dt:g} s; a segment needs at least {MIN_PERIODS} ({MIN_PERIODS * dt:g} s)"
        )
    return periods


def _periods(seconds: float, dt: float, flag: str) -> int:
    """seconds / dt control periods, or an InputError naming ``flag`` when that is beyond
    any log (1e308 s is a finite float whose quotient is not) or no whole number: 1.4 s at
    dt = 0.5 s ran as 1.5 s and was reported as 1.4 s. Below one period it is 0 (the callers
    say what their minimum is)."""
    ratio = seconds / dt
    if not ratio <= MAX_PERIODS:
        raise InputError(
            f"{flag}: {seconds:g} s is more than {MAX_PERIODS:g} control periods of "
            f"robot.dt = {dt:g} s, longer than any log"
        )
    periods = round(ratio)
    if periods >= 1 and abs(ratio - periods) > 1e-9 * ratio:
        low, high = math.floor(ratio), math.ceil(ratio)
        options = " or ".join(f"{n * dt:g}" for n in (low, high) if n >= 1)
        raise InputError(
            f"{flag}: {seconds:g} s is no whole number of control periods of robot.dt = "
            f"{dt:g} s ({ratio:.4g}); give {options} s"
        )
    return periods


def stride_periods(stride: float, dt: float) -> int:
    """Control periods between the starts of consecutive windows (windows start on the
    control grid, so overlapping windows share their periods); an InputError naming
    --stride if that is not a whole number >= 1 of periods."""
    if not (isinstance(stride, (int, float)) and math.isfinite(stride) and stride > 0):
        raise InputError(f"--stride: must be a finite number of seconds > 0, got {stride!r}")
    periods = _periods(stride, dt, "--stride")
    if periods < 1:
        raise InputError(
            f"--stride: {stride:g} s is less than one control period (robot.dt = {dt:g} s)"
        )
    return periods


def log_span(log: RobotLog) -> tuple[float, float]:
    """The stretch of a log that odometry, measurements and ground truth all cover."""
    start = max(log.odometry[0, 0], log.groundtruth[0, 0], log.times[0] if log.times.size else 0)
    return float(start), float(min(log.odometry[-1, 0], log.groundtruth[-1, 0]))


def observes_in_selection(segment: Segment) -> bool:
    """Whether a landmark is observed while selection is allowed: a window without is one
    where every policy is odometry alone, so it holds nothing to compare."""
    return any(len(frames) for frames in segment.frames[: segment.selection_periods])


def cut_run(
    logs: list[RobotLog], config: Config, length: float, selection_fraction: float, data=None
) -> list[Segment]:
    """Every robot's segments, in robot order; an InputError naming the data if none fits
    (a log shorter than one segment), or naming --data if none of a robot's segments
    observes a landmark while selection is allowed (its measurements lie outside the span
    odometry and truth cover, as :func:`cut_windows` refuses it): a replay of nothing is no
    result, and every policy's would be odometry alone."""
    _check_identities(logs, config)
    where = data if data is not None else (logs[0].source if logs else "the run")
    cut = []
    for log in logs:
        mine = segments(log, config, length, selection_fraction)
        if mine and not any(observes_in_selection(s) for s in mine):
            raise InputError(
                f"--data: robot {log.robot}'s log in {where} has no {length:g} s segment that "
                "observes a landmark while selection is allowed (are its measurements' times "
                "those of its odometry?)"
            )
        cut += mine
    if not cut:
        spans = [0.0, *(stop - start for start, stop in map(log_span, logs))]
        raise InputError(
            f"--segment-seconds: no segment of {length:g} s fits in {where} (the longest "
            f"robot log covered by odometry, measurements and ground truth is "
            f"{max(spans):.3f} s, and a segment is whole control periods of "
            f"{config.robot.dt:g} s within it)"
        )
    return cut


def _check_identities(logs: list[RobotLog], config: Config) -> None:
    for log in logs:
        if log.landmark_ids.size and int(log.landmark_ids.max()) >= config.world.n_landmarks:
            raise InputError(
                f"world.n_landmarks: {config.world.n_landmarks} is fewer than the "
                f"{int(log.landmark_ids.max()) + 1} landmark identities of "
                f"{log.source or 'the run'}"
            )


@dataclass(frozen=True)
class Windows:
    """The windows of one horizon: those replayed, and per robot how many were left out for
    observing no landmark while selection is allowed."""

    horizon: float
    stride: float  # s, as cut: a whole number of control periods
    windows: list[Segment]
    skipped: dict[int, int]


def cut_windows(
    logs: list[RobotLog],
    config: Config,
    horizon: float,
    stride: float,
    selection_fraction: float,
    data=None,
) -> Windows:
    """Every robot's windows of ``horizon`` seconds, one every ``stride`` seconds, in robot
    order, without those that observe no landmark while selection is allowed (robot 4 of
    MRCLAM Dataset 7 sees nothing for 170 s: an error there would rule out every horizon
    below that). A robot keeps at least its first window, which starts at its first
    landmark observation (:func:`log_span`), unless its measurements lie outside that span.
    An InputError naming --horizon if a robot's log is shorter than one window, and naming
    --data if none of its windows observes: a robot asked for and silently left out is no
    result."""
    _check_identities(logs, config)
    where = data if data is not None else (logs[0].source if logs else "the run")
    kept: list[Segment] = []
    skipped: dict[int, int] = {}
    for log in logs:
        cut = segments(log, config, horizon, selection_fraction, stride, flag="--horizon")
        if not cut:
            start, stop = log_span(log)
            raise InputError(
                f"--horizon: {horizon:g} s is longer than robot {log.robot}'s log in {where} "
                f"({max(stop - start, 0.0):.1f} s covered by odometry, measurements and "
                "ground truth)"
            )
        useful = [s for s in cut if observes_in_selection(s)]
        if not useful:  # its measurements lie outside the span odometry and truth cover
            raise InputError(
                f"--data: robot {log.robot}'s log in {where} has no {horizon:g} s window "
                "that observes a landmark while selection is allowed"
            )
        kept += useful
        skipped[log.robot] = len(cut) - len(useful)
    step = stride_periods(stride, config.robot.dt) * config.robot.dt  # on the control grid
    return Windows(float(horizon), float(step), kept, skipped)


def segments(
    log: RobotLog,
    config: Config,
    length: float,
    selection_fraction: float,
    stride: float | None = None,
    flag: str = "--segment-seconds",
):
    """Cut a robot's log into windows of ``length`` seconds, one every ``stride`` seconds
    (rounded to control periods; None: ``length``, consecutive segments), from the first
    moment that odometry, measurements and ground truth all cover."""
    dt = config.robot.dt
    start, stop = log_span(log)
    periods = segment_periods(length, dt, flag)
    step = periods if stride is None else stride_periods(stride, dt)
    out = []
    index = 0
    odometry = OdometryIntegral(log.odometry)
    while start + periods * dt <= stop:
        edges = start + dt * np.arange(periods + 1)
        controls = odometry.mean(edges)
        period_of = np.searchsorted(edges, log.times, side="right") - 1
        frames: list[list[Frame]] = [[] for _ in range(periods)]
        stamps: list[list[float]] = [[] for _ in range(periods)]
        inside = (period_of >= 0) & (period_of < periods)
        for k in np.unique(period_of[inside]):
            rows = np.flatnonzero(period_of == k)
            for stamp in np.unique(log.times[rows]):
                frame = rows[log.times[rows] == stamp]
                order = frame[np.argsort(log.landmark_ids[frame], kind="stable")]
                ids = log.landmark_ids[order]
                keep = np.concatenate(([True], np.diff(ids) > 0))  # one reading per landmark
                order = order[keep]
                frames[k].append(Frame(ids[keep], log.ranges[order], log.bearings[order]))
                stamps[k].append(float(stamp))
        motions = []
        for k in range(periods):
            times = np.array([edges[k], *stamps[k], edges[k + 1]])
            sub = np.diff(times)
            means = odometry.mean(times) if (sub > 0).all() else None
            steps = []
            for i, frame in enumerate([*frames[k], None]):
                if sub[i] > 0:
                    v, w = means[i] if means is not None else odometry.mean(times[i : i + 2])[0]
                    steps.append(Motion(float(v), float(w), float(sub[i]), frame))
                else:
                    steps.append(Motion(0.0, 0.0, 0.0, frame))  # at the period's start: no motion
            motions.append(tuple(steps))
        truth = log.pose_at(edges)
        selection = max(1, round(selection_fraction * periods))
        travelled = np.abs(controls[:selection, 0]).sum() * dt
        out.append(
            Segment(
                robot=log.robot,
                index=index,
                start=float(start),
                dt=dt,
                controls=controls,
                frames=tuple(tuple(f) for f in frames),
                motions=tuple(motions),
                true_xy=truth[1:, :2],
                true_heading=truth[1:, 2],
                initial_pose=tuple(float(v) for v in truth[0]),
                selection_periods=selection,
                subgoal=(float(truth[selection, 0]), float(truth[selection, 1])),
                selection_length=float(max(travelled, 1e-6)),
                source=log.source,
            )
        )
        start += step * dt
        index += 1
    return out


# The feature sets a learned selector may carry: the accept decision's, and a replacing
# policy's replacement decision's
FEATURE_ATTRIBUTES = ("features", "replace_features")


def rescale_features(selector, config: Config, segment: Segment) -> None:
    """Rescale a learned policy's d_est bound to this segment's selection distance (the
    bound that scales with the scenario), in each of its feature sets (FEATURE_ATTRIBUTES:
    a replacing policy's replacement decision too, as ``scenario_selector`` does in a
    simulated scenario); a selector without features is left alone."""
    start = segment.initial_pose[:2]
    task = Task("replay", (segment.subgoal,), selection_legs=1, start=start)
    if task.first_leg_length <= 0:
        task = Task("replay", ((start[0] + 1e-3, start[1]),), selection_legs=1, start=start)
    for attribute in FEATURE_ATTRIBUTES:
        features = getattr(selector, attribute, None)
        if isinstance(features, FeatureSpec):
            setattr(selector, attribute, FeatureSpec.for_scenario(features.names, config, task))


@dataclass
class ReplayResult:
    robot: int
    segment: int
    error: float  # m, mean position error after the selection part
    decisions: int
    integrated: int
    gated: int
    est_xy: np.ndarray
    true_xy: np.ndarray
    est_heading: np.ndarray | None = None  # (K,) rad, at each period's end
    position_cov: np.ndarray | None = None  # (K, 2, 2): the estimate's, at each period's end
    inflated: int = 0  # observations the robust update fused with inflated noise
    # every decision, in the order made: its period, landmark and the selector's answer
    decision_steps: np.ndarray | None = None
    decision_ids: np.ndarray | None = None
    accepted: np.ndarray | None = None


def one_blas_thread():
    """A context holding BLAS to one thread, for many replays in a row. The filter's
    matrices are 3x3 to 33x33, where OpenBLAS's threads only cost: on the shared 2-core
    machine a 300 s MRCLAM window replayed in ~1.3 s with its default two threads and ~0.25 s
    with one (every landmark, M = 15), with the same bits. The filter's LAPACK (scipy's,
    with an OpenBLAS of its own) is loaded first: threadpoolctl limits only the libraries
    loaded when the context is entered."""
    from threadpoolctl import threadpool_limits

    from lmsel.slam.linalg import _lapack

    _lapack()
    return threadpool_limits(1)


def run_replay(
    config: Config,
    segment: Segment,
    selector: Selector,
    uniforms: np.ndarray,
    estimator: UkfSlam | None = None,
) -> ReplayResult:
    """One segment through the numpy engine; ``uniforms`` (N, 3) are the selector's coins.
    ``estimator``: a fresh filter of the config to run instead of the default one (a
    diagnosis's instrumented filter); its pose is set to the segment's start."""
    if estimator is None:
        estimator = UkfSlam.from_config(config)
    estimator.mean[:3] = segment.initial_pose
    n_ids = config.world.n_landmarks
    status = np.full(n_ids, LANDMARK_UNSEEN, dtype=np.int64)
    selector.reset(
        EpisodeInfo(
            capacity=estimator.capacity,
            n_landmarks=n_ids,
            selection_length=segment.selection_length,
            task="replay",
        )
    )
    est_xy = np.empty((segment.periods, 2))
    est_heading = np.empty(segment.periods)
    position_cov = np.empty((segment.periods, 2, 2))
    decisions: list[tuple[int, int, bool]] = []
    try:
        _replay_periods(
            estimator, status, segment, selector, uniforms, est_xy, est_heading, position_cov,
            decisions,
        )  # fmt: skip
    except InputError as exc:  # a log the filter cannot take: say where it is
        source = f"{segment.source}: " if segment.source else ""
        where = (f"{source}robot {segment.robot}, segment {segment.index} (from log time "
                 f"{segment.start:.3f} s)")  # fmt: skip
        if isinstance(exc, FilterDivergedError):  # its own message wraps the problem
            raise FilterDivergedError(f"{where}: {exc.problem}") from None
        raise type(exc)(f"{where}: {exc}") from None
    after = slice(segment.selection_periods, None)
    error = float(np.mean(np.hypot(*(segment.true_xy[after] - est_xy[after]).T)))
    return ReplayResult(
        robot=segment.robot,
        segment=segment.index,
        error=error if math.isfinite(error) else math.inf,
        decisions=len(decisions),
        integrated=estimator.n_landmarks,
        gated=estimator.n_gated,
        est_xy=est_xy,
        true_xy=segment.true_xy,
        est_heading=est_heading,
        position_cov=position_cov,
        inflated=estimator.n_inflated,
        decision_steps=np.array([k for k, _, _ in decisions], dtype=np.int64),
        decision_ids=np.array([j for _, j, _ in decisions], dtype=np.int64),
        accepted=np.array([bool(a) for _, _, a in decisions], dtype=bool),
    )


def _replay_periods(
    estimator, status, segment, selector, uniforms, est_xy, est_heading, position_cov, decisions
) -> None:
    """The per-period loop of run_replay: fills ``est_xy``, ``est_heading`` and
    ``position_cov``, and appends (period, landmark, answer) of each decision to
    ``decisions``."""
    travelled = 0.0
    length = track_length(selector)
    streaks = SightingStreaks(status.size, length) if length > 1 else None
    for k in range(segment.periods):
        for motion in segment.motions[k]:
            if motion.dt > 0:
                estimator.predict(motion.v, motion.w, motion.dt)
                travelled += abs(motion.v) * motion.dt
            frame = motion.frame
            if frame is None:
                continue

            def context_of(landmark, rng, bearing, k=k, travelled=travelled, motion=motion):
                return DecisionContext(
                    step=k,
                    landmark_id=landmark,
                    range=rng,
                    bearing=bearing,
                    estimator=estimator,
                    subgoal=segment.subgoal,
                    leg=0,
                    travelled=travelled,
                    uniforms=uniforms[landmark],
                    command=(motion.v, motion.w),
                )

            allow = k < segment.selection_periods
            made = fuse_and_select(
                estimator, status, frame.ids, frame.ranges, frame.bearings, selector, allow,
                context_of, streaks, k,
            )  # fmt: skip
            decisions.extend((k, landmark, answer) for landmark, answer in made)
        est_xy[k] = estimator.mean[:2]
        est_heading[k] = estimator.mean[2]
        position_cov[k] = estimator.cov[:2, :2]
