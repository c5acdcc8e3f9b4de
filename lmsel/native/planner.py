"""The online Monte-Carlo planner: what a user with a large computer would run instead of
learning a policy (issue 15).

At each decision (a first sighting with a free slot while selection is allowed) it draws K
futures from what the robot believes now, finishes each of them twice in compiled C, once
with the landmark accepted and once with it rejected, every later decision taken by a base
policy (M-first by default, or any policy the c engine runs: a compressed network, a k-NN
policy, a firmware heuristic). It gives the base's own answer unless the other answer's
mean return over the K futures is higher by more than ``margin`` standard errors of the
paired difference (``margin = 0``: whichever is higher; a tie keeps the base's). The return
is the task's own (eq. 6, eq. 7): minus the final error in single-goal, minus the mean error
from the decision on in round-trip. Both answers meet the same K futures (common random
numbers), so their difference is not lost in the spread of the futures.

One future, drawn from the robot's belief and from nothing else:

* the true pose and the integrated landmarks: one draw from the filter's joint Gaussian
  N(mean, P);
* the new landmark: where its measured range and bearing, perturbed by the sensor's noise,
  put it from the drawn pose;
* every other landmark: the layout's prior (uniform over the arena) given that it has not
  been sensed yet. A draw within sensor reach of the route so far, taken as the straight line
  from the start to the current estimate, is drawn again (up to ``REDRAWS`` times). The
  landmarks the planner rejected earlier stay rejected; those sighted in this step after the
  candidate count as unseen, because the rollout begins after this decision;
* the motion and sensor noise of every later step, fresh.

Causal by construction: the draws come from the planner's own generator, a
``numpy.random.SeedSequence`` of its ``seed``, the step and the landmark's reserved decision
uniforms (the decision's own randomness, which the random policy uses too); nothing reads the
episode's world. The episode itself runs on the numpy engine (the planner reads its filter);
each rollout loads that filter into an ``lmsel_state`` and runs the c engine's loop in double
(:meth:`lmsel.native.engine.FusedEngine.rollout`).

Cost: 2K rollouts of the rest of the episode per decision.
"""

from __future__ import annotations

import hashlib
import math
import pickle
from functools import partial

import numpy as np

from lmsel.config import Config
from lmsel.engines import LANDMARK_REJECTED, LANDMARK_UNSEEN
from lmsel.errors import UserError
from lmsel.exact.status import Status
from lmsel.native.engine import FirmwareRunner, RolloutStart
from lmsel.selectors.heuristics import MFirstSelector
from lmsel.selectors.tuning import Parameter, tune
from lmsel.slam.linalg import cholesky_lower
from lmsel.tasks import DecisionContext, EpisodeInfo, make_task
from lmsel.tasks.selection import replaces, track_length
from lmsel.world.episode_world import DECISION_UNIFORMS
from lmsel.world.landmarks import draw_landmarks

PLANNER = "planner"  # its --policy name
DEFAULT_SAMPLES = 16  # K, futures per decision
# planner:key=value; only the margin is tuned (on calibration episodes, when not given): K is
# the compute the user grants, the seed a name for the planner's own draws
PLANNER_PARAMETERS = {
    "samples": Parameter("samples", int, 1, 4096, (DEFAULT_SAMPLES,)),
    "seed": Parameter("seed", int, 0, 10**9, (0,)),
    "margin": Parameter("margin", float, 0.0, 100.0, (0.0, 1.0, 2.0)),
}
REDRAWS = 50  # at most this many new draws of an unseen landmark that would have been sensed
PATH_SPACING = 1.0  # m, between the poses that stand for the route driven so far


def tuned_planner(label: str, config: Config, task_name: str, seed: int, base, given: dict):
    """The planner over ``base`` with the ``given`` parameters (PLANNER_PARAMETERS); a margin
    not given is the one of lowest mean error on the calibration episodes of ``seed``
    (lmsel.selectors.tuning), reported as the planner's ``tuning``. ``label`` names the
    planner and its base in the tuning's record and cache."""
    samples = given.get("samples", DEFAULT_SAMPLES)
    make = partial(
        MonteCarloPlanner, config, make_task(config, task_name), base, samples, given.get("seed", 0)
    )
    tuned = {"margin": PLANNER_PARAMETERS["margin"]}
    margin = {k: v for k, v in given.items() if k in tuned}
    base_identity = hashlib.sha256(pickle.dumps(base)).hexdigest()  # two bases of one name
    return tune(label, config, task_name, seed, make, tuned, margin, identity=base_identity)


class Future:
    """One drawn world for a rollout: the arrays :meth:`FusedEngine.rollout` reads, for every
    step of the episode (only the rows from the decision's step on are used)."""

    def __init__(self, cap: int, n_ids: int):
        self.landmarks = np.zeros((n_ids, 2))
        self.motion_noise = np.zeros((cap, 2))
        self.sensor_noise = np.zeros((cap, n_ids, 2))
        self.decision_uniforms = np.zeros((n_ids, DECISION_UNIFORMS))


