"""Angle arithmetic shared by the world and the filter."""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi
INV_TWO_PI = 1.0 / TWO_PI


def wrap(angle):
    """Wrap an angle (scalar or array) to [-pi, pi); +pi maps to -pi.

    The floor form returns angles already inside (-pi, pi) unchanged, bit for bit (the
    quotient floors to 0), where ``(a + pi) % 2pi - pi`` would round tiny angles to multiples
    of ulp(pi).
    """
    return angle - TWO_PI * np.floor((angle + math.pi) / TWO_PI)


def wrap_scalar(angle: float) -> float:
    """:func:`wrap` for Python floats."""
    return angle - TWO_PI * math.floor((angle + math.pi) / TWO_PI)


def wrap_near(angle):
    """Wrap angles known to lie in (-3 pi, 3 pi), e.g. the difference of two wrapped angles.

    Cheaper than :func:`wrap` (no offset by pi) and likewise exact inside (-pi, pi); the
    result lies in [-pi, pi].
    """
    return angle - TWO_PI * np.rint(angle * INV_TWO_PI)
