r"""The scaled unscented transform with a dimension-independent spread.

For a sub-state of dimension d with mean :math:`\mu` and covariance :math:`P = L L^T`
(lower Cholesky factor), the 2d+1 sigma points are

.. math::
    \chi_0 = \mu, \quad \chi_{i} = \mu + \sqrt{c}\, L_i, \quad
    \chi_{d+i} = \mu - \sqrt{c}\, L_i

with weights :math:`W^m_0 = 1 - d/c`, :math:`W^c_0 = W^m_0 + \beta`, :math:`W_i = 1/(2c)`.
This is van der Merwe's scaled transform with :math:`\alpha = 1` and :math:`\kappa = c - d`,
i.e. :math:`n + \lambda = c` for every d.

Why a fixed c. Take a full state whose first d components are the sub-state s that a
non-linear function actually reads. The lower Cholesky factor of the full covariance has
zeros in the s-rows of every column past d, so those sigma points leave s at its mean; they
add :math:`(L-d)/c` to the centre weight and cancel in every cross-covariance. The full-state
UKF therefore equals the d-dimensional transform over s, with the rest of the state carried by
the statistical linearisation :math:`P_{xs} P_{ss}^{-1}`. That is what makes the O(n^2)
UKF-SLAM of :mod:`lmsel.slam.ukf_slam` exact, and it is tested against filterpy.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np


@lru_cache(maxsize=64)
def weights(d: int, spread: float, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """(Wm, Wc), each of length 2d+1, for a d-dimensional sub-state."""
    wi = 1.0 / (2.0 * spread)
    wm = np.full(2 * d + 1, wi)
    wc = wm.copy()
    wm[0] = 1.0 - d / spread
    wc[0] = wm[0] + beta
    wm.setflags(write=False)
    wc.setflags(write=False)
    return wm, wc


def sigma_points(mean: np.ndarray, lower: np.ndarray, spread: float) -> np.ndarray:
    """(2d+1, d) sigma points: the mean, then +sqrt(c) L_i, then -sqrt(c) L_i."""
    d = mean.shape[0]
    offsets = lower.T * math.sqrt(spread)  # row i is column i of L
    points = np.empty((2 * d + 1, d))
    points[0] = mean
    np.add(mean, offsets, out=points[1 : d + 1])
    np.subtract(mean, offsets, out=points[d + 1 :])
    return points


def paired_differences(values: np.ndarray) -> np.ndarray:
    """Row i: f(chi_{+i}) - f(chi_{-i}), for the d sigma-point pairs.

    The cross-covariance between the sub-state and any f is (1/(2 sqrt c)) L @ this, because
    the centre point has zero deviation and the pairs have opposite ones.
    """
    d = (values.shape[0] - 1) // 2
    return values[1 : d + 1] - values[d + 1 :]