class MonteCarloPlanner:
    """The planner over ``base`` with ``samples`` futures per decision (see the module)."""

    def __init__(
        self, config: Config, task, base, samples: int = DEFAULT_SAMPLES, seed: int = 0,
        margin: float = 0.0,
    ):  # fmt: skip
        label = getattr(base, "name", base)
        if replaces(base) or track_length(base) > 1 or getattr(base, "full_capacity", False):
            raise UserError(
                f"--policy {PLANNER}:base={label}: the planner finishes its futures with a "
                "base that accepts or rejects at a first sighting with a free slot"
            )
        for name, value in (("samples", samples), ("seed", seed), ("margin", margin)):
            PLANNER_PARAMETERS[name].parse(PLANNER, str(value))  # the ranges --policy checks
        self.config, self.task, self.base = config, task, base
        self.samples, self.seed, self.margin = samples, seed, float(margin)
        self.name = PLANNER if type(base) is MFirstSelector else f"planner({label})"
        self._asked: set[int] = set()
        # the base's c-engine episodes and the future's arrays, made again after unpickling;
        # made now so that a base the c engine cannot run fails at once
        self._episodes = self._future = None
        self._base_episodes()

    def __getstate__(self):  # the compiled engine stays behind (cffi objects do not pickle)
        return {**self.__dict__, "_episodes": None, "_future": None}

    def _base_episodes(self):
        if self._episodes is None:
            self._episodes = FirmwareRunner("c", "double")(self.config, self.task, self.base)
            engine = self._episodes.engine
            self._future = Future(engine.cap, engine.spec.n_ids)
        return self._episodes

    def reset(self, info: EpisodeInfo) -> None:
        self.base.reset(info)
        self._asked = set()

    def decide(self, context: DecisionContext) -> bool:
        episodes = self._base_episodes()
        landmark = context.landmark_id
        self._asked.add(landmark)
        rng = np.random.default_rng(self._seed_sequence(context))
        reject = self._belief_state(context)
        accept = self._with_landmark(reject, context)
        belief = self._belief(context)
        returns = np.zeros((2, self.samples))  # [accept, reject] x future
        for k in range(self.samples):
            pose = self._draw_future(context, belief, rng)
            for row, state in enumerate((accept, reject)):
                true_xy, est_xy, _ = episodes.rollout(
                    RolloutStart(state, pose, context.step, self._future)
                )
                returns[row, k] = self.task.decision_returns(np.zeros(1, int), true_xy, est_xy)[0]
        base_accepts = bool(self.base.decide(context))
        # the paired advantage of the base's answer over the other one, per future
        advantage = (returns[0] - returns[1]) * (1.0 if base_accepts else -1.0)
        error = advantage.std(ddof=1) / math.sqrt(self.samples) if self.samples > 1 else 0.0
        if advantage.mean() < -self.margin * error:
            return not base_accepts
        return base_accepts

    def _seed_sequence(self, context: DecisionContext) -> np.random.SeedSequence:
        """The decision's own seed: the planner's, the step, and the landmark's reserved
        uniforms (the episode's decision randomness, never its world)."""
        words = np.frombuffer(np.ascontiguousarray(context.uniforms).tobytes(), dtype=np.uint32)
        return np.random.SeedSequence(
            [self.seed, int(context.step), int(context.landmark_id), *(int(w) for w in words)]
        )

    def _belief_state(self, context: DecisionContext) -> bytes:
        """The robot's firmware state now, candidate rejected."""
        engine = self._base_episodes().engine
        return firmware_state(engine.ffi, engine.lib, engine.spec.n_ids, context, self._asked)

    def _with_landmark(self, state: bytes, context: DecisionContext) -> bytes:
        """``state`` with the candidate integrated from its observation (lmsel_add_landmark)."""
        engine = self._base_episodes().engine
        ffi = engine.ffi
        accepted = ffi.new("lmsel_state *")
        ffi.memmove(accepted, state, len(state))
        code = engine.lib.lmsel_add_landmark(
            accepted, context.landmark_id, context.range, context.bearing
        )
        if code != Status.OK:
            raise RuntimeError(f"lmsel_add_landmark: {Status(code).name}")
        return bytes(ffi.buffer(accepted))

    def _belief(self, context: DecisionContext):
        """What every future of one decision shares: the factor of the filter's covariance,
        the landmarks never seen, and the route so far."""
        estimator = context.estimator
        dim = estimator.dim
        lower = cholesky_lower(estimator.cov[:dim, :dim], "the filter's covariance")
        unseen = np.ones(self.config.world.n_landmarks, dtype=bool)
        unseen[list(self._asked)] = False
        unseen[list(estimator.slot_ids)] = False
        return lower, unseen, _route_so_far(self.config.world.start, estimator.mean[:2])

    def _draw_future(self, context: DecisionContext, belief, rng: np.random.Generator):
        """Fill ``self._future`` with one world drawn from the belief; returns its true pose."""
        config, future, estimator = self.config, self._future, context.estimator
        sensor, t = config.sensor, context.step
        lower, unseen, path = belief
        truth = estimator.mean[: estimator.dim] + lower @ rng.standard_normal(estimator.dim)
        x, y, theta = float(truth[0]), float(truth[1]), float(truth[2])
        theta = math.remainder(theta, 2.0 * math.pi)
        landmarks = draw_landmarks(config.world, rng)
        for _ in range(REDRAWS):
            sensed = unseen & _within_reach(landmarks, path, sensor)
            if not sensed.any():
                break
            landmarks[sensed] = draw_landmarks(config.world, rng)[: sensed.sum()]
        for slot, identity in enumerate(estimator.slot_ids):
            landmarks[identity] = truth[3 + 2 * slot : 5 + 2 * slot]
        reach = context.range + sensor.range_noise * rng.standard_normal()
        angle = theta + context.bearing + sensor.bearing_noise * rng.standard_normal()
        landmarks[context.landmark_id] = x + reach * math.cos(angle), y + reach * math.sin(angle)
        future.landmarks[:] = landmarks
        future.motion_noise[t:] = rng.standard_normal(future.motion_noise[t:].shape)
        future.sensor_noise[t:] = rng.standard_normal(future.sensor_noise[t:].shape)
        future.decision_uniforms[:] = rng.random(future.decision_uniforms.shape)
        return x, y, theta


