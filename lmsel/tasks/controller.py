"""Go-to-subgoal motion controller (paper sec. 5.1).

From the pose estimate and the current commanded velocities, choose translational and
rotational accelerations within their limits:

    e_theta = wrap(atan2(g_y - y, g_x - x) - theta),   d = |g - (x, y)|
    v_des   = min(v_max, sqrt(2 a_max max(d - tol/2, 0))) * max(0, cos e_theta)
    w_des   = clip(k e_theta, -w_max, w_max)
    a_v     = clip((v_des - v) / dt, -a_max, a_max),  a_w likewise with the turn limit

The square-root profile brakes to a stop at the subgoal; the cosine factor turns the robot
on the spot when it faces away (the U-turns of the round-trip task).
"""

from __future__ import annotations

import math

from lmsel.angles import wrap_scalar
from lmsel.config import ControllerConfig, RobotConfig


def _clip(value: float, bound: float) -> float:
    return max(-bound, min(bound, value))


def control(
    robot: RobotConfig,
    gains: ControllerConfig,
    pose: tuple[float, float, float],
    v: float,
    w: float,
    goal: tuple[float, float],
) -> tuple[float, float]:
    """Return the next commanded (v, w) after applying the chosen accelerations for dt."""
    x, y, theta = pose
    dx, dy = goal[0] - x, goal[1] - y
    distance = math.hypot(dx, dy)
    heading_error = wrap_scalar(math.atan2(dy, dx) - theta)
    braking = math.sqrt(2.0 * robot.max_accel * max(distance - 0.5 * gains.goal_tolerance, 0.0))
    v_des = min(robot.max_speed, braking) * max(0.0, math.cos(heading_error))
    w_des = _clip(gains.heading_gain * heading_error, robot.max_turn_rate)
    dt = robot.dt
    a_v = _clip((v_des - v) / dt, robot.max_accel)
    a_w = _clip((w_des - w) / dt, robot.max_turn_accel)
    v_next = min(robot.max_speed, max(0.0, v + a_v * dt))
    w_next = _clip(w + a_w * dt, robot.max_turn_rate)
    return v_next, w_next
