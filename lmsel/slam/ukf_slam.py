r"""Fixed-capacity UKF-SLAM with O(n^2) updates.

State: the pose (x, y, theta) followed by up to M landmark slots,
:math:`\mu \in \mathbb{R}^{3+2M}`, :math:`\Sigma \in \mathbb{R}^{(3+2M)^2}`. Both arrays are
allocated once with the capacity; ``m`` slots are in use and only the leading
:math:`n = 3 + 2m` block takes part in any computation. Unused slots never enter sigma points.

Every step draws sigma points over a small sub-state s only, and carries the rest of the
state through the cross-covariances (statistical linearisation). With the fixed spread of
:mod:`lmsel.slam.unscented` this equals the full-state UKF, and costs:

* predict: sigma points over [pose, n_v, n_w] (d = 5); the pose-landmark block is mapped by
  :math:`A = C^T P_{pp}^{-1}`, O(n);
* update: sigma points over [pose, the k observed landmarks] (d = 3 + 2k, k <= update_batch);
  the gain touches the whole covariance once, :math:`P \leftarrow P - G G^T`, O(n^2 k);
* landmark initialisation: sigma points over [pose, n_rho, n_phi] (d = 5), appended in one
  step from the first observation, O(n);
* landmark removal: the marginal, i.e. the slot's rows and columns deleted, O(n^2) copies.

Angles: sigma-point headings are offsets of one heading and never wrapped, so their weighted
mean is already circular. Predicted bearings come wrapped out of atan2; their mean is the
centre bearing plus the weighted mean of the wrapped deviations from it (the intrinsic mean on
the circle, exact while the spread is below pi, valid with negative weights). Every angular
residual is wrapped, and so is the heading after every change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmsel.angles import wrap_near, wrap_scalar
from lmsel.config import NOISE_PERIOD, Config, noise_factor
from lmsel.errors import CapacityFullError, InputError
from lmsel.slam import models
from lmsel.slam.linalg import (
    FilterDivergedError,
    cholesky_lower,
    solve_lower,
    solve_lower_transposed,
)
from lmsel.slam.unscented import paired_differences, sigma_points, weights

LOG_2PI_E = math.log(2.0 * math.pi * math.e)


@dataclass(frozen=True)
class NoiseModel:
    """The filter's belief about its noise (no drift: the drift is unmodelled)."""

    speed_noise: float
    turn_noise_per_metre: float
    turn_noise: float
    range_noise: float
    bearing_noise: float

    @classmethod
    def from_config(cls, config: Config) -> NoiseModel:
        r, s, f = config.robot, config.sensor, config.filter
        return cls(
            speed_noise=r.speed_noise * f.process_noise_scale,
            turn_noise_per_metre=r.turn_noise_per_metre * f.process_noise_scale,
            turn_noise=r.turn_noise * f.process_noise_scale,
            range_noise=s.range_noise * f.observation_noise_scale,
            bearing_noise=s.bearing_noise * f.observation_noise_scale,
        )

    def control_std(self, v: float, w: float, dt: float = NOISE_PERIOD) -> tuple[float, float]:
        """The control noises' standard deviations for a step of dt: the stated ones times
        sqrt(NOISE_PERIOD / dt) (a density; exactly 1 at NOISE_PERIOD, the default dt)."""
        k = noise_factor(dt)
        return (
            self.speed_noise * abs(v) * k,
            (self.turn_noise_per_metre * abs(v) + self.turn_noise * abs(w)) * k,
        )


