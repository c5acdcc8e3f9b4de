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

HEURISTICS = ("none", "all", "m-first", "equidistant", "random", "information-gain")


def build_selector(name: str, config: Config, task_name: str, seed: int):
    """A fresh selector for a policy name. ``seed`` feeds calibration rollouts only."""
    if name == "none":
        return NoneSelector()
    if name == "all":
        return AllSelector()
    if name == "m-first":
        return MFirstSelector()
    if name == "equidistant":
        return EquidistantSelector()
    if name == "random":
        from lmsel.selectors.calibration import expected_visible

        return RandomSelector(expected_visible(config, task_name, seed))
    if name == "information-gain":
        from lmsel.selectors.calibration import information_gain_threshold
        from lmsel.selectors.information_gain import InformationGainSelector

        threshold = information_gain_threshold(config, task_name, seed)
        return InformationGainSelector(threshold, config.robot.max_speed, config.robot.dt)
    raise UserError(f"unknown policy {name!r} (known: {', '.join(HEURISTICS)})")


def effective_config(selector, config: Config) -> Config:
    """The config a selector runs under: 'all' raises the capacity to N (M = N)."""
    if getattr(selector, "full_capacity", False):
        return config.with_overrides(**{"filter.capacity": max(config.world.n_landmarks, 1)})
    return config
