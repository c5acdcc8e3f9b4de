"""The O(n^2) filter against filterpy's full-state UKF.

With the dimension-independent spread c (lmsel.slam.unscented), drawing sigma points over the
sub-state that a function reads and carrying the rest through cross-covariances is the
full-state UKF exactly, provided the full state is ordered with that sub-state first. So the
comparison permutes filterpy's state that way and expects agreement to rounding:
rtol 1e-9, atol 1e-12 (observed differences are ~1e-14).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter, unscented_transform

from lmsel.angles import wrap
from lmsel.config import Config
from lmsel.slam import UkfSlam, models

RTOL, ATOL = 1e-9, 1e-12


def circular_mean_fn(angle_columns):
    """filterpy mean function: intrinsic circular mean on the given columns (as lmsel does)."""

    def mean_fn(sigmas, wm):
        values = np.array(sigmas, dtype=float)
        centre = values[0, angle_columns].copy()
        values[:, angle_columns] = centre + wrap(values[:, angle_columns] - centre)
        mean = wm @ values
        mean[angle_columns] = wrap(mean[angle_columns])
        return mean

    return mean_fn


def residual_fn(angle_columns):
    def residual(a, b):
        out = np.asarray(a, dtype=float) - b
        out[..., angle_columns] = wrap(out[..., angle_columns])
        return out

    return residual


def busy_filter(n_landmarks: int, seed: int, batch: int = 2) -> UkfSlam:
    """A filter with correlated landmarks, built by a few predicts, inits and updates."""
    rng = np.random.default_rng(seed)
    config = Config().with_overrides(**{"filter.update_batch": batch})
    f = UkfSlam.from_config(config, capacity=n_landmarks + 2)
    for j in range(n_landmarks):
        f.predict(1.0, rng.uniform(-0.3, 0.3), 0.5)
        f.add_landmark(j, rng.uniform(2, 10), rng.uniform(-3, 3))
    for _ in range(3):
        f.predict(0.8, 0.2, 0.5)
        f.update(
            np.arange(n_landmarks), rng.uniform(2, 10, n_landmarks), rng.uniform(-3, 3, n_landmarks)
        )
    return f


def sub_index(f: UkfSlam, ids) -> list[int]:
    index = [0, 1, 2]
    for landmark in ids:
        slot = f.slot_of[landmark]
        index += [3 + 2 * slot, 4 + 2 * slot]
    return index


@pytest.mark.parametrize("observed", [[1], [2, 0], [0, 3]])
def test_update_equals_full_state_ukf(observed):
    f = busy_filter(4, seed=len(observed) * 7 + observed[0])
    n = f.dim
    head = sub_index(f, observed)
    order = head + [i for i in range(n) if i not in head]
    x, p = f.mean[:n][order].copy(), f.cov[:n, :n][np.ix_(order, order)].copy()

    k = len(observed)
    rng = np.random.default_rng(3)
    z = np.empty(2 * k)
    z[0::2] = rng.uniform(3, 8, k)
    z[1::2] = rng.uniform(-math.pi, math.pi, k)
    noise = f.noise
    r = np.diag(np.tile([noise.range_noise**2, noise.bearing_noise**2], k))

    points = MerweScaledSigmaPoints(n, alpha=1.0, beta=f.beta, kappa=f.spread - n)
    bearing_cols = list(range(1, 2 * k, 2))

    def hx(state):
        return models.range_bearing(state[None, :], k)[0]

    ukf = UnscentedKalmanFilter(
        dim_x=n,
        dim_z=2 * k,
        dt=1.0,
        hx=hx,
        fx=lambda s, dt: s,
        points=points,
        z_mean_fn=circular_mean_fn(bearing_cols),
        residual_z=residual_fn(bearing_cols),
        residual_x=residual_fn([2]),
    )
    ukf.x, ukf.P = x, p
    ukf.sigmas_f = points.sigma_points(x, p)
    ukf.update(z, R=r)

    f.update(np.array(observed), z[0::2], z[1::2])
    back = np.argsort(order)
    np.testing.assert_allclose(f.mean[:n], ukf.x[back], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(f.cov[:n, :n], ukf.P[np.ix_(back, back)], rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("v, w", [(1.0, 0.4), (0.3, -1.0)])
def test_predict_equals_full_state_ukf(v, w):
    f = busy_filter(3, seed=11)
    n, dt = f.dim, 0.5
    std_v, std_w = f.noise.control_std(v, w)
    # filterpy state: [pose, n_v, n_w, landmarks]; the noise is part of the state
    full = n + 2
    x = np.zeros(full)
    x[:3], x[5:] = f.mean[:3], f.mean[3:n]
    p = np.zeros((full, full))
    pose, lm = slice(0, 3), slice(5, full)
    p[pose, pose] = f.cov[:3, :3]
    p[pose, lm] = f.cov[:3, 3:n]
    p[lm, pose] = f.cov[3:n, :3]
    p[lm, lm] = f.cov[3:n, 3:n]
    p[3, 3], p[4, 4] = std_v**2, std_w**2

    def fx(state, dt):
        out = state.copy()
        out[:3] = models.motion(state[None, :5], v, w, dt)[0]
        return out

    points = MerweScaledSigmaPoints(full, alpha=1.0, beta=f.beta, kappa=f.spread - full)
    ukf = UnscentedKalmanFilter(
        dim_x=full,
        dim_z=1,
        dt=dt,
        hx=lambda s: s[:1],
        fx=fx,
        points=points,
        x_mean_fn=circular_mean_fn([2]),
        residual_x=residual_fn([2]),
    )
    ukf.x, ukf.P, ukf.Q = x, p, np.zeros((full, full))
    ukf.predict()

    f.predict(v, w, dt)
    keep = [0, 1, 2, *range(5, full)]
    np.testing.assert_allclose(f.mean[:n], ukf.x[keep], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(f.cov[:n, :n], ukf.P[np.ix_(keep, keep)], rtol=RTOL, atol=ATOL)


def test_landmark_initialisation_equals_full_state_transform():
    f = busy_filter(3, seed=5)
    n = f.dim
    rho, phi = 6.5, 2.9
    # augmented state [pose, n_rho, n_phi, landmarks] -> [pose, landmarks, new landmark]
    full = n + 2
    x = np.zeros(full)
    x[:3], x[5:] = f.mean[:3], f.mean[3:n]
    p = np.zeros((full, full))
    pose, lm = slice(0, 3), slice(5, full)
    p[pose, pose], p[pose, lm] = f.cov[:3, :3], f.cov[:3, 3:n]
    p[lm, pose], p[lm, lm] = f.cov[3:n, :3], f.cov[3:n, 3:n]
    p[3, 3], p[4, 4] = f.noise.range_noise**2, f.noise.bearing_noise**2
    points = MerweScaledSigmaPoints(full, alpha=1.0, beta=f.beta, kappa=f.spread - full)
    sigmas = points.sigma_points(x, p)
    out = np.empty((sigmas.shape[0], n + 2))
    out[:, :3], out[:, 3:n] = sigmas[:, :3], sigmas[:, 5:]
    out[:, n:] = models.inverse_observation(sigmas[:, :5], rho, phi)
    mean, cov = unscented_transform(
        out, points.Wm, points.Wc, mean_fn=circular_mean_fn([2]), residual_fn=residual_fn([2])
    )

    f.add_landmark(99, rho, phi)
    np.testing.assert_allclose(f.mean[: n + 2], mean, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(f.cov[: n + 2, : n + 2], cov, rtol=RTOL, atol=ATOL)
