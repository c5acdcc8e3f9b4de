"""One episode of the simulated world, with every noise value drawn up front."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from lmsel.config import Config
from lmsel.seeding import Stream, stream
from lmsel.world.landmarks import draw_landmarks
from lmsel.world.motion import advance, true_velocities
from lmsel.world.sensor import sense

# Uniform draws reserved per landmark for decisions (random policy, soft-policy coins).
DECISION_UNIFORMS = 3


@dataclass(frozen=True)
class Observations:
    ids: np.ndarray  # int, ascending
    ranges: np.ndarray
    bearings: np.ndarray


class EpisodeWorld:
    """The true side of an episode: landmark layout, true pose, and pre-drawn noise.

    Pre-drawing the noise (motion: (cap, 2); sensor: (cap, N, 2); decisions: (N, 3)) makes
    every engine and every policy see exactly the same numbers, and lets a compiled episode
    loop consume the same streams later.
    """

    def __init__(
        self,
        config: Config,
        episode_seed: np.random.SeedSequence,
        max_steps: int,
        sensor_rows: int | None = None,
    ):
        """``sensor_rows`` draws only the first rows of the sensor noise (the largest draw);
        :meth:`extend_sensor_noise` continues the same stream, so the values are those of
        a full draw (numpy's generators produce the same sequence in chunks)."""
        self.config = config
        n = config.world.n_landmarks
        self.max_steps = max_steps
        self.landmarks = draw_landmarks(config.world, stream(episode_seed, Stream.LANDMARKS))
        self.motion_noise = stream(episode_seed, Stream.MOTION).standard_normal((max_steps, 2))
        self._sensor_stream = stream(episode_seed, Stream.SENSOR)
        rows = max_steps if sensor_rows is None else min(sensor_rows, max_steps)
        self.sensor_noise = self._sensor_stream.standard_normal((rows, n, 2))
        self._episode_seed = episode_seed
        (ax, ay), (bx, by) = config.world.start, config.world.goal
        self.x, self.y, self.theta = ax, ay, math.atan2(by - ay, bx - ax)

    @functools.cached_property
    def decision_uniforms(self) -> np.ndarray:
        """(N, 3) uniforms reserved per landmark; drawn on first use (their own stream)."""
        n = self.config.world.n_landmarks
        return stream(self._episode_seed, Stream.DECISIONS).random((n, DECISION_UNIFORMS))

    def extend_sensor_noise(self, rows: int) -> None:
        """Draw sensor noise up to ``rows`` rows (at most the step cap)."""
        rows = min(rows, self.max_steps)
        have = self.sensor_noise.shape[0]
        if rows > have:
            more = self._sensor_stream.standard_normal((rows - have, *self.sensor_noise.shape[1:]))
            self.sensor_noise = np.concatenate((self.sensor_noise, more))

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.x, self.y, self.theta

    def sense(self, step: int) -> Observations:
        ids, ranges, bearings = sense(
            self.config.sensor, self.x, self.y, self.theta, self.landmarks, self.sensor_noise[step]
        )
        return Observations(ids, ranges, bearings)

    def move(self, step: int, v: float, w: float) -> None:
        robot = self.config.robot
        n_speed, n_turn = self.motion_noise[step]
        v_true, w_true = true_velocities(robot, v, w, float(n_speed), float(n_turn))
        self.x, self.y, self.theta = advance(self.x, self.y, self.theta, v_true, w_true, robot.dt)
