"""Look-ahead information gain (after Carlone & Karaman, T-RO 2018, "Attention and
Anticipation in Fast Visual-Inertial Navigation", and Zhao & Vela, IROS 2018).

At a first sighting:

1. roll the controller forward from the current estimate and command towards the current
   subgoal, noise free, for H steps: the predicted poses p_0 (now) .. p_H;
2. build the information matrix Omega_0 of those poses: the pose marginal's prior on p_0, the
   odometry factors p_t -> p_{t+1} (the filter's control noise mapped through the motion
   model's Jacobian, plus a floor of ``ODOMETRY_FLOOR`` on the diagonal since two noises
   drive three coordinates), and the anticipated range-bearing observations of every
   integrated landmark from each predicted pose that sees it (range and field of view at its
   estimated position), Jacobians at the predicted poses, the landmark marginalised out (its
   prior: the inverse of its marginal covariance in the filter);
3. Delta_j, the candidate's observations (now, and from every later pose that sees it), its
   position marginalised out with no prior: a landmark seen once gives the poses nothing;
4. gain = logdet(Omega_0 + Delta_j) - logdet(Omega_0), accepted when above a threshold.

H and the threshold are tuned on calibration episodes (:mod:`lmsel.selectors.tuning`).
"""

from __future__ import annotations

import math

import numpy as np

from lmsel.angles import wrap
from lmsel.config import Config
from lmsel.errors import ConfigError
from lmsel.features import GAIN_HORIZON
from lmsel.selectors.front_end import candidate_position
from lmsel.selectors.tuning import Parameter
from lmsel.tasks.controller import control
from lmsel.tasks.selection import DecisionContext, EpisodeInfo

ANTICIPATORY_PARAMETERS = {
    # 32: a reduced reproduction's tuning chose the old edge, 16, at N = 50, M = 10
    "horizon": Parameter("horizon", int, 1, 1_000, (4, 8, 16, 32)),
    # nats; the gains of a 50-landmark world run from ~0.1 to ~2 at H = 4, to ~13 at H = 16,
    # and 0 accepts everything (M-first)
    "threshold": Parameter("threshold", float, -1e6, 1e6, (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)),
}
ODOMETRY_FLOOR = 1e-6  # m^2 / rad^2 on the odometry covariance's diagonal


def predicted_path(config: Config, pose, command, subgoal, horizon: int):
    """Poses (H+1, 3) and the commands (H, 2) that drive p_t to p_{t+1}, noise free."""
    robot, gains, dt = config.robot, config.controller, config.robot.dt
    poses = np.empty((horizon + 1, 3))
    commands = np.empty((horizon, 2))
    poses[0] = pose
    v, w = command
    for t in range(horizon):
        x, y, theta = poses[t]
        v, w = control(robot, gains, (float(x), float(y), float(theta)), v, w, subgoal)
        mid = theta + 0.5 * w * dt
        poses[t + 1] = x + v * dt * math.cos(mid), y + v * dt * math.sin(mid), theta + w * dt
        commands[t] = v, w
    return poses, commands


def odometry_information(estimator, poses, commands, dt: float) -> np.ndarray:
    """The prior on p_0 and the odometry factors, as one (3(H+1))^2 information matrix."""
    size = 3 * len(poses)
    omega = np.zeros((size, size))
    omega[:3, :3] = np.linalg.inv(estimator.cov[:3, :3])
    for t, (v, w) in enumerate(commands):
        mid = poses[t, 2] + 0.5 * w * dt
        c, s = math.cos(mid), math.sin(mid)
        jacobian = np.array([[1.0, 0.0, -v * dt * s], [0.0, 1.0, v * dt * c], [0.0, 0.0, 1.0]])
        half = 0.5 * v * dt * dt
        noise = np.array([[dt * c, -half * s], [dt * s, half * c], [0.0, dt]])
        std_v, std_w = estimator.noise.control_std(v, w, dt)
        q = noise @ np.diag([std_v**2, std_w**2]) @ noise.T + ODOMETRY_FLOOR * np.eye(3)
        q_inv = np.linalg.inv(q)
        a, b = slice(3 * t, 3 * t + 3), slice(3 * t + 3, 3 * t + 6)
        omega[a, a] += jacobian.T @ q_inv @ jacobian
        omega[a, b] -= jacobian.T @ q_inv
        omega[b, a] -= q_inv @ jacobian
        omega[b, b] += q_inv
    return omega


