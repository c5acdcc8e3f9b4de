"""Quantities that selectors estimate from rollouts of the environment configuration."""

from __future__ import annotations

import numpy as np

from lmsel.config import Config
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors.heuristics import NoneSelector
from lmsel.tasks import make_task, run_episode

CALIBRATION_EPISODES = 50


def expected_visible(
    config: Config, task_name: str, seed: int, episodes: int = CALIBRATION_EPISODES
) -> float:
    """N_visible: the mean number of first sightings while selection is allowed.

    Measured by rolling out episodes on calibration seeds (disjoint from evaluation and
    training seeds) with a selector that is asked at every first sighting and rejects, so
    every sighting is counted. The robot then drives on odometry alone; its path differs from
    a well-localised one by the drift, which changes the count by a few per cent at most.
    """
    task = make_task(config, task_name)
    counts = [
        run_episode(
            config, task, NoneSelector(), episode_seed(seed, Purpose.CALIBRATION, i)
        ).decision_ids.size
        for i in range(episodes)
    ]
    return max(float(np.mean(counts)), 1.0)
