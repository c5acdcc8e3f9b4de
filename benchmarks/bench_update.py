"""Cost of one observation update against the capacity M, next to filterpy's full-state UKF.

    python benchmarks/bench_update.py [--capacities 5,10,20,40,80,160,320,640] [--rounds 15]

lmsel's update draws sigma points over [pose, observed landmarks] only and touches the full
covariance once (P -= G G^T): a fixed part plus O(n^2), n = 3 + 2M. filterpy draws 2n+1 sigma
points over the whole state and factorises the n x n covariance: O(n^3), plus one Python call
of h per sigma point.

Two measures, side by side:
* wall time, best of ``rounds``; the capacities are interleaved round by round so that the
  machine's noise hits every size alike;
* multiply-adds, counted term by term as the code performs them (``lmsel_flops`` and
  ``full_state_flops``): a machine-independent measure of the arithmetic, whose growth the
  wall time hides below M ~ 80, where numpy's fixed cost per call dominates.
"""

import argparse
import itertools
import json
import time

import _single_core  # noqa: F401  (must precede numpy)
import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from lmsel.config import Config
from lmsel.slam import UkfSlam, models


def full_filter(capacity: int) -> UkfSlam:
    rng = np.random.default_rng(capacity)
    f = UkfSlam.from_config(Config(), capacity=capacity)
    for j in range(capacity):
        f.add_landmark(j, rng.uniform(2, 10), rng.uniform(-3, 3))
        f.predict(0.5, 0.1, 0.5)
    return f


def lmsel_flops(n: int, k: int) -> int:
    """Multiply-adds of one joint update of k observations on an n-dimensional state."""
    d, z = 3 + 2 * k, 2 * k
    sigma = 2 * d + 1
    return (
        d**3 // 6  # Cholesky of the d x d sub-covariance
        + sigma * d  # sigma points
        + sigma * z * 2  # weighted mean and deviations of h
        + sigma * z * z  # innovation covariance
        + d * d * z // 2  # L^-T Delta
        + n * d * z  # cross-covariance P_xs (L^-T Delta)
        + z**3 // 6
        + n * z * z // 2  # Cholesky of S and G = P_xz S_L^-T
        + n * z  # mean correction
        + n * n * z  # P -= G G^T
    )


def full_state_flops(n: int, k: int) -> int:
    """Multiply-adds of filterpy's full-state UKF update (same count, d = n)."""
    z = 2 * k
    sigma = 2 * n + 1
    return (
        n**3 // 6
        + sigma * n
        + sigma * z * 2
        + sigma * z * z
        + sigma * n * z
        + z**3
        + n * z * z
        + n * n * z
    )


def filterpy_update(f: UkfSlam):
    n = f.dim
    points = MerweScaledSigmaPoints(n, alpha=1.0, beta=f.beta, kappa=f.spread - n)

    def hx(state):
        return models.range_bearing(state[None, :5], 1)[0]

    ukf = UnscentedKalmanFilter(dim_x=n, dim_z=2, dt=0.5, hx=hx, fx=lambda s, dt: s, points=points)
    ukf.x, ukf.P = f.mean[:n].copy(), f.cov[:n, :n].copy()
    r = np.diag([f.noise.range_noise**2, f.noise.bearing_noise**2])

    def update():
        ukf.sigmas_f = points.sigma_points(ukf.x, ukf.P)  # what predict() would leave
        ukf.update(np.array([5.0, 0.3]), R=r)

    return update


def timed(fn, number: int) -> float:
    start = time.perf_counter()
    for _ in range(number):
        fn()
    return (time.perf_counter() - start) / number * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--capacities", default="5,10,20,40,80,160,320,640")
    parser.add_argument("--filterpy-max", type=int, default=320)
    parser.add_argument("--rounds", type=int, default=15)
    args = parser.parse_args()
    capacities = [int(c) for c in args.capacities.split(",")]
    cases = {}
    for m in capacities:
        f = full_filter(m)
        one, two = np.array([0]), np.array([0, m - 1])
        # Consecutive calls on a live filter: the cost does not depend on the values, and no
        # copy-back is needed (the covariance stays positive definite throughout).
        cases[m] = {
            "update_1_obs_us": lambda f=f, one=one: f.update(one, [5.0], [0.3]),
            "update_2_obs_us": lambda f=f, two=two: f.update(two, [5.0, 6.0], [0.3, -0.4]),
            "predict_us": lambda f=f: f.predict(1.0, 0.1, 0.5),
        }
        if m <= args.filterpy_max:
            cases[m]["filterpy_update_1_obs_us"] = filterpy_update(full_filter(m))
    best = {m: {key: float("inf") for key in cases[m]} for m in capacities}
    for _ in range(args.rounds):
        for m in capacities:
            for key, fn in cases[m].items():
                number = max(3, 2000 // m) if key.startswith("filterpy") else max(20, 4000 // m)
                best[m][key] = min(best[m][key], timed(fn, number))
    rows = []
    for m in capacities:
        n = 3 + 2 * m
        row = {
            "M": m,
            "n": n,
            **{key: round(value, 1) for key, value in best[m].items()},
            "lmsel_madds_1_obs": lmsel_flops(n, 1),
            "full_ukf_madds_1_obs": full_state_flops(n, 1),
        }
        rows.append(row)
        print(json.dumps(row))
    for key in (
        "update_1_obs_us",
        "filterpy_update_1_obs_us",
        "lmsel_madds_1_obs",
        "full_ukf_madds_1_obs",
    ):
        pairs = [(a, b) for a, b in itertools.pairwise(rows) if key in a and key in b]
        exponents = {
            f"{a['M']}->{b['M']}": round(
                float(np.log(b[key] / a[key]) / np.log(b["n"] / a["n"])), 2
            )
            for a, b in pairs
        }
        print(json.dumps({"local_exponent_dlogt_dlogn": key, **exponents}))


if __name__ == "__main__":
    main()
