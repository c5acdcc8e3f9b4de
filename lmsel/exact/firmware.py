r"""The exact engine: a Python model of the generated firmware, operation for operation.

This is the specification of ``codegen/templates/c/lmsel.c.j2``: each C function names its
twin here on the line above it (``/* twin: lmsel.exact.firmware.FirmwareModel.update */``;
``tests/test_twins.py`` checks that every one exists), and the names are the C's where the
split allows (``lmsel_update`` is :meth:`FirmwareModel.update`, ``update_batch_once`` is
:meth:`FirmwareModel.update_batch_once`). It implements the same
filter as :mod:`lmsel.slam.ukf_slam` (sub-state sigma points with the dimension-independent
spread, joint updates of at most ``update_batch`` observations), the controller, the
features and the d-3-1 selector, but the way the C does: in one scalar type, with the
transcendentals of :mod:`lmsel.exact.numerics`, and with every sum written out in a fixed
order. numpy is used only elementwise: where the C loops over i and j, the model computes all
(i, j) at once but walks every reduction index k in the C's order, so each element sees the
same IEEE operations in the same order. There is no ``@``, ``sum`` or LAPACK call here,
because their summation order is their own.

The covariance is stored packed, the lower triangle row by row:
:math:`P_{ij} = \mathtt{cov}[i(i+1)/2 + j]` for :math:`j \le i`; an element is only ever
computed once, from the lower-triangle indices, and read through the same index for (i, j)
and (j, i).

Weighted sums over sigma points follow one rule, used for means and covariances alike:

.. math::
    \textstyle\sum_i W_i f_i = W_0 f_0 + W_i \bigl(\ldots((f_1 + f_2) + f_3) \ldots + f_{2d}\bigr)

(all non-centre weights are equal), and every other sum starts from zero and adds its terms in
ascending index order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lmsel.engines import LANDMARK_REJECTED, LANDMARK_UNSEEN
from lmsel.exact import features as exact_features
from lmsel.exact.features import ExactSighting
from lmsel.exact.selectors import SelectorKind, heuristic_accept
from lmsel.exact.spec import FirmwareSpec
from lmsel.exact.status import Status
from lmsel.slam.linalg import FilterDivergedError


class FirmwareFault(Exception):
    """A firmware call returned an error status (carried as ``status``)."""

    def __init__(self, status: Status, where: str):
        super().__init__(f"{where}: {Status(status).name}")
        self.status, self.where = status, where

    def __reduce__(self):
        # rebuilt from its arguments when a worker process sends it back (the default would
        # call __init__ with the message alone)
        return type(self), (self.status, self.where)

    @staticmethod
    def of(status: Status, where: str) -> FirmwareFault:
        """The fault of an episode's call: a divergence is the user's, as on the numpy
        engine (:class:`FilterDivergedFault`); any other status is a fault of lmsel's."""
        status = Status(status)
        if status == Status.ERR_DIVERGED:
            return FilterDivergedFault(status, where)
        return FirmwareFault(status, where)


class FilterDivergedFault(FirmwareFault, FilterDivergedError):
    """ERR_DIVERGED: the firmware's covariance lost positive definiteness."""

    def __init__(self, status: Status, where: str):
        FilterDivergedError.__init__(self, f"the firmware's ERR_DIVERGED at {where}")
        self.status, self.where = status, where

    __reduce__ = FirmwareFault.__reduce__


@dataclass
class StepOutput:
    """What one step reports (mirrors ``lmsel_output`` in the C header)."""

    status: Status
    v: np.generic
    w: np.generic
    x: np.generic  # the estimate after the step's updates, before the prediction
    y: np.generic
    theta: np.generic
    done: bool
    decision_ids: list[int] = field(default_factory=list)
    accepted: list[bool] = field(default_factory=list)
    # per screened observation: 0 (used), or the status it was refused alone with
    obs_status: list[int] = field(default_factory=list)
    # per decision: the identity forgotten for the new landmark (a replacement), or -1
    evicted: list[int] = field(default_factory=list)

    @property
    def n_refused(self) -> int:
        return sum(1 for s in self.obs_status if s != Status.OK)


