"""One closed-loop episode: the world, the robot's filter and controller, and a selector.

Per step t:
  1. the world senses from the true pose (noise row t);
  2. the filter fuses the observations of integrated landmarks, in ascending identity order,
     in joint updates of at most ``filter.update_batch`` observations;
  3. each first sighting (ascending identity) goes to the selector while selection is allowed
     and a slot is free; accepted landmarks are initialised from that observation;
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
from lmsel.tasks.selection import DecisionContext, EpisodeInfo, Selector
from lmsel.tasks.tasks import Task
from lmsel.world import EpisodeWorld


def fuse_and_select(estimator: UkfSlam, status: np.ndarray, ids, ranges, bearings, selector,
                    allow_selection: bool, context_of) -> list[tuple[int, bool]]:  # fmt: skip
    """What the robot does with one set of observations (a step, or a camera frame):

    fuse those of integrated landmarks (in the order given: ascending identity), mark every
    first sighting rejected, then offer the first sightings in order to ``selector`` while
    selection is allowed and a slot is free, integrating the accepted ones. ``status`` holds
    LANDMARK_UNSEEN, LANDMARK_REJECTED or the slot per identity;
    ``context_of(landmark, range, bearing)`` makes
    the DecisionContext. Returns the (landmark, accepted) decisions.
    """
    decisions: list[tuple[int, bool]] = []
    if not ids.size:
        return decisions
    state = status[ids]
    integrated = (state >= 0).nonzero()[0]
    if integrated.size:
        estimator.update(ids[integrated], ranges[integrated], bearings[integrated])
    fresh = (state == LANDMARK_UNSEEN).nonzero()[0]
    if not fresh.size:
        return decisions
    status[ids[fresh]] = LANDMARK_REJECTED
    if allow_selection:
        for index in fresh:
            if estimator.is_full:
                break
            landmark = int(ids[index])
            context = context_of(landmark, float(ranges[index]), float(bearings[index]))
            accept = bool(selector.decide(context))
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


def run_episode(
    config: Config,
    task: Task,
    selector: Selector,
    seed: np.random.SeedSequence,
    record: bool = False,
) -> EpisodeResult:
    cap = task.step_cap(config)
    world = EpisodeWorld(config, seed, cap)
    estimator = UkfSlam.from_config(config)
    robot, gains, dt = config.robot, config.controller, config.robot.dt
    tolerance = gains.goal_tolerance
    n_ids = config.world.n_landmarks
    status = np.full(n_ids, LANDMARK_UNSEEN, dtype=np.int64)  # marker or filter slot
    subgoals = task.subgoals
    selector.reset(
        EpisodeInfo(
            capacity=estimator.capacity,
            n_landmarks=n_ids,
            selection_length=task.first_leg_length,
            task=task.name,
        )
    )
    true_xy = np.empty((cap, 2))
    est_xy = np.empty((cap, 2))
    if record:
        true_pose, est_pose, pose_cov = (
            np.empty((cap, 3)),
            np.empty((cap, 3)),
            np.empty((cap, 3, 3)),
        )
    decision_steps: list[int] = []
    decision_ids: list[int] = []
    accepted: list[bool] = []
    v = w = travelled = 0.0
    leg = 0
    success = False
    step = 0
    for step in range(cap):
        obs = world.sense(step)

        def context_of(landmark, rng, bearing, step=step, leg=leg, travelled=travelled):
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
            )

        for landmark, accept in fuse_and_select(
            estimator, status, obs.ids, obs.ranges, obs.bearings, selector,
            leg < task.selection_legs, context_of,
        ):  # fmt: skip
            decision_steps.append(step)
            decision_ids.append(landmark)
            accepted.append(accept)
        mean = estimator.mean
        x, y, theta = float(mean[0]), float(mean[1]), float(mean[2])
        true_xy[step] = world.x, world.y
        est_xy[step] = x, y
        if record:
            true_pose[step] = world.pose
            est_pose[step] = mean[:3]
            pose_cov[step] = estimator.cov[:3, :3]
        goal = subgoals[leg]
        if math.hypot(goal[0] - x, goal[1] - y) < tolerance:
            leg += 1
            if leg == len(subgoals):
                success = True
                break
            goal = subgoals[leg]
        v, w = control(robot, gains, (x, y, theta), v, w, goal)
        world.move(step, v, w)
        estimator.predict(v, w, dt)
        travelled += v * dt
    steps = step + 1
    true_xy, est_xy = true_xy[:steps], est_xy[:steps]
    decision_steps_arr = np.asarray(decision_steps, dtype=int)
    trace = None
    if record:
        trace = Trace(
            landmarks=world.landmarks,
            true_pose=true_pose[:steps],
            est_pose=est_pose[:steps],
            pose_cov=pose_cov[:steps],
            integrated_ids=list(estimator.slot_ids),
        )
    return EpisodeResult(
        task=task.name,
        error=task.error(subgoals[-1], true_xy, est_xy),
        success=success,
        steps=steps,
        decision_steps=decision_steps_arr,
        decision_ids=np.asarray(decision_ids, dtype=int),
        accepted=np.asarray(accepted, dtype=bool),
        returns=task.decision_returns(decision_steps_arr, true_xy, est_xy),
        n_integrated=estimator.n_landmarks,
        trace=trace,
    )


def episode_function(config: Config, task: Task, selector, runner=None):
    """``seed -> EpisodeResult`` for one selector: this numpy engine, or, when ``runner`` is
    given, ``runner(config, task, selector)`` (the firmware's engines, injected from above by
    whoever may import them)."""
    if runner is not None:
        return runner(config, task, selector)

    def episode(seed):
        return run_episode(config, task, selector, seed)

    return episode