def firmware_state(ffi, lib, n_ids: int, context: DecisionContext, rejected) -> bytes:
    """The bytes of an ``lmsel_state`` (of the cffi module ``ffi``, ``lib``) holding a numpy
    episode at a decision: the filter's mean and covariance (packed lower), its slots, each
    landmark's status (``rejected`` those seen and rejected; the rest unseen), the command,
    the distance travelled and the leg."""
    estimator = context.estimator
    state = ffi.new("lmsel_state *")
    lib.lmsel_init(state)
    dim = estimator.dim
    scalar = np.float32 if ffi.sizeof("lmsel_scalar") == 4 else np.float64
    mean = np.ascontiguousarray(estimator.mean[:dim], dtype=scalar)
    ffi.memmove(state.mean, ffi.from_buffer(mean), mean.nbytes)
    rows, cols = np.tril_indices(dim)
    packed = np.ascontiguousarray(estimator.cov[rows, cols], dtype=scalar)
    ffi.memmove(state.cov, ffi.from_buffer(packed), packed.nbytes)
    state.n_landmarks = estimator.n_landmarks
    status = np.full(n_ids, LANDMARK_UNSEEN)
    status[sorted(rejected)] = LANDMARK_REJECTED
    for slot, identity in enumerate(estimator.slot_ids):
        state.slot_id[slot] = identity
        status[identity] = slot
    for identity, value in enumerate(status):
        state.status[identity] = int(value)
    state.v, state.w = context.command
    state.travelled = context.travelled
    state.leg = context.leg
    return bytes(ffi.buffer(state))


def _route_so_far(start, position) -> np.ndarray:
    """Poses (x, y, heading) every PATH_SPACING m on the straight line from the start to the
    estimated position: where the robot has been, as far as the planner assumes."""
    start, position = np.asarray(start, dtype=float), np.asarray(position, dtype=float)
    delta = position - start
    length = float(np.hypot(*delta))
    count = max(2, math.ceil(length / PATH_SPACING) + 1)
    points = start + np.linspace(0.0, 1.0, count)[:, None] * delta
    heading = math.atan2(delta[1], delta[0]) if length > 0 else 0.0
    return np.column_stack((points, np.full(count, heading)))


def _within_reach(landmarks: np.ndarray, path: np.ndarray, sensor) -> np.ndarray:
    """Whether each landmark lies in the sensor's reach (range and field of view, no noise)
    from some pose of ``path``."""
    dx = landmarks[:, None, 0] - path[None, :, 0]
    dy = landmarks[:, None, 1] - path[None, :, 1]
    distance = np.hypot(dx, dy)
    inside = (distance >= sensor.min_range) & (distance <= sensor.max_range)
    if sensor.fov < 2.0 * math.pi:
        bearing = np.arctan2(dy, dx) - path[None, :, 2]
        bearing = np.abs(np.remainder(bearing + math.pi, 2.0 * math.pi) - math.pi)
        inside &= bearing <= 0.5 * sensor.fov
    return inside.any(axis=1)