class FirmwareModel:
    """The firmware's state and functions, in the spec's scalar type."""

    def __init__(self, spec: FirmwareSpec, decide=None):
        self.spec = spec
        self.num = spec.numerics
        self.T = self.num.T
        self.k = spec.constants()
        self.decide = decide  # None: the built-in selector; else f(landmark, features) -> bool
        self._subgoals = spec.subgoals()
        size = spec.state_dim
        rows, cols = np.indices((size, size))
        high, low = np.maximum(rows, cols), np.minimum(rows, cols)
        self._packed = high * (high + 1) // 2 + low  # (i, j) -> packed index
        self._index_of = {sensor: index for sensor, index in spec.id_table()}
        self._accept = _DecisionTables(spec, spec.features, spec.network())
        self._replace = None
        if spec.replaces:
            self._replace = _DecisionTables(spec, spec.replacement.features, spec.replace_network())
        self.init()

    # -- state -----------------------------------------------------------------------------

    def init(self) -> None:
        s, k = self.spec, self.k
        self.mean = np.zeros(s.state_dim, dtype=self.T)
        self.cov = np.zeros(s.packed_size, dtype=self.T)
        self.mean[:3] = (k["INITIAL_X"], k["INITIAL_Y"], k["INITIAL_THETA"])
        self.cov[[0, 2]] = k["INITIAL_POSITION_VAR"]
        self.cov[5] = k["INITIAL_HEADING_VAR"]
        self.n_landmarks = 0
        self.slot_id = np.full(s.capacity, -1, dtype=np.int32)
        self.status = np.full(s.n_ids, LANDMARK_UNSEEN, dtype=s.slot_dtype)
        self.v = self.T(0)
        self.w = self.T(0)
        self.travelled = self.T(0)
        self.leg = 0
        self.done = False
        self.n_gated = 0
        if s.has_builtin_rng:
            self.rng = s.heuristic.seed

    def init_at(self, x, y, theta) -> Status:
        """lmsel_init_at: the start pose given, the configured initial uncertainty; a bad
        one is refused before the reset, so the state it had is kept."""
        T, num = self.T, self.num
        x, y, theta = T(x), T(y), T(theta)
        finite = all(v - v == num.zero for v in (x, y, theta))
        if not (finite and num.abs(theta) <= num.pi):
            return Status.ERR_OBSERVATION
        self.init()
        self.mean[:3] = (x, y, theta)
        return Status.OK

    def landmark_index(self, sensor_id) -> int:
        """lmsel_landmark_index: the landmark index of a sensor identity (the export's
        --id-map; without one, 0..N-1 are their own indices), or -1 for an unknown one."""
        if self.spec.id_map is None:
            return int(sensor_id) if 0 <= sensor_id < self.spec.n_ids else -1
        return self._index_of.get(int(sensor_id), -1)

    def pose(self) -> np.ndarray:
        """lmsel_pose: (x, y, theta) of the estimate."""
        return self.mean[:3].copy()

    def pose_covariance(self) -> np.ndarray:
        """lmsel_pose_covariance: the 3 x 3 pose block of the covariance, both triangles."""
        return self.full([0, 1, 2], [0, 1, 2])

    def landmarks(self) -> tuple[list[int], np.ndarray]:
        """lmsel_landmarks: the integrated landmarks' identities and (x, y), by slot."""
        m = self.n_landmarks
        return [int(i) for i in self.slot_id[:m]], self.mean[3 : 3 + 2 * m].reshape(m, 2).copy()

    def mean_xy(self):
        return self.mean[0], self.mean[1]

    @property
    def dim(self) -> int:
        return 3 + 2 * self.n_landmarks

    def full(self, rows, cols) -> np.ndarray:
        """The covariance block P[rows][cols] as a dense copy."""
        return self.cov[self._packed[np.ix_(rows, cols)]]

    def snapshot(self) -> dict[str, bytes]:
        """The bytes that verification compares, per field."""
        return {
            "mean": self.mean.tobytes(),
            "cov": self.cov.tobytes(),
            "n_landmarks": np.int32(self.n_landmarks).tobytes(),
            "slot_id": self.slot_id.tobytes(),
            "status": self.status.tobytes(),
            "v": self.v.tobytes(),
            "w": self.w.tobytes(),
            "travelled": self.travelled.tobytes(),
            "leg": np.int32(self.leg).tobytes(),
            "n_gated": np.uint32(self.n_gated).tobytes(),
            **({"rng": np.uint64(self.rng).tobytes()} if self.spec.has_builtin_rng else {}),
        }

    def seed(self, seed: int) -> Status:
        """lmsel_seed: restart the built-in random selector's generator from ``seed``."""
        self.rng = int(seed) & ((1 << 64) - 1)
        return Status.OK

    # -- linear algebra (C: cholesky; the C writes the two triangular solves inline) ------

    def cholesky(self, a: np.ndarray) -> np.ndarray | None:
        """Lower factor of the d x d matrix a, or None when a is not positive definite."""
        d = a.shape[0]
        lower = np.zeros((d, d), dtype=self.T)
        for j in range(d):
            s = a[j, j]
            for k in range(j):
                s = s - lower[j, k] * lower[j, k]
            if not s > self.num.zero:
                return None
            lower[j, j] = np.sqrt(s)
            col = a[j + 1 :, j].copy()
            for k in range(j):
                col = col - lower[j + 1 :, k] * lower[j, k]
            lower[j + 1 :, j] = col / lower[j, j]
        return lower

    @staticmethod
    def solve_lower(lower: np.ndarray, b: np.ndarray) -> np.ndarray:
        """x with L x = b, for every column of b (rows of b index the unknowns)."""
        x = np.empty_like(b)
        for i in range(lower.shape[0]):
            t = b[i].copy()
            for k in range(i):
                t = t - lower[i, k] * x[k]
            x[i] = t / lower[i, i]
        return x

    @staticmethod
    def solve_lower_t(lower: np.ndarray, b: np.ndarray) -> np.ndarray:
        """x with L^T x = b, for every column of b."""
        d = lower.shape[0]
        x = np.empty_like(b)
        for i in range(d - 1, -1, -1):
            t = b[i].copy()
            for k in range(i + 1, d):
                t = t - lower[k, i] * x[k]
            x[i] = t / lower[i, i]
        return x

    # -- the unscented transform -----------------------------------------------------------

    def sigma_points(self, centre: np.ndarray, lower: np.ndarray) -> np.ndarray:
        """(2d+1, d): centre, centre + sqrt(c) L_i, centre - sqrt(c) L_i."""
        d = centre.shape[0]
        offsets = self.k["ROOT_C"] * lower.T  # row i: sqrt(c) times column i of L
        points = np.empty((2 * d + 1, d), dtype=self.T)
        points[0] = centre
        points[1 : d + 1] = centre + offsets
        points[d + 1 :] = centre - offsets
        return points

    def weight0(self, d: int, covariance: bool):
        """The centre point's weight for a d-dimensional sub-state: W_c0 or W_m0."""
        return self.k[f"WC0_{d}" if covariance else f"WM0_{d}"]

    def weighted_mean(self, values: np.ndarray, d: int) -> np.ndarray:
        """W_m0 f_0 + W_i (((f_1 + f_2) + f_3) ... + f_2d), for every column of values."""
        acc = values[1].copy()
        for i in range(2, 2 * d + 1):
            acc = acc + values[i]
        return self.weight0(d, False) * values[0] + self.k["W_I"] * acc

    def weighted_cov(self, dev: np.ndarray, d: int) -> np.ndarray:
        """Sum_i Wc_i dev_i dev_i^T as a dense (columns x columns) matrix."""
        acc = dev[1][:, None] * dev[1][None, :]
        for i in range(2, 2 * d + 1):
            acc = acc + dev[i][:, None] * dev[i][None, :]
        centre = dev[0][:, None] * dev[0][None, :]
        return self.weight0(d, True) * centre + self.k["W_I"] * acc

    def pose_lower(self, std_3, std_4) -> np.ndarray | None:
        """The 5 x 5 lower factor of [pose, two independent noises]: chol(P_pp), and the two
        noises' standard deviations on the diagonal; None if P_pp is not positive definite."""
        lower3 = self.cholesky(self.full([0, 1, 2], [0, 1, 2]))
        if lower3 is None:
            return None
        lower = np.zeros((5, 5), dtype=self.T)
        lower[:3, :3] = lower3
        lower[3, 3], lower[4, 4] = std_3, std_4
        return lower

    def _write_block(self, rows, cols, block: np.ndarray) -> None:
        """Write block[i][j] to P[rows[i]][cols[j]] for the lower-triangle positions."""
        r, c = np.meshgrid(rows, cols, indexing="ij")
        keep = r >= c
        self.cov[self._packed[r[keep], c[keep]]] = block[keep]

    # -- predict ---------------------------------------------------------------------------

    def predict(self, v, w, dt) -> Status:
        """lmsel_predict. An overflow is one of its checked outcomes (ERR_OVERFLOW), so numpy
        is not to warn of it."""
        with np.errstate(over="ignore", invalid="ignore"):
            return self._predict(v, w, dt)

    def _predict(self, v, w, dt) -> Status:
        num, k, T = self.num, self.k, self.T
        v, w, dt = T(v), T(w), T(dt)
        if not (dt - dt == num.zero and dt > num.zero):
            return Status.ERR_DT
        if not (v - v == num.zero and w - w == num.zero):
            return Status.ERR_CONTROL
        n = self.dim
        scale = np.sqrt(k["NOISE_PERIOD"] / dt)  # a density: exactly 1 at dt = NOISE_PERIOD
        if not scale - scale == num.zero:
            return Status.ERR_DT  # a dt so small (subnormal) that period / dt overflows
        std_v = (k["SPEED_NOISE"] * num.abs(v)) * scale
        std_w = (k["TURN_NOISE_PER_METRE"] * num.abs(v) + k["TURN_NOISE"] * num.abs(w)) * scale
        lower = self.pose_lower(std_v, std_w)
        if lower is None:
            return Status.ERR_DIVERGED
        lower3 = lower[:3, :3]
        centre = np.zeros(5, dtype=T)
        centre[:3] = self.mean[:3]
        p = self.sigma_points(centre, lower)
        speed = v + p[:, 3]
        turn = (w + p[:, 4]) * dt
        mid = p[:, 2] + num.half * turn
        step = speed * dt
        sin, cos = num.sincos(mid)
        moved = np.empty((11, 3), dtype=T)
        moved[:, 0] = p[:, 0] + step * cos
        moved[:, 1] = p[:, 1] + step * sin
        moved[:, 2] = p[:, 2] + turn
        new_pose = self.weighted_mean(moved, 5)
        dev = moved - new_pose
        cross = np.zeros((3, n - 3), dtype=T)
        if n > 3:
            paired = dev[1:4] - dev[6:9]  # (pair i, component r)
            basis = self.solve_lower(lower3, self.full([0, 1, 2], list(range(3, n))))
            acc = np.zeros((3, n - 3), dtype=T)
            for i in range(3):
                acc = acc + paired[i][:, None] * basis[i][None, :]
            cross = acc * k["INV_TWO_ROOT_C"]
        pose_cov = self.weighted_cov(dev, 5)
        walk = k["LANDMARK_VAR_RATE"] * dt if self.spec.has_landmark_noise else num.zero
        # computed whole before anything is written: a NaN or Inf anywhere is refused
        if not all(np.all(a - a == num.zero) for a in (new_pose, cross, pose_cov, walk)):
            return Status.ERR_OVERFLOW
        if n > 3:  # P[3 + j][r] lives in the lower triangle
            self._write_block(list(range(3, n)), [0, 1, 2], cross.T)
        self._write_block([0, 1, 2], [0, 1, 2], pose_cov)
        if self.spec.has_landmark_noise:  # every landmark's x and y variance, in index order
            diagonal = self._packed[np.arange(3, n), np.arange(3, n)]
            self.cov[diagonal] = self.cov[diagonal] + walk
        self.mean[0], self.mean[1] = new_pose[0], new_pose[1]
        self.mean[2] = num.wrap(new_pose[2])
        return Status.OK

    # -- update ----------------------------------------------------------------------------

    def update_batch(self, slots: list[int], z: np.ndarray) -> Status:
        """One batch through the innovation gate (when configured), then the joint update;
        z interleaves (range, bearing), one pair per slot.

        Observations failing r^T S_jj^-1 r <= threshold are counted in ``n_gated`` and
        dropped before anything is written, and the rest is fused without a second test."""
        if not self.spec.has_gate:
            return self.update_batch_once(slots, z)
        refused: list[bool] = []
        status = self.update_batch_once(slots, z, refused)
        if status != Status.OK or not any(refused):
            return status
        self.n_gated += sum(refused)
        keep = [j for j in range(len(slots)) if not refused[j]]
        if not keep:
            return Status.OK
        kept_z = np.array([z[2 * j + e] for j in keep for e in (0, 1)], dtype=self.T)
        return self.update_batch_once([slots[j] for j in keep], kept_z)

    def update_batch_once(
        self, slots: list[int], z: np.ndarray, refused: list[bool] | None = None
    ) -> Status:
        """One joint update of the landmarks in ``slots``.

        With ``refused`` given (the gate on), each observation's chi-square test is appended
        to it, and if any fails the function returns before writing any state; the caller
        then fuses the rest without a second test."""
        num, k, T = self.num, self.k, self.T
        count = len(slots)
        d = 3 + 2 * count
        n = self.dim
        if not all(0 <= slot < self.n_landmarks for slot in slots):
            return Status.ERR_NOT_INTEGRATED  # defence in depth: unreachable through the API
        sub = [0, 1, 2]
        for slot in slots:
            sub += [3 + 2 * slot, 4 + 2 * slot]
        lower = self.cholesky(self.full(sub, sub))
        if lower is None:
            return Status.ERR_DIVERGED
        p = self.sigma_points(self.mean[sub], lower)
        predicted = np.empty((2 * d + 1, 2 * count), dtype=T)
        for j in range(count):
            dx = p[:, 3 + 2 * j] - p[:, 0]
            dy = p[:, 4 + 2 * j] - p[:, 1]
            predicted[:, 2 * j] = np.sqrt(dx * dx + dy * dy)
            predicted[:, 2 * j + 1] = num.atan2(dy, dx) - p[:, 2]
        # intrinsic mean: deviations from the centre point, wrapped in the bearing columns
        centre = predicted[0].copy()
        dev = predicted - centre
        dev[:, 1::2] = num.wrap_near(dev[:, 1::2])
        shift = self.weighted_mean(dev, d)
        dev = dev - shift
        z_mean = centre + shift
        z_mean[1::2] = num.wrap_near(z_mean[1::2])
        innovation = self.weighted_cov(dev, d)
        for j in range(count):
            innovation[2 * j, 2 * j] = innovation[2 * j, 2 * j] + k["RANGE_VAR"]
            innovation[2 * j + 1, 2 * j + 1] = innovation[2 * j + 1, 2 * j + 1] + k["BEARING_VAR"]
        residual = z - z_mean
        residual[1::2] = num.wrap_near(residual[1::2])
        if refused is not None:
            threshold = k["GATE_THRESHOLD"]
            for j in range(count):
                _, _, q, det = _mahalanobis_parts(innovation, residual, j)
                refused.append(bool(q > threshold * det))
            if any(refused):
                return Status.OK
        if self.spec.has_robust:
            self.inflate_outliers(innovation, residual, count)
        s_lower = self.cholesky(innovation)
        if s_lower is None:
            return Status.ERR_DIVERGED
        paired = dev[1 : d + 1] - dev[d + 1 :]  # (d, 2 count)
        gain_basis = self.solve_lower_t(lower, paired)
        p_xs = self.full(list(range(n)), sub)  # (n, d)
        acc = np.zeros((n, 2 * count), dtype=T)
        for i in range(d):
            acc = acc + p_xs[:, i][:, None] * gain_basis[i][None, :]
        cross = acc * k["INV_TWO_ROOT_C"]
        gain = self.solve_lower(s_lower, cross.T).T  # (n, 2 count): cross S_L^-T
        whitened = self.solve_lower(s_lower, residual)
        acc = np.zeros(n, dtype=T)
        for a in range(2 * count):
            acc = acc + gain[:, a] * whitened[a]
        self.mean[:n] = self.mean[:n] + acc
        self.mean[2] = num.wrap(self.mean[2])
        acc = np.zeros((n, n), dtype=T)
        for a in range(2 * count):
            acc = acc + gain[:, a][:, None] * gain[:, a][None, :]
        full = self.full(list(range(n)), list(range(n)))
        self._write_block(list(range(n)), list(range(n)), full - acc)
        return Status.OK

    def inflate_outliers(self, innovation: np.ndarray, residual: np.ndarray, count: int) -> None:
        """The robust update (Huber), in place: observation j whose r^T S_jj^-1 r exceeds the
        threshold k^2 has its noise variances scaled by sqrt(r^T S_jj^-1 r / k^2)."""
        k, T = self.k, self.T
        one = T(1)
        for j in range(count):
            a, c, q, det = _mahalanobis_parts(innovation, residual, j)
            ratio = q / (det * k["ROBUST_THRESHOLD"])
            if ratio > one:
                extra = np.sqrt(ratio) - one
                innovation[2 * j, 2 * j] = a + extra * k["RANGE_VAR"]
                innovation[2 * j + 1, 2 * j + 1] = c + extra * k["BEARING_VAR"]

    # -- landmark initialisation -----------------------------------------------------------

    def add_landmark(self, landmark: int, rng, bearing) -> Status:
        num, k, T = self.num, self.k, self.T
        if not 0 <= landmark < self.spec.n_ids:
            return Status.ERR_ID
        if self.n_landmarks >= self.spec.capacity:
            return Status.ERR_FULL
        if self.status[landmark] >= 0:
            return Status.ERR_ALREADY_INTEGRATED
        rng, bearing = T(rng), T(bearing)
        if not self.observation_ok(rng, bearing):
            return Status.ERR_OBSERVATION
        if self.spec.has_init_noise_scale:
            lower = self.pose_lower(k["INIT_RANGE_STD"], k["INIT_BEARING_STD"])
        else:
            lower = self.pose_lower(k["RANGE_STD"], k["BEARING_STD"])
        if lower is None:
            return Status.ERR_DIVERGED
        lower3 = lower[:3, :3]
        n = self.dim
        centre = np.zeros(5, dtype=T)
        centre[:3] = self.mean[:3]
        p = self.sigma_points(centre, lower)
        reach = rng + p[:, 3]
        direction = (p[:, 2] + bearing) + p[:, 4]
        sin, cos = num.sincos(direction)
        placed = np.empty((11, 2), dtype=T)
        placed[:, 0] = p[:, 0] + reach * cos
        placed[:, 1] = p[:, 1] + reach * sin
        position = self.weighted_mean(placed, 5)
        dev = placed - position
        paired = dev[1:4] - dev[6:9]  # (3, 2)
        basis = self.solve_lower_t(lower3, paired) * k["INV_TWO_ROOT_C"]
        p_x_pose = self.full(list(range(n)), [0, 1, 2])  # (n, 3)
        acc = np.zeros((n, 2), dtype=T)
        for i in range(3):
            acc = acc + p_x_pose[:, i][:, None] * basis[i][None, :]
        self.mean[n : n + 2] = position
        self._write_block([n, n + 1], list(range(n)), acc.T)
        self._write_block([n, n + 1], [n, n + 1], self.weighted_cov(dev, 5))
        slot = self.n_landmarks
        self.slot_id[slot] = landmark
        self.status[landmark] = slot
        self.n_landmarks += 1
        return Status.OK

    # -- landmark removal ------------------------------------------------------------------

    def forget(self, landmark: int) -> Status:
        """lmsel_forget: marginalise an integrated landmark out (delete its two rows and
        columns of mean and covariance; the later slots move down one, in integration order),
        zero the vacated last rows and free the identity: seen again, it is a new first
        sighting (LANDMARK_UNSEEN). An identity outside [0, N) is ERR_ID, one without a slot
        ERR_NOT_INTEGRATED, and the state is then unchanged.

        Pure data movement, so the bits are the C's by construction; the C copies the packed
        triangle forwards in place (every source lies after its destination), which is what
        the one gather below computes."""
        if not 0 <= landmark < self.spec.n_ids:
            return Status.ERR_ID
        slot = int(self.status[landmark])
        if not 0 <= slot < self.n_landmarks:  # the C's second test guards a zeroed state
            return Status.ERR_NOT_INTEGRATED
        n, m = self.dim, self.n_landmarks
        first = 3 + 2 * slot
        self.mean[first : n - 2] = self.mean[first + 2 : n].copy()
        rows, cols = np.tril_indices(n - 2)
        moved = rows >= first
        source_rows = rows[moved] + 2
        source_cols = np.where(cols[moved] >= first, cols[moved] + 2, cols[moved])
        self.cov[self._packed[rows[moved], cols[moved]]] = self.cov[
            self._packed[source_rows, source_cols]
        ]
        self.mean[n - 2 : n] = 0
        self.cov[(n - 2) * (n - 1) // 2 : n * (n + 1) // 2] = 0
        for later in range(slot, m - 1):
            self.slot_id[later] = self.slot_id[later + 1]
            self.status[self.slot_id[later]] = later
        self.slot_id[m - 1] = -1
        self.status[landmark] = LANDMARK_UNSEEN
        self.n_landmarks = m - 1
        return Status.OK

    # -- decisions -------------------------------------------------------------------------

    def features(self, rng, bearing, goal=None) -> np.ndarray | None:
        """The normalised feature vector of a first sighting, or None if it came out NaN;
        d_est towards ``goal`` (default: the current subgoal). Each feature's raw value comes
        from its function in ``lmsel.exact.features``, in the set's order."""
        return self._features(self._accept, rng, bearing, goal)

    def replace_features(self, rng, bearing, goal=None) -> np.ndarray | None:
        """The replacement decision's normalised features (C: replace_features_towards)."""
        return self._features(self._replace, rng, bearing, goal)

    def _features(self, tables, rng, bearing, goal) -> np.ndarray | None:
        num = self.num
        sighting = ExactSighting(
            self.mean[0], self.mean[1], self.mean[2],
            self._subgoals[self.leg] if goal is None else goal, rng, bearing,
        )  # fmt: skip
        values = []
        for implementation, low, high in zip(tables.functions, tables.low, tables.high,
                                             strict=True):  # fmt: skip
            sighting.low, sighting.high = low, high
            values.append(implementation(self, sighting))
        u = (np.array(values, dtype=self.T) - tables.low) / tables.span
        u = num.select(u < num.zero, num.zero, u)
        u = num.select(u > num.one, num.one, u)
        if np.any(u != u):
            return None
        return u

    def farthest_behind(self, x, y, goal) -> tuple[int, np.generic]:
        """The replacement's candidate (proposer "behind"): the slot whose landmark estimate
        lies farthest behind (x, y) along the direction to ``goal``, the first on a tie, and
        that distance, -((l - p) . u) with u = (goal - p) / |goal - p|; (0, 0) when p is the
        goal (no direction), as the numpy engine's distance_behind."""
        dx = goal[0] - x
        dy = goal[1] - y
        norm = np.sqrt(dx * dx + dy * dy)
        if norm == self.num.zero:
            return 0, self.T(0)
        ux = dx / norm
        uy = dy / norm
        best_slot, best = 0, self.T(0)
        for slot in range(self.n_landmarks):
            ex = self.mean[3 + 2 * slot] - x
            ey = self.mean[4 + 2 * slot] - y
            behind = -(ex * ux + ey * uy)
            if slot == 0 or behind > best:
                best_slot, best = slot, behind
        return best_slot, best

    def pose_entropy(self):
        """H = 3/2 ln(2 pi e) + 1/2 ln det P_pp, the determinant by cofactors of row 0."""
        num = self.num
        a = self.full([0, 1, 2], [0, 1, 2])
        minor0 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
        minor1 = a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0]
        minor2 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
        det = (a[0, 0] * minor0 - a[0, 1] * minor1) + a[0, 2] * minor2
        return self.k["HALF_LOG_2PI_E_CUBED"] + num.half * num.log(det)

    def select(self, u: np.ndarray) -> bool:
        """The built-in d-3-1 network: sigmoid(w2 . sigmoid(W1 u + b1) + b2) >= 1/2."""
        return self._network(self._accept, u)

    def select_replacement(self, u: np.ndarray) -> bool:
        """The replacement network (C: select_replacement): evict the candidate iff >= 1/2."""
        return self._network(self._replace, u)

    def _network(self, tables, u: np.ndarray) -> bool:
        num, T = self.num, self.T
        hidden = np.empty(3, dtype=T)
        for j in range(3):
            acc = T(0)
            for i in range(u.shape[0]):
                acc = acc + tables.w1[j, i] * u[i]
            hidden[j] = num.sigmoid(acc + tables.b1[j])
        acc = T(0)
        for j in range(3):
            acc = acc + tables.w2[j] * hidden[j]
        return bool(num.sigmoid(acc + tables.b2) >= num.half)

    def builtin_decide(self, landmark: int, u: np.ndarray) -> bool:
        """What decides without a decide function (C: builtin_decide): the network, or the
        export's heuristic (LMSEL_SELECTOR) on the state's own generator."""
        kind = self.spec.selector_kind
        if kind == SelectorKind.NETWORK:
            return self.select(u)
        k = self.k
        return heuristic_accept(
            kind, k["SELECTOR_SPACING"], k["SELECTOR_PROBABILITY"], self, None, self, landmark
        )

    # -- controller ------------------------------------------------------------------------

    @staticmethod
    def min2(a, b):
        return b if b < a else a

    @staticmethod
    def max2(a, b):
        return b if b > a else a

    def clip(self, value, bound):
        return self.max2(-bound, self.min2(bound, value))

    def control(self, x, y, theta, goal):
        num, k = self.num, self.k
        dx, dy = goal[0] - x, goal[1] - y
        distance = np.sqrt(dx * dx + dy * dy)
        heading_error = num.wrap(num.atan2(dy, dx) - theta)
        braking = np.sqrt(
            k["TWO_MAX_ACCEL"] * self.max2(distance - k["HALF_GOAL_TOLERANCE"], num.zero)
        )
        v_des = self.min2(k["MAX_SPEED"], braking) * self.max2(num.zero, num.cos(heading_error))
        w_des = self.clip(k["HEADING_GAIN"] * heading_error, k["MAX_TURN_RATE"])
        dt = k["DT"]
        a_v = self.clip((v_des - self.v) / dt, k["MAX_ACCEL"])
        a_w = self.clip((w_des - self.w) / dt, k["MAX_TURN_ACCEL"])
        v_next = self.min2(k["MAX_SPEED"], self.max2(num.zero, self.v + a_v * dt))
        w_next = self.clip(self.w + a_w * dt, k["MAX_TURN_RATE"])
        return self.T(v_next), self.T(w_next)

    # -- one step --------------------------------------------------------------------------

    def observation_ok(self, rng, bearing) -> bool:
        """Range and bearing finite, and inside [0, max range] x [-pi, pi]."""
        num, k = self.num, self.k
        with np.errstate(invalid="ignore"):  # Inf - Inf is the NaN this test looks for
            finite = rng - rng == num.zero and bearing - bearing == num.zero
        return bool(finite and num.zero <= rng <= k["MAX_RANGE"] and -num.pi <= bearing <= num.pi)

    def check_observations(self, ids, ranges, bearings) -> Status:
        if len(ids) > self.spec.n_ids:
            return Status.ERR_COUNT
        previous = -1
        for landmark, rng, bearing in zip(ids, ranges, bearings, strict=True):
            if not 0 <= landmark < self.spec.n_ids:
                return Status.ERR_ID
            if landmark <= previous:
                return Status.ERR_ORDER
            previous = landmark
            if not self.observation_ok(rng, bearing):
                return Status.ERR_OBSERVATION
        return Status.OK

    def screen_observations(self, ids, ranges, bearings, out: StepOutput) -> Status:
        """Each observation checked alone (C: screen_observations): a bad identity, one not
        above the last accepted identity, or a bad range or bearing is refused in
        ``out.obs_status``; only too many observations fail the call."""
        if len(ids) > self.spec.n_ids:
            return Status.ERR_COUNT
        previous = -1
        for landmark, rng, bearing in zip(ids, ranges, bearings, strict=True):
            if not 0 <= landmark < self.spec.n_ids:
                status = Status.ERR_ID
            elif landmark <= previous:
                status = Status.ERR_ORDER
            elif not self.observation_ok(rng, bearing):
                status = Status.ERR_OBSERVATION
            else:
                status = Status.OK
                previous = landmark
            out.obs_status.append(int(status))
        return Status.OK

    def _screened(self, ids, ranges, bearings, out: StepOutput) -> tuple[list, list, list]:
        """The observations screening kept, in their order (the C skips the others)."""
        keep = [i for i, s in enumerate(out.obs_status) if s == Status.OK]
        return [ids[i] for i in keep], [ranges[i] for i in keep], [bearings[i] for i in keep]

    def update(self, ids, ranges, bearings) -> Status:
        """lmsel_update: fuse observations of integrated landmarks, ``update_batch`` at a time
        in the order given, with no selection. Identities without a slot are an error, found
        before anything is fused (a step skips them itself)."""
        T = self.T
        ids = [int(i) for i in ids]
        ranges = [T(r) for r in ranges]
        bearings = [T(b) for b in bearings]
        status = self.check_observations(ids, ranges, bearings)
        if status != Status.OK:
            return status
        if any(self.status[landmark] < 0 for landmark in ids):
            return Status.ERR_NOT_INTEGRATED
        batch = self.spec.update_batch
        for start in range(0, len(ids), batch):
            chunk = range(start, min(start + batch, len(ids)))
            slots = [int(self.status[ids[i]]) for i in chunk]
            z = np.array([v for i in chunk for v in (ranges[i], bearings[i])], dtype=T)
            status = self.update_batch(slots, z)
            if status != Status.OK:
                return status
        return Status.OK

    def finish(self, out: StepOutput, status: Status) -> StepOutput:
        """The output as a call leaves it: its status, and the command and done flag."""
        out.status = status
        out.v, out.w, out.done = self.v, self.w, self.done
        return out

    def _observe(self, ids, ranges, bearings, goal, allow_selection: bool, out) -> Status:
        """Fuse, then decide on first sightings (C: observe); inputs already checked."""
        T = self.T
        slots, z = [], []
        batch = self.spec.update_batch
        for landmark, rng, bearing in zip(ids, ranges, bearings, strict=True):
            if self.status[landmark] >= 0:
                slots.append(int(self.status[landmark]))
                z += [rng, bearing]
                if len(slots) == batch:
                    status = self.update_batch(slots, np.array(z, dtype=T))
                    if status != Status.OK:
                        return status
                    slots, z = [], []
        if slots:
            status = self.update_batch(slots, np.array(z, dtype=T))
            if status != Status.OK:
                return status
        fresh = [i for i, landmark in enumerate(ids) if self.status[landmark] == LANDMARK_UNSEEN]
        for i in fresh:
            self.status[ids[i]] = LANDMARK_REJECTED
        if not allow_selection:
            return Status.OK
        # an external decide is accept-only; the built-in selector of a replacing firmware
        # is the whole replacing policy
        replacing = self.spec.replaces and self.decide is None
        for i in fresh:
            if self.n_landmarks >= self.spec.capacity:
                if not replacing:
                    break
                status = self.replace_decision(ids[i], ranges[i], bearings[i], goal, out)
            else:
                status = self.accept_decision(ids[i], ranges[i], bearings[i], goal, out)
            if status != Status.OK:
                return status
        return Status.OK

    def accept_decision(self, landmark, rng, bearing, goal, out: StepOutput) -> Status:
        """A first sighting with a free slot: the selector accepts or rejects it."""
        u = self.features(rng, bearing, goal)
        if u is None:
            return Status.ERR_FEATURES
        accept = self.decide(landmark, u) if self.decide else self.builtin_decide(landmark, u)
        out.decision_ids.append(landmark)
        out.accepted.append(bool(accept))
        out.evicted.append(-1)
        if accept:
            return self.add_landmark(landmark, rng, bearing)
        return Status.OK

    def replace_decision(self, landmark, rng, bearing, goal, out: StepOutput) -> Status:
        """A first sighting in a full filter (C: replace_decision): the replacement network
        decides whether the candidate (farthest_behind) is forgotten for the new landmark."""
        u = self.replace_features(rng, bearing, goal)
        if u is None:
            return Status.ERR_FEATURES
        goal = self._subgoals[self.leg] if goal is None else goal
        slot, _ = self.farthest_behind(self.mean[0], self.mean[1], goal)
        evict = self.select_replacement(u)
        candidate = int(self.slot_id[slot])
        out.decision_ids.append(landmark)
        out.accepted.append(evict)
        out.evicted.append(candidate if evict else -1)
        if not evict:
            return Status.OK
        status = self.forget(candidate)
        if status != Status.OK:
            return status
        return self.add_landmark(landmark, rng, bearing)

    def observe(self, ids, ranges, bearings, goal, allow_selection: bool) -> StepOutput:
        """lmsel_observe: the step without the controller (a robot driven otherwise)."""
        T = self.T
        ids = [int(i) for i in ids]
        ranges = [T(r) for r in ranges]
        bearings = [T(b) for b in bearings]
        goal = (T(goal[0]), T(goal[1]))
        out = StepOutput(Status.OK, self.v, self.w, *self.mean[:3], done=self.done)
        with np.errstate(invalid="ignore"):  # Inf - Inf is the NaN this test looks for
            finite_goal = all(g - g == self.num.zero for g in goal)
        if not finite_goal:
            status = Status.ERR_GOAL  # refused before anything changes
        else:
            status = self.screen_observations(ids, ranges, bearings, out)
        if status == Status.OK:
            kept = self._screened(ids, ranges, bearings, out)
            status = self._observe(*kept, goal, bool(allow_selection), out)
        out.x, out.y, out.theta = self.mean[0], self.mean[1], self.mean[2]
        return self.finish(out, status)

    def step(self, ids, ranges, bearings) -> StepOutput:
        """lmsel_step (the built-in network) or lmsel_step_external (``decide``): fuse,
        decide, steer and predict; the world then applies (v, w)."""
        T = self.T
        ids = [int(i) for i in ids]
        ranges = [T(r) for r in ranges]
        bearings = [T(b) for b in bearings]
        out = StepOutput(Status.OK, self.v, self.w, *self.mean[:3], done=self.done)
        if self.done:
            return self.finish(out, Status.ERR_FINISHED)
        status = self.screen_observations(ids, ranges, bearings, out)
        if status != Status.OK:
            return self.finish(out, status)
        kept = self._screened(ids, ranges, bearings, out)
        status = self._observe(*kept, None, self.leg < self.spec.task.selection_legs, out)
        if status != Status.OK:
            return self.finish(out, status)
        x, y, theta = self.mean[0], self.mean[1], self.mean[2]
        out.x, out.y, out.theta = x, y, theta
        goal = self._subgoals[self.leg]
        dx, dy = goal[0] - x, goal[1] - y
        if np.sqrt(dx * dx + dy * dy) < self.k["GOAL_TOLERANCE"]:
            self.leg += 1
            if self.leg == len(self._subgoals):
                self.done = True
                return self.finish(out, Status.OK)
            goal = self._subgoals[self.leg]
        v, w = self.control(x, y, theta, goal)
        self.v, self.w = v, w
        status = self.predict(v, w, self.k["DT"])
        if status != Status.OK:
            return self.finish(out, status)
        self.travelled = self.travelled + v * self.k["DT"]
        return self.finish(out, Status.OK)