def visible(config: Config, poses: np.ndarray, landmark: np.ndarray) -> np.ndarray:
    """Which predicted poses would see a landmark at ``landmark`` (range and field of view)."""
    sensor = config.sensor
    dx, dy = landmark[0] - poses[:, 0], landmark[1] - poses[:, 1]
    reach = np.hypot(dx, dy)
    seen = (reach >= sensor.min_range) & (reach <= sensor.max_range)
    if sensor.fov < 2.0 * math.pi:
        seen &= np.abs(wrap(np.arctan2(dy, dx) - poses[:, 2])) <= 0.5 * sensor.fov
    return seen


def landmark_information(estimator, poses, landmark, seen, prior=None) -> np.ndarray:
    """The pose information of a landmark's observations from the poses ``seen``, its
    position (prior information ``prior``, 2 x 2, or none) marginalised out (Schur)."""
    size = 3 * len(poses)
    out = np.zeros((size, size))
    at = np.flatnonzero(seen)
    if not at.size:
        return out
    dx, dy = landmark[0] - poses[at, 0], landmark[1] - poses[at, 1]
    q = dx * dx + dy * dy
    r = np.sqrt(q)
    # rows: range, bearing; the landmark's Jacobian is minus the pose's position part
    j_pose = np.zeros((at.size, 2, 3))
    j_pose[:, 0, 0], j_pose[:, 0, 1] = -dx / r, -dy / r
    j_pose[:, 1, 0], j_pose[:, 1, 1], j_pose[:, 1, 2] = dy / q, -dx / q, -1.0
    j_landmark = -j_pose[:, :, :2]
    r_inv = np.diag([1.0 / estimator.noise.range_noise**2, 1.0 / estimator.noise.bearing_noise**2])
    pose_blocks = np.einsum("tki,kl,tlj->tij", j_pose, r_inv, j_pose)
    cross = np.einsum("tki,kl,tlj->tij", j_pose, r_inv, j_landmark)  # (t, 3, 2)
    landmark_block = np.einsum("tki,kl,tlj->ij", j_landmark, r_inv, j_landmark)
    if prior is not None:
        landmark_block = landmark_block + prior
    index = (3 * at[:, None] + np.arange(3)).ravel()
    stacked = cross.reshape(-1, 2)
    out[np.ix_(index, index)] -= stacked @ np.linalg.solve(landmark_block, stacked.T)
    for t, block in zip(at, pose_blocks, strict=True):
        out[3 * t : 3 * t + 3, 3 * t : 3 * t + 3] += block
    return out


def logdet(matrix: np.ndarray) -> float:
    sign, value = np.linalg.slogdet(matrix)
    return value if sign > 0 else -math.inf


def anticipated_gain(config: Config, context: DecisionContext, horizon: int) -> float:
    """logdet(Omega_0 + Delta_j) - logdet(Omega_0) of the candidate in ``context``."""
    estimator = context.estimator
    poses, commands = predicted_path(
        config, estimator.mean[:3], context.command, context.subgoal, horizon
    )
    omega = odometry_information(estimator, poses, commands, config.robot.dt)
    positions = estimator.landmark_positions()
    future = np.arange(len(poses)) > 0  # the integrated ones' present sighting is fused already
    for slot, position in enumerate(positions):
        seen = visible(config, poses, position) & future
        if seen.any():
            block = slice(3 + 2 * slot, 5 + 2 * slot)
            prior = np.linalg.inv(estimator.cov[block, block])
            omega += landmark_information(estimator, poses, position, seen, prior)
    candidate = candidate_position(context)
    seen = visible(config, poses, candidate)
    seen[0] = True  # the sighting itself
    delta = landmark_information(estimator, poses, candidate, seen)
    return logdet(omega + delta) - logdet(omega)


def gain_feature(sighting) -> float:
    """The feature g_ant (:mod:`lmsel.features`): this selector's score at H = GAIN_HORIZON,
    so that a learned policy can weigh it against the other features instead of comparing it
    with one threshold. A singular information matrix (never met) counts as no gain."""
    if sighting.config is None:
        raise ConfigError("features: g_ant needs the scenario's configuration (a bound spec)")
    gain = anticipated_gain(sighting.config, sighting.context, GAIN_HORIZON)
    return gain if math.isfinite(gain) else 0.0


class AnticipatorySelector:
    """Accept when the look-ahead gain over ``horizon`` steps exceeds ``threshold``."""

    name = "anticipatory"

    def __init__(self, config: Config, horizon: int, threshold: float):
        if not (isinstance(horizon, int) and horizon >= 1):
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        if not math.isfinite(threshold):
            raise ValueError(f"threshold must be finite, got {threshold!r}")
        self.config, self.horizon, self.threshold = config, horizon, float(threshold)

    def reset(self, info: EpisodeInfo) -> None:
        pass

    def decide(self, context: DecisionContext) -> bool:
        return anticipated_gain(self.config, context, self.horizon) > self.threshold
