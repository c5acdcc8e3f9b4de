"""Quantities that selectors estimate from rollouts of the environment configuration.

All rollouts use calibration seeds (``Purpose.CALIBRATION``), disjoint by construction from
the evaluation and training episodes.
"""

from __future__ import annotations

import numpy as np

from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors.heuristics import NoneSelector, RandomSelector
from lmsel.selectors.information_gain import InformationGainSelector
from lmsel.tasks import episode_function, make_task

CALIBRATION_EPISODES = 50


def _rollouts(config: Config, task_name: str, selector, seed: int, episodes: int, runner=None):
    """``episodes`` calibration episodes of ``selector``: on the numpy engine, or on
    ``runner``'s (a firmware engine, injected from above; it runs these heuristics in C)."""
    task = make_task(config, task_name)
    episode = episode_function(config, task, selector, runner)
    return [episode(episode_seed(seed, Purpose.CALIBRATION, i)) for i in range(episodes)]


def expected_visible(
    config: Config,
    task_name: str,
    seed: int,
    episodes: int = CALIBRATION_EPISODES,
    runner=None,
) -> float:
    """N_visible: the mean number of first sightings while selection is allowed.

    Every first sighting is offered to a selector that rejects it, so every one is counted.
    The robot then drives on odometry alone; its path differs from a well-localised one by the
    drift, which changes the count by a few per cent at most.
    """
    counts = [
        r.decision_ids.size
        for r in _rollouts(config, task_name, NoneSelector(), seed, episodes, runner)
    ]
    return max(float(np.mean(counts)), 1.0)


def prior_return(
    config: Config,
    task_name: str,
    seed: int,
    n_visible: float,
    episodes: int = CALIBRATION_EPISODES,
    runner=None,
) -> float:
    """R_prior: the mean Monte-Carlo return of a decision under the random policy.

    The soft policy of eq. 14 behaves exactly like the random policy wherever the two
    Q-values tie, which at the start of training is everywhere; so R_prior is the value of
    the behaviour that an unexplored state falls back to. Neither optimistic nor pessimistic.
    """
    results = _rollouts(config, task_name, RandomSelector(n_visible), seed, episodes, runner)
    returns = [r.returns for r in results if r.returns.size]
    if not returns:
        raise UserError(
            f"calibration: no landmark was offered to the selector in {episodes} calibration "
            "episodes, so a decision's return is unknown: does the configuration let the robot "
            f"see any (sensor.max_range = {config.sensor.max_range:g}, sensor.fov = "
            f"{config.sensor.fov:g}, world.n_landmarks = {config.world.n_landmarks})?"
        )
    return float(np.concatenate(returns).mean())


def information_gain_threshold(
    config: Config, task_name: str, seed: int, episodes: int = 20, iterations: int = 10
) -> float:
    """The gain threshold at which M landmarks per episode would be accepted on average if the
    filter could hold all N: bisection over ``iterations`` halvings, every iteration on the
    same calibration episodes (so the count is a smooth function of the threshold)."""
    target = config.filter.capacity
    roomy = config.with_overrides(**{"filter.capacity": max(config.world.n_landmarks, 1)})
    speed, dt = config.robot.max_speed, config.robot.dt
    low, high = 0.0, 1.0
    for _ in range(iterations):
        middle = 0.5 * (low + high)
        selector = InformationGainSelector(middle, speed, dt)
        accepted = np.mean(
            [r.n_integrated for r in _rollouts(roomy, task_name, selector, seed, episodes)]
        )
        if accepted > target:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)
