r"""The filter's motion and observation models, vectorised over sigma points.

Motion (midpoint unicycle, noise in control space):

.. math::
    v' = v + n_v,\quad \omega' = \omega + n_\omega,\quad
    \theta_m = \theta + \tfrac12 \omega' \Delta t

    x_{t+1} = x + v' \Delta t \cos\theta_m,\quad
    y_{t+1} = y + v' \Delta t \sin\theta_m,\quad
    \theta_{t+1} = \theta + \omega' \Delta t

Observation of landmark l from pose p (range, bearing):

.. math::
    \rho = \lVert l - p_{xy} \rVert, \quad
    \phi = \operatorname{atan2}(l_y - y, l_x - x) - \theta

Inverse observation, used to place a new landmark (paper eq. 8):

.. math::  l = p_{xy} + (\rho + n_\rho) (\cos(\theta + \phi + n_\phi), \sin(\theta + \phi + n_\phi))
"""

from __future__ import annotations

import numpy as np


def motion(points: np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    """Rows [x, y, theta, n_v, n_w] -> rows [x', y', theta'] (theta' not wrapped)."""
    speed = v + points[:, 3]
    turn = (w + points[:, 4]) * dt
    mid = points[:, 2] + 0.5 * turn
    out = np.empty((points.shape[0], 3))
    step = speed * dt
    out[:, 0] = points[:, 0] + step * np.cos(mid)
    out[:, 1] = points[:, 1] + step * np.sin(mid)
    out[:, 2] = points[:, 2] + turn
    return out


def range_bearing(points: np.ndarray, k: int) -> np.ndarray:
    """Rows [x, y, theta, l1x, l1y, ..., lkx, lky] -> rows [rho1, phi1, ..., rhok, phik].

    Bearings are returned unwrapped: the caller wraps them relative to the centre point.
    """
    dx = points[:, 3 : 3 + 2 * k : 2] - points[:, 0:1]
    dy = points[:, 4 : 4 + 2 * k : 2] - points[:, 1:2]
    out = np.empty((points.shape[0], 2 * k))
    out[:, 0::2] = np.hypot(dx, dy)
    out[:, 1::2] = np.arctan2(dy, dx) - points[:, 2:3]
    return out


def inverse_observation(points: np.ndarray, rng: float, bearing: float) -> np.ndarray:
    """Rows [x, y, theta, n_rho, n_phi] -> landmark positions (rows, 2)."""
    reach = rng + points[:, 3]
    direction = points[:, 2] + bearing + points[:, 4]
    out = np.empty((points.shape[0], 2))
    out[:, 0] = points[:, 0] + reach * np.cos(direction)
    out[:, 1] = points[:, 1] + reach * np.sin(direction)
    return out
