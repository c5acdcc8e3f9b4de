"""One closed-loop episode: the world, the robot's filter and controller, and a selector.

Per step t:
  1. the world senses from the true pose (noise row t);
  2. the filter fuses the observations of integrated landmarks, in ascending identity order,
     in joint updates of at most ``filter.update_batch`` observations;
  3. each first sighting (ascending identity) goes to the selector while selection is allowed
     and a slot is free; accepted landmarks are initialised from that observation (a
     selector with ``track_length`` k > 1 is offered a landmark at its k-th consecutive
     sighting instead, and the landmark is initialised from that one; a replacing selector
     is asked in a full filter too, and may evict an integrated landmark for it);
  4. the position error |true - estimate| is recorded, and the subgoal advances when the
     estimate is within ``controller.goal_tolerance`` of it (whatever the true position);
  5. the controller commands (v, w); the world moves (noise row t); the filter predicts.
The episode succeeds when the last subgoal is reached and fails at the step cap; a failed
episode is scored like any other, at the step where it stopped, and reported as a failure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lmsel.config import Config
from lmsel.engines import LANDMARK_REJECTED, LANDMARK_UNSEEN
from lmsel.slam import UkfSlam
from lmsel.tasks.controller import control
from lmsel.tasks.selection import (
    DecisionContext,
    EpisodeInfo,
    Evict,
    Selector,
    replaces,
    track_length,
)
from lmsel.tasks.tasks import Task
from lmsel.world import EpisodeWorld


class SightingStreaks:
    """Consecutive-sighting counts of the landmarks not yet put to a selector whose
    ``track_length`` is k > 1 (the track-length admission of VIO front ends).

    A landmark's streak grows by one for each step (control period) that sees it right after
    a step that saw it, and restarts at 1 after a gap; several frames of one step count once.
    It is offered at its k-th consecutive step, with that step's observation.
    """

    def __init__(self, n_ids: int, length: int):
        self.length = length
        self.count = np.zeros(n_ids, dtype=np.int64)
        self.last_step = np.full(n_ids, -2, dtype=np.int64)

    def ready(self, ids: np.ndarray, step: int) -> np.ndarray:
        """Note that ``ids`` are seen at ``step``; True where a streak has reached k."""
        last, count = self.last_step[ids], self.count[ids]
        count = np.where(last == step, count, np.where(last == step - 1, count + 1, 1))
        self.count[ids], self.last_step[ids] = count, step
        return self.count[ids] >= self.length


def forget_landmark(estimator: UkfSlam, status: np.ndarray, landmark: int) -> None:
    """Marginalise an integrated landmark out and keep ``status`` in step with the filter's
    slots (the later ones moved down one); the identity is unseen again."""
    slot = estimator.remove_landmark(landmark)
    status[landmark] = LANDMARK_UNSEEN
    for later, identity in enumerate(estimator.slot_ids[slot:], start=slot):
        status[identity] = later


def fuse_and_select(estimator: UkfSlam, status: np.ndarray, ids, ranges, bearings, selector,
                    allow_selection: bool, context_of, streaks: SightingStreaks | None = None,
                    step: int = 0, evictions: list | None = None,
                    ) -> list[tuple[int, bool]]:  # fmt: skip
    """What the robot does with one set of observations (a step, or a camera frame):

    fuse those of integrated landmarks (in the order given: ascending identity), mark every
    first sighting rejected, then offer the first sightings in order to ``selector`` while
    selection is allowed and a slot is free, integrating the accepted ones. ``status`` holds
    LANDMARK_UNSEEN, LANDMARK_REJECTED or the slot per identity;
    ``context_of(landmark, range, bearing)`` makes
    the DecisionContext. Returns the (landmark, accepted) decisions.

    With ``streaks`` (a selector whose track_length is k > 1), a landmark seen while selection
    is allowed stays unseen (it is not fused) until its streak reaches k at ``step``; only
    then is it marked and offered. Without, every policy's episode is the one it always was.

    A replacing selector (``replaces``) first sees the observations (``observed``), and is
    offered first sightings in a full filter too: ``Evict(landmark)`` forgets that landmark
    and integrates the new one, noted as (new, evicted) in ``evictions`` when given.
    """
    decisions: list[tuple[int, bool]] = []
    replacing = replaces(selector)
    if replacing:
        selector.observed(step, ids, estimator)
    if not ids.size:
        return decisions
    state = status[ids]
    integrated = (state >= 0).nonzero()[0]
    if integrated.size:
        estimator.update(ids[integrated], ranges[integrated], bearings[integrated])
    fresh = (state == LANDMARK_UNSEEN).nonzero()[0]
    if streaks is not None and allow_selection and fresh.size and not estimator.is_full:
        fresh = fresh[streaks.ready(ids[fresh], step)]
    if not fresh.size:
        return decisions
    status[ids[fresh]] = LANDMARK_REJECTED
    if allow_selection:
        for index in fresh:
            full = estimator.is_full
            if full and not replacing:
                break
            landmark = int(ids[index])
            context = context_of(landmark, float(ranges[index]), float(bearings[index]))
            answer = selector.decide(context)
            if isinstance(answer, Evict):
                if not full:
                    raise ValueError(f"{selector.name} evicted with a free slot")
                forget_landmark(estimator, status, answer.landmark)
                if evictions is not None:
                    evictions.append((landmark, answer.landmark))
                accept = True
            elif answer and full:
                raise ValueError(f"{selector.name} accepted in a full filter without evicting")
            else:
                accept = bool(answer)
            decisions.append((landmark, accept))
            if accept:
                status[landmark] = estimator.add_landmark(landmark, context.range, context.bearing)
    return decisions


@dataclass
class Trace:
    """Per-step record of an episode, for plots and tests."""

    landmarks: np.ndarray
    true_pose: np.ndarray  # (T, 3)
    est_pose: np.ndarray  # (T, 3)
    pose_cov: np.ndarray  # (T, 3, 3)
    integrated_ids: list[int]


@dataclass
class EpisodeResult:
    task: str
    error: float
    success: bool
    steps: int
    decision_steps: np.ndarray  # step of each decision
    decision_ids: np.ndarray  # landmark of each decision
    accepted: np.ndarray  # bool, the selector's answer
    returns: np.ndarray  # Monte-Carlo return of each decision (eq. 6 / eq. 7)
    n_integrated: int
    trace: Trace | None = field(default=None, repr=False)
    n_evicted: int = 0  # accepted decisions that forgot an integrated landmark (replacement)


def run_episode(
    config: Config,
    task: Task,
    selector: Selector,
    seed: np.random.SeedSequence,
    record: bool = False,
) -> EpisodeResult:
    """One episode of ``task`` with ``selector`` on the numpy engine (the steps are the
    module's); ``record`` keeps the per-step poses and covariance as the result's trace."""
    episode = _Episode(config, task, selector, seed, record)
    success = False
    step = 0
    for step in range(episode.cap):
        episode.sense_fuse_select(step)
        pose = episode.record(step)
        if episode.advance_subgoal(pose):
            success = True
            break
        episode.drive(step, pose)
    return episode.result(step + 1, success)


class _Episode:
    """The state of one episode between its steps: the world, the filter, the landmarks'
    status, the command, the distance travelled, the leg, and the record so far."""

    def __init__(self, config: Config, task: Task, selector: Selector, seed, record: bool):
        self.cap = cap = task.step_cap(config)
        self.world = EpisodeWorld(config, seed, cap)
        self.estimator = UkfSlam.from_config(config)
        self.task, self.selector = task, selector
        self.robot, self.gains, self.dt = config.robot, config.controller, config.robot.dt
        self.tolerance = self.gains.goal_tolerance
        n_ids = config.world.n_landmarks
        self.status = np.full(n_ids, LANDMARK_UNSEEN, dtype=np.int64)  # marker or filter slot
        k = track_length(selector)
        self.streaks = SightingStreaks(n_ids, k) if k > 1 else None
        self.subgoals = task.subgoals
        selector.reset(
            EpisodeInfo(
                capacity=self.estimator.capacity,
                n_landmarks=n_ids,
                selection_length=task.first_leg_length,
                task=task.name,
            )
        )
        self.true_xy = np.empty((cap, 2))
        self.est_xy = np.empty((cap, 2))
        self.recording = record
        if record:
            self.true_pose = np.empty((cap, 3))
            self.est_pose = np.empty((cap, 3))
            self.pose_cov = np.empty((cap, 3, 3))
        self.decision_steps: list[int] = []
        self.decision_ids: list[int] = []
        self.accepted: list[bool] = []
        self.evictions: list[tuple[int, int]] = []  # (new, evicted) of each replacement
        self.v = self.w = self.travelled = 0.0
        self.leg = 0

    def sense_fuse_select(self, step: int) -> None:
        """Steps 1-3: sense from the true pose, fuse, offer first sightings to the selector
        (while the leg allows selection), and note each decision."""
        obs = self.world.sense(step)
        context_of = self._context_maker(step)
        for landmark, accept in fuse_and_select(
            self.estimator, self.status, obs.ids, obs.ranges, obs.bearings, self.selector,
            self.leg < self.task.selection_legs, context_of, self.streaks, step, self.evictions,
        ):  # fmt: skip
            self.decision_steps.append(step)
            self.decision_ids.append(landmark)
            self.accepted.append(accept)

    def _context_maker(self, step: int):
        """``context_of(landmark, range, bearing)`` for this step's decisions: the step, leg
        and distance travelled as they are now."""
        estimator, world, subgoals = self.estimator, self.world, self.subgoals
        leg, travelled, command = self.leg, self.travelled, (self.v, self.w)

        def context_of(landmark, rng, bearing):
            return DecisionContext(
                step=step,
                landmark_id=landmark,
                range=rng,
                bearing=bearing,
                estimator=estimator,
                subgoal=subgoals[leg],
                leg=leg,
                travelled=travelled,
                uniforms=world.decision_uniforms[landmark],
                command=command,
            )

        return context_of

    def record(self, step: int) -> tuple[float, float, float]:
        """Step 4a: the true and estimated positions (and, when recording, the poses and the
        pose covariance); returns the estimated pose."""
        mean = self.estimator.mean
        x, y, theta = float(mean[0]), float(mean[1]), float(mean[2])
        self.true_xy[step] = self.world.x, self.world.y
        self.est_xy[step] = x, y
        if self.recording:
            self.true_pose[step] = self.world.pose
            self.est_pose[step] = mean[:3]
            self.pose_cov[step] = self.estimator.cov[:3, :3]
        return x, y, theta

    def advance_subgoal(self, pose: tuple[float, float, float]) -> bool:
        """Step 4b: the next leg when the *estimate* is within the tolerance of the subgoal;
        returns whether that was the last subgoal."""
        goal = self.subgoals[self.leg]
        if math.hypot(goal[0] - pose[0], goal[1] - pose[1]) < self.tolerance:
            self.leg += 1
            return self.leg == len(self.subgoals)
        return False

    def drive(self, step: int, pose: tuple[float, float, float]) -> None:
        """Step 5: the controller commands (v, w) towards the subgoal, the world moves, the
        filter predicts."""
        self.v, self.w = control(
            self.robot, self.gains, pose, self.v, self.w, self.subgoals[self.leg]
        )
        self.world.move(step, self.v, self.w)
        self.estimator.predict(self.v, self.w, self.dt)
        self.travelled += self.v * self.dt

    def result(self, steps: int, success: bool) -> EpisodeResult:
        """The episode's error and decisions' returns (from the task) over its ``steps``."""
        task, estimator = self.task, self.estimator
        true_xy, est_xy = self.true_xy[:steps], self.est_xy[:steps]
        decision_steps = np.asarray(self.decision_steps, dtype=int)
        trace = None
        if self.recording:
            trace = Trace(
                landmarks=self.world.landmarks,
                true_pose=self.true_pose[:steps],
                est_pose=self.est_pose[:steps],
                pose_cov=self.pose_cov[:steps],
                integrated_ids=list(estimator.slot_ids),
            )
        return EpisodeResult(
            task=task.name,
            error=task.error(self.subgoals[-1], true_xy, est_xy),
            success=success,
            steps=steps,
            decision_steps=decision_steps,
            decision_ids=np.asarray(self.decision_ids, dtype=int),
            accepted=np.asarray(self.accepted, dtype=bool),
            returns=task.decision_returns(decision_steps, true_xy, est_xy),
            n_integrated=estimator.n_landmarks,
            trace=trace,
            n_evicted=len(self.evictions),
        )


def episode_function(config: Config, task: Task, selector, runner=None):
    """``seed -> EpisodeResult`` for one selector: this numpy engine, or, when ``runner`` is
    given, ``runner(config, task, selector)`` (the firmware's engines, injected from above by
    whoever may import them). A selector that owns its episodes (``own_episodes``: the
    hindsight oracle, which reruns the episode) builds the function itself."""
    own_episodes = getattr(selector, "own_episodes", None)
    if own_episodes is not None:
        return own_episodes(config, task, runner)
    if runner is not None:
        return runner(config, task, selector)

    def episode(seed):
        return run_episode(config, task, selector, seed)

    return episode
