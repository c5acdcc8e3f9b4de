"""The world of the exact and c engines: the research world with the firmware's own double math.

:class:`~lmsel.world.EpisodeWorld` uses numpy's hypot, arctan2, sin and cos, which are libm's
and not reproducible in C bit for bit. This subclass keeps its landmark layout and every
pre-drawn noise value, but senses and moves with :mod:`lmsel.exact.numerics` in float64,
written operation for operation like ``codegen/templates/c/sim.c.j2``. The compiled episode
loop (the c engine) runs the same world in C, so the exact and c engines see identical
observations, and the whole closed loop can be compared bit for bit. Against the numpy
engine's world the differences are a few ulps per step.
"""

from __future__ import annotations

import numpy as np

from lmsel.config import noise_factor
from lmsel.exact.numerics import numerics
from lmsel.world.episode_world import EpisodeWorld, Observations

TURN_EPSILON = 1e-9  # below this |w dt| the arc is replaced by its midpoint chord


class ModelWorld(EpisodeWorld):
    """EpisodeWorld whose sensing and motion use the firmware's double-precision math."""

    def __init__(self, config, episode_seed, max_steps):
        super().__init__(config, episode_seed, max_steps)
        self.num = numerics("double")
        self.x, self.y, self.theta = (np.float64(v) for v in (self.x, self.y, self.theta))

    def sense(self, step: int) -> Observations:
        num = self.num
        sensor = self.config.sensor
        noise = self.sensor_noise[step]
        dx = self.landmarks[:, 0] - self.x
        dy = self.landmarks[:, 1] - self.y
        measured = np.sqrt(dx * dx + dy * dy) + sensor.range_noise * noise[:, 0]
        detected = (measured >= sensor.min_range) & (measured <= sensor.max_range)
        ids = detected.nonzero()[0]
        true_bearing = num.wrap(num.atan2(dy[ids], dx[ids]) - self.theta)
        if sensor.fov < 2.0 * np.pi:
            inside = num.abs(true_bearing) <= 0.5 * sensor.fov
            ids, true_bearing = ids[inside], true_bearing[inside]
        bearings = num.wrap(true_bearing + sensor.bearing_noise * noise[ids, 1])
        return Observations(ids, measured[ids], bearings)

    def move(self, step: int, v: float, w: float) -> None:
        num = self.num
        robot = self.config.robot
        v, w = np.float64(v), np.float64(w)
        n_speed, n_turn = self.motion_noise[step]
        k = np.float64(noise_factor(robot.dt))  # exactly 1 at the default dt
        v_true = v + robot.speed_noise * num.abs(v) * n_speed * k
        w_true = (
            w
            + (robot.turn_noise_per_metre * num.abs(v) + robot.turn_noise * num.abs(w)) * n_turn * k
        ) + robot.drift * v_true
        dt = robot.dt
        dtheta = w_true * dt
        x, y, theta = self.x, self.y, self.theta
        if num.abs(dtheta) < TURN_EPSILON:
            sin_mid, cos_mid = num.sincos(theta + 0.5 * dtheta)
            x = x + v_true * dt * cos_mid
            y = y + v_true * dt * sin_mid
        else:
            radius = v_true / w_true
            sin_new, cos_new = num.sincos(theta + dtheta)
            sin_old, cos_old = num.sincos(theta)
            x = x + radius * (sin_new - sin_old)
            y = y - radius * (cos_new - cos_old)
        self.x, self.y = np.float64(x), np.float64(y)
        self.theta = np.float64(num.wrap(theta + dtheta))
