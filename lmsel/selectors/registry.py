"""Policies by name: what `--policy NAME` means."""

from __future__ import annotations

from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.selectors.heuristics import (
    AllSelector,
    EquidistantSelector,
    MFirstSelector,
    NoneSelector,
    RandomSelector,
)


def _random(config: Config, task_name: str, seed: int):
    from lmsel.selectors.calibration import expected_visible

    return RandomSelector(expected_visible(config, task_name, seed))


def _information_gain(config: Config, task_name: str, seed: int):
    from lmsel.selectors.calibration import information_gain_threshold
    from lmsel.selectors.information_gain import InformationGainSelector

    threshold = information_gain_threshold(config, task_name, seed)
    return InformationGainSelector(threshold, config.robot.max_speed, config.robot.dt)


# Every heuristic, by its --policy name: a builder (config, task name, seed) -> selector.
# The order is the one help texts and tables list them in.
_BUILDERS = {
    "none": lambda config, task_name, seed: NoneSelector(),
    "all": lambda config, task_name, seed: AllSelector(),
    "m-first": lambda config, task_name, seed: MFirstSelector(),
    "equidistant": lambda config, task_name, seed: EquidistantSelector(),
    "random": _random,
    "information-gain": _information_gain,
}
HEURISTICS = tuple(_BUILDERS)


def build_selector(name: str, config: Config, task_name: str, seed: int):
    """A fresh selector for a policy name. ``seed`` feeds calibration rollouts only."""
    if name not in _BUILDERS:
        raise UserError(f"unknown policy {name!r} (known: {', '.join(HEURISTICS)})")
    return _BUILDERS[name](config, task_name, seed)


def effective_config(selector, config: Config) -> Config:
    """The config a selector runs under: 'all' raises the capacity to N (M = N)."""
    if getattr(selector, "full_capacity", False):
        return config.with_overrides(**{"filter.capacity": max(config.world.n_landmarks, 1)})
    return config