@dataclass
class _DecisionTables:
    """What one built-in decision reads, in the scalar type: its features' functions
    (``lmsel.exact.features``) and bounds, and its d-3-1 network (None: external)."""

    functions: list
    low: np.ndarray
    span: np.ndarray
    high: list
    w1: np.ndarray | None
    b1: np.ndarray | None
    w2: np.ndarray | None
    b2: np.generic | None

    def __init__(self, spec: FirmwareSpec, features, network: dict | None):
        T = spec.numerics.T
        self.functions = [getattr(exact_features, f.exact) for f in features.features]
        self.low = np.array(spec.feature_low(features), dtype=T)
        self.span = np.array(spec.feature_span(features), dtype=T)
        self.high = spec.feature_high(features)
        self.w1 = self.b1 = self.w2 = self.b2 = None
        if network is not None:
            self.w1 = np.array(network["w1"], dtype=T)
            self.b1 = np.array(network["b1"], dtype=T)
            self.w2 = np.array(network["w2"], dtype=T)
            self.b2 = network["b2"]


def _mahalanobis_parts(innovation: np.ndarray, residual: np.ndarray, j: int):
    """Observation j's 2x2 innovation block [[a, b], [b, c]], and r^T adj(S_jj) r = q and
    det(S_jj) = a c - b^2, so that r^T S_jj^-1 r = q / det with no division before the gate
    and the robust update compare it (the C's operations, in its order)."""
    a = innovation[2 * j, 2 * j]
    b = innovation[2 * j + 1, 2 * j]
    c = innovation[2 * j + 1, 2 * j + 1]
    r0, r1 = residual[2 * j], residual[2 * j + 1]
    q = ((c * r0) * r0 - ((b + b) * r0) * r1) + (a * r1) * r1
    return a, c, q, a * c - b * b
