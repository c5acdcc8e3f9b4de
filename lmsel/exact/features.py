"""The exact engine's implementation of each registered feature (``lmsel.features.FEATURES``).

Each function is named by its feature's ``exact`` field and returns the raw (un-normalised)
value in the firmware's scalar type, computed with the same operations in the same order as
its macro in ``codegen/templates/c/features.c.j2``. ``FirmwareModel.features`` calls them in
the set's order and normalises; the C's ``features_towards`` does the same with the macros.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ExactSighting:
    """A first sighting as the firmware sees it: the pose mean, the goal d_est is measured
    towards, the measurement, and the bottom and top of the current feature's bounds (in the
    scalar)."""

    x: np.generic
    y: np.generic
    theta: np.generic
    goal: tuple[np.generic, np.generic]
    range: np.generic
    bearing: np.generic
    high: np.generic = None
    low: np.generic = None


def d_est(model, s: ExactSighting):
    """|goal - (x, y)|."""
    dx = s.goal[0] - s.x
    dy = s.goal[1] - s.y
    return np.sqrt(dx * dx + dy * dy)


def m(model, s: ExactSighting):
    """Integrated landmarks over the capacity."""
    return model.T(model.n_landmarks) / model.T(model.spec.capacity)


def phi(model, s: ExactSighting):
    """The measured bearing."""
    return s.bearing


def d_l(model, s: ExactSighting):
    """The distance from the new landmark to the closest integrated one, slot by slot;
    the top of the bounds while none is closer (or none is integrated)."""
    sin, cos = model.num.sincos(s.bearing + s.theta)
    new_x = s.x + s.range * cos
    new_y = s.y + s.range * sin
    nearest = s.high
    for slot in range(model.n_landmarks):
        ex = model.mean[3 + 2 * slot] - new_x
        ey = model.mean[4 + 2 * slot] - new_y
        distance = np.sqrt(ex * ex + ey * ey)
        if distance < nearest:
            nearest = distance
    return nearest


def entropy(model, s: ExactSighting):
    """The pose entropy, by the model's cofactor determinant (``pose_entropy``)."""
    return model.pose_entropy()


def b_max(model, s: ExactSighting):
    """How far the integrated landmark farthest behind the robot along the direction to the
    goal lies behind it (``FirmwareModel.farthest_behind``, the replacement's candidate); the
    bottom of the bounds while none is integrated."""
    if model.n_landmarks == 0:
        return s.low
    return model.farthest_behind(s.x, s.y, s.goal)[1]
