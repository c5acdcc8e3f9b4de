"""True robot motion: a unicycle with speed-dependent noise and an unmodelled drift."""

from __future__ import annotations

import math

from lmsel.angles import wrap_scalar
from lmsel.config import RobotConfig, noise_factor


def true_velocities(
    robot: RobotConfig, v: float, w: float, n_speed: float, n_turn: float
) -> tuple[float, float]:
    """What the robot really does when commanded (v, w) for one step of robot.dt, given two
    standard normal draws; k = sqrt(NOISE_PERIOD / dt) (exactly 1 at the default dt):

        v_true = v + speed_noise |v| n_speed k
        w_true = w + (turn_noise_per_metre |v| + turn_noise |w|) n_turn k + drift v_true

    The drift term is a rotational bias per metre travelled; the filter's model omits it.
    """
    k = noise_factor(robot.dt)
    v_true = v + robot.speed_noise * abs(v) * n_speed * k
    w_true = (
        w
        + (robot.turn_noise_per_metre * abs(v) + robot.turn_noise * abs(w)) * n_turn * k
        + robot.drift * v_true
    )
    return v_true, w_true


def advance(x: float, y: float, theta: float, v: float, w: float, dt: float):
    """Exact constant-velocity arc over dt (the filter uses a midpoint model instead)."""
    dtheta = w * dt
    if abs(dtheta) < 1e-9:
        mid = theta + 0.5 * dtheta
        x += v * dt * math.cos(mid)
        y += v * dt * math.sin(mid)
    else:
        radius = v / w
        x += radius * (math.sin(theta + dtheta) - math.sin(theta))
        y -= radius * (math.cos(theta + dtheta) - math.cos(theta))
    return x, y, wrap_scalar(theta + dtheta)