class UkfSlam:
    """The research (numpy) engine of the fixed-capacity filter."""

    def __init__(
        self,
        capacity: int,
        noise: NoiseModel,
        initial_pose: tuple[float, float, float],
        initial_pose_std: tuple[float, float, float],
        spread: float = 5.0,
        beta: float = 2.0,
        update_batch: int = 2,
        gate_threshold: float = math.inf,
        robust_threshold: float = math.inf,
        init_noise_scale: float = 1.0,
        landmark_noise: float = 0.0,
    ):
        if capacity < 1:
            raise InputError(f"capacity must be >= 1, got {capacity}")
        if spread < 3 + 2 * update_batch or spread < 5:
            raise ValueError("spread must be at least the largest sub-state dimension")
        self.capacity = capacity
        self.noise = noise
        self.spread = float(spread)
        self.beta = float(beta)
        self.update_batch = update_batch
        self.gate_threshold = float(gate_threshold)
        self.n_gated = 0  # observations the innovation gate refused
        self.robust_threshold = float(robust_threshold)
        self.n_inflated = 0  # observations the robust update fused with inflated noise
        self.init_noise_scale = float(init_noise_scale)
        self.landmark_var_rate = float(landmark_noise) ** 2  # m^2/s, the landmarks' walk
        self._inv_two_root_c = 1.0 / (2.0 * math.sqrt(self.spread))
        self._root_c = math.sqrt(self.spread)
        self._wm5, self._wc5 = weights(5, self.spread, self.beta)
        self._predict_offsets = np.zeros((11, 5))
        self._predict_centre = np.zeros(5)
        self._observation_variances = np.tile(
            [noise.range_noise**2, noise.bearing_noise**2], update_batch
        )
        size = 3 + 2 * capacity
        self.mean = np.zeros(size)
        self.cov = np.zeros((size, size))
        self.mean[:3] = initial_pose
        self.cov[:3, :3] = np.diag(np.square(initial_pose_std))
        self.n_landmarks = 0
        self.slot_ids: list[int] = []  # landmark identity held by each used slot
        self.slot_of: dict[int, int] = {}

    @classmethod
    def from_config(cls, config: Config, capacity: int | None = None) -> UkfSlam:
        (ax, ay), (bx, by) = config.world.start, config.world.goal
        f = config.filter
        return cls(
            capacity=f.capacity if capacity is None else capacity,
            noise=NoiseModel.from_config(config),
            initial_pose=(ax, ay, math.atan2(by - ay, bx - ax)),
            initial_pose_std=(
                f.initial_position_std,
                f.initial_position_std,
                f.initial_heading_std,
            ),
            spread=f.sigma_spread,
            beta=f.ut_beta,
            update_batch=f.update_batch,
            gate_threshold=f.gate_threshold,
            robust_threshold=f.robust_threshold,
            init_noise_scale=f.init_noise_scale,
            landmark_noise=f.landmark_noise,
        )

    def copy(self) -> UkfSlam:
        """An independent filter in the same state (for look-ahead computations)."""
        other = object.__new__(UkfSlam)
        other.__dict__.update(self.__dict__)
        n = self.dim
        other.mean = self.mean.copy()
        other.cov = np.zeros_like(self.cov)
        other.cov[:n, :n] = self.cov[:n, :n]
        other.slot_ids = list(self.slot_ids)
        other.slot_of = dict(self.slot_of)
        other._predict_offsets = np.zeros_like(self._predict_offsets)
        other._predict_centre = np.zeros_like(self._predict_centre)
        return other

    # -- views -----------------------------------------------------------------------------

    @property
    def dim(self) -> int:
        """n = 3 + 2m, the size of the active state."""
        return 3 + 2 * self.n_landmarks

    @property
    def is_full(self) -> bool:
        return self.n_landmarks >= self.capacity

    @property
    def pose(self) -> np.ndarray:
        return self.mean[:3]

    @property
    def pose_cov(self) -> np.ndarray:
        return self.cov[:3, :3]

    def landmark_positions(self) -> np.ndarray:
        """(m, 2) view of the integrated landmarks' estimated positions."""
        return self.mean[3 : self.dim].reshape(-1, 2)

    def pose_entropy(self) -> float:
        r"""Entropy of the pose marginal (paper eq. 12):
        :math:`H = \ln\sqrt{(2\pi e)^3 |\Sigma_{pp}|}`."""
        sign, logdet = np.linalg.slogdet(self.cov[:3, :3])
        if sign <= 0:
            raise FilterDivergedError("pose covariance is not positive definite")
        return 0.5 * (3.0 * LOG_2PI_E + logdet)

    # -- predict ---------------------------------------------------------------------------

    def predict(self, v: float, w: float, dt: float) -> None:
        """Propagate the pose through the motion model with control noise; O(n).

        Sigma points over [pose, n_v, n_w] (d = 5). The pose-landmark block becomes
        A P_pl, A = C^T P_pp^-1 = (1/(2 sqrt c)) D^T L^-1 with D the paired differences of
        the moved pose over the three pose sigma pairs; the landmark block is unchanged, but
        for a random walk of every landmark (filter.landmark_noise: its variance rate times dt
        added to each landmark's x and y) when one is configured.
        """
        if not (math.isfinite(v) and math.isfinite(w)):
            raise InputError(f"control must be finite, got v={v!r}, w={w!r}")
        if not (dt > 0 and math.isfinite(dt)):
            raise InputError(f"dt must be > 0, got {dt!r}")
        n = self.dim
        cov = self.cov
        lower = cholesky_lower(cov[:3, :3], "pose covariance")
        std_v, std_w = self.noise.control_std(v, w, dt)
        offsets = self._predict_offsets  # (11, 5), zero except where written below
        scaled = lower.T * self._root_c
        offsets[1:4, :3] = scaled
        offsets[6:9, :3] = -scaled
        offsets[4, 3] = self._root_c * std_v
        offsets[5, 4] = self._root_c * std_w
        offsets[9, 3] = -offsets[4, 3]
        offsets[10, 4] = -offsets[5, 4]
        self._predict_centre[:3] = self.mean[:3]
        moved = models.motion(self._predict_centre + offsets, v, w, dt)
        # The moved headings are the prior heading plus offsets and turns, never wrapped, so
        # their plain weighted mean is the circular mean; only the result is wrapped.
        new_pose = self._wm5 @ moved
        deviations = moved - new_pose
        new_pose[2] = wrap_scalar(float(new_pose[2]))
        self.mean[:3] = new_pose
        if n > 3:
            paired = deviations[1:4] - deviations[6:9]  # (3, 3)
            cross = paired.T @ solve_lower(lower, cov[:3, 3:n])
            cross *= self._inv_two_root_c
            cov[:3, 3:n] = cross
            cov[3:n, :3] = cross.T
        cov[:3, :3] = (deviations.T * self._wc5) @ deviations
        if self.landmark_var_rate > 0 and n > 3:
            diagonal = np.arange(3, n)
            cov[diagonal, diagonal] += self.landmark_var_rate * dt

    # -- update ----------------------------------------------------------------------------

    def update(self, ids, ranges, bearings) -> None:
        """Fuse observations of already-integrated landmarks, ``update_batch`` at a time.

        Observations are processed in the order given (the episode loop passes them in
        ascending identity); every batch is one joint UKF update over [pose, its landmarks].
        """
        count = len(ids)
        z = np.empty(2 * count)
        z[0::2] = ranges
        z[1::2] = bearings
        if not math.isfinite(z.sum()) or min(ranges) < 0:
            raise InputError("observations must be finite with ranges >= 0")
        batch = self.update_batch
        for start in range(0, count, batch):
            stop = min(start + batch, count)
            self._update_batch(ids[start:stop], z[2 * start : 2 * stop])

    def _update_batch(self, ids, z: np.ndarray, gate: bool = True) -> None:
        """One joint update; z interleaves (range, bearing) per landmark.

        Innovation gate (when ``gate_threshold`` is finite): each observation j is tested with
        its own 2 x 2 block S_jj of the joint innovation covariance (the single-landmark
        innovation covariance: the sub-state transform is exact for marginals),
        r_j^T S_jj^-1 r_j > threshold, written as q > threshold det(S_jj) with
        q = c r0^2 - 2 b r0 r1 + a r1^2. The failing observations are dropped and counted,
        and the rest of the batch is fused jointly, without a second test.

        Robust update (when ``robust_threshold`` k^2 is finite), on the observations that are
        fused: where r_j^T S_jj^-1 r_j = q / det(S_jj) exceeds k^2, observation j's noise
        variances are scaled by sqrt(q / (det k^2)) (Huber's weight), i.e. S_jj's diagonal
        grows by (that - 1) R_j; the joint update then runs on the inflated S.
        """
        k = len(ids)
        index = [0, 1, 2]
        for landmark in ids:
            slot = self.slot_of.get(int(landmark))
            if slot is None:
                raise InputError(f"landmark {landmark} is not integrated")
            index += (3 + 2 * slot, 4 + 2 * slot)
        n = self.dim
        d = 3 + 2 * k
        cov = self.cov
        sub = np.array(index)
        lower = cholesky_lower(cov[sub[:, None], sub], "observed sub-state covariance")
        points = sigma_points(self.mean[sub], lower, self.spread)
        predicted = models.range_bearing(points, k)
        wm, wc = weights(d, self.spread, self.beta)
        z_mean, dz = self._mean_and_deviations(predicted, wm, angle_col=slice(1, None, 2))

        innovation_cov = (dz.T * wc) @ dz
        innovation_cov.flat[:: 2 * k + 1] += self._observation_variances[: 2 * k]
        residual = z - z_mean
        residual[1::2] = wrap_near(residual[1::2])
        if gate and math.isfinite(self.gate_threshold):
            a = innovation_cov[0::2, 0::2].diagonal()
            c = innovation_cov[1::2, 1::2].diagonal()
            b = innovation_cov[0::2, 1::2].diagonal()
            r0, r1 = residual[0::2], residual[1::2]
            q = ((c * r0) * r0 - ((b + b) * r0) * r1) + (a * r1) * r1
            refused = q > self.gate_threshold * (a * c - b * b)
            if refused.any():
                self.n_gated += int(refused.sum())
                keep = np.flatnonzero(~refused)
                if keep.size:
                    kept_z = np.stack([z[0::2][keep], z[1::2][keep]], axis=1).ravel()
                    self._update_batch([ids[i] for i in keep], kept_z, gate=False)
                return
        if math.isfinite(self.robust_threshold):
            self._inflate_outliers(innovation_cov, residual, k)
        # P_xz = P_xs P_ss^-1 P_sz = P_xs (1/(2 sqrt c)) L^-T Delta.
        gain_basis = solve_lower_transposed(lower, paired_differences(dz))
        cross = cov[:n, sub] @ gain_basis  # (n, 2k), still without the 1/(2 sqrt c)
        cross *= self._inv_two_root_c
        s_lower = cholesky_lower(innovation_cov, "innovation covariance")
        g = solve_lower(s_lower, cross.T).T  # P_xz S_L^-T
        self.mean[:n] += g @ solve_lower(s_lower, residual)
        self.mean[2] = wrap_scalar(float(self.mean[2]))
        cov[:n, :n] -= g @ g.T

    def _inflate_outliers(self, innovation_cov: np.ndarray, residual: np.ndarray, k: int) -> None:
        """Huber's weight on each observation beyond the robust threshold (in place)."""
        a = innovation_cov[0::2, 0::2].diagonal()
        c = innovation_cov[1::2, 1::2].diagonal()
        b = innovation_cov[0::2, 1::2].diagonal()
        r0, r1 = residual[0::2], residual[1::2]
        q = ((c * r0) * r0 - ((b + b) * r0) * r1) + (a * r1) * r1
        ratio = q / ((a * c - b * b) * self.robust_threshold)
        outliers = ratio > 1.0
        if outliers.any():
            self.n_inflated += int(outliers.sum())
            extra = np.repeat(np.where(outliers, np.sqrt(ratio) - 1.0, 0.0), 2)
            innovation_cov.flat[:: 2 * k + 1] += extra * self._observation_variances[: 2 * k]

    # -- landmark initialisation -----------------------------------------------------------

    def add_landmark(self, landmark: int, rng: float, bearing: float) -> int:
        """Integrate a new landmark from its first observation; returns its slot."""
        if self.is_full:
            raise CapacityFullError(f"filter capacity {self.capacity} is full")
        if not (math.isfinite(rng) and math.isfinite(bearing)) or rng < 0:
            raise InputError(
                f"observation must be finite with range >= 0, got {rng!r}, {bearing!r}"
            )
        landmark = int(landmark)
        if landmark in self.slot_of:
            raise InputError(f"landmark {landmark} is already integrated")
        n = self.dim
        cov = self.cov
        lower = np.zeros((5, 5))
        lower[:3, :3] = cholesky_lower(cov[:3, :3], "pose covariance")
        lower[3, 3] = self.noise.range_noise * self.init_noise_scale
        lower[4, 4] = self.noise.bearing_noise * self.init_noise_scale
        sub_mean = np.zeros(5)
        sub_mean[:3] = self.mean[:3]
        points = sigma_points(sub_mean, lower, self.spread)
        placed = models.inverse_observation(points, rng, bearing)
        wm, wc = weights(5, self.spread, self.beta)
        position = wm @ placed
        deviations = placed - position
        # P_xl = P_x,pose P_pp^-1 C, C = (1/(2 sqrt c)) L D  =>  P_x,pose (1/(2 sqrt c)) L^-T D
        basis = solve_lower_transposed(lower[:3, :3], paired_differences(deviations)[:3])
        cross = cov[:n, :3] @ (basis * self._inv_two_root_c)  # (n, 2)
        self.mean[n : n + 2] = position
        cov[:n, n : n + 2] = cross
        cov[n : n + 2, :n] = cross.T
        cov[n : n + 2, n : n + 2] = (deviations.T * wc) @ deviations
        slot = self.n_landmarks
        self.slot_ids.append(landmark)
        self.slot_of[landmark] = slot
        self.n_landmarks += 1
        return slot

    # -- landmark removal ------------------------------------------------------------------

    def remove_landmark(self, landmark: int) -> int:
        """Marginalise an integrated landmark out of the Gaussian; returns the slot it held.

        The marginal of a Gaussian in covariance form is its other rows and columns, so the
        removal deletes the slot's two rows and columns of mean and covariance: the later
        slots move down by one (slots stay in the order of integration), the vacated last
        rows are zeroed, and the next integrated landmark takes the freed capacity. O(n^2)
        data movement, no arithmetic. The identity becomes unknown to the filter: seen again
        it is a new first sighting (the episode loop marks it unseen).
        """
        landmark = int(landmark)
        slot = self.slot_of.get(landmark)
        if slot is None:
            raise InputError(f"landmark {landmark} is not integrated")
        n = self.dim
        first = 3 + 2 * slot
        mean, cov = self.mean, self.cov
        mean[first : n - 2] = mean[first + 2 : n]  # numpy copies overlapping slices safely
        cov[first : n - 2, :n] = cov[first + 2 : n, :n]
        cov[:n, first : n - 2] = cov[:n, first + 2 : n]
        mean[n - 2 : n] = 0.0
        cov[n - 2 : n, :n] = 0.0
        cov[:n, n - 2 : n] = 0.0
        del self.slot_ids[slot]
        del self.slot_of[landmark]
        for later, identity in enumerate(self.slot_ids[slot:], start=slot):
            self.slot_of[identity] = later
        self.n_landmarks -= 1
        return slot

    # -- helpers ---------------------------------------------------------------------------

    @staticmethod
    def _mean_and_deviations(values: np.ndarray, wm: np.ndarray, angle_col):
        """Weighted mean of sigma-point values, with intrinsic circular means in the angle
        columns; returns (mean, deviations). Overwrites ``values`` (the caller's scratch)."""
        centre = values[0].copy()
        values -= centre
        values[:, angle_col] = wrap_near(values[:, angle_col])
        shift = wm @ values
        values -= shift
        mean = centre + shift
        mean[angle_col] = wrap_near(mean[angle_col])
        return mean, values
