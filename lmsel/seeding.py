"""Where every random number comes from.

All randomness descends from one integer seed through :class:`numpy.random.SeedSequence`.
Episodes are addressed by (purpose, index) in the spawn key, so that

* episode ``i`` of an evaluation is the same whatever the number of episodes or workers;
* evaluation, training, calibration and decision-logging episodes can never share a stream:
  their spawn keys differ in the first element, by construction;
* inside an episode, the landmark layout, the motion noise, the sensor noise and the
  decision randomness are independent streams, identical for every policy (common random
  numbers), so policy comparisons are paired.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Purpose(IntEnum):
    EVALUATION = 0
    TRAINING = 1
    CALIBRATION = 2
    DECISION_LOG = 3
    REPLAY = 4  # real-data segments: the selectors' coins, per robot and segment


class Stream(IntEnum):
    LANDMARKS = 0
    MOTION = 1
    SENSOR = 2
    DECISIONS = 3


def episode_seed(seed: int, purpose: Purpose, index: int, run: int = 0) -> np.random.SeedSequence:
    """The SeedSequence of one episode; ``run`` separates independent training runs."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.SeedSequence(int(seed), spawn_key=(int(purpose), int(run), int(index)))


def stream(episode: np.random.SeedSequence, which: Stream) -> np.random.Generator:
    """An independent generator for one of the episode's streams."""
    child = np.random.SeedSequence(episode.entropy, spawn_key=(*episode.spawn_key, int(which)))
    return np.random.Generator(np.random.PCG64(child))
