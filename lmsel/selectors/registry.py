"""Policies by name: what `--policy NAME` means."""

from __future__ import annotations

import importlib
from functools import partial

from lmsel.config import Config
from lmsel.errors import UserError, shown
from lmsel.selectors.heuristics import (
    AllSelector,
    EquidistantSelector,
    MFirstSelector,
    NoneSelector,
    RandomSelector,
)


def _random(config: Config, task_name: str, seed: int, runner=None):
    from lmsel.selectors.calibration import expected_visible

    return RandomSelector(expected_visible(config, task_name, seed, runner=runner))


def _information_gain(config: Config, task_name: str, seed: int, runner=None):
    # its threshold is calibrated on the numpy engine, the only one that runs it
    from lmsel.selectors.calibration import information_gain_threshold
    from lmsel.selectors.information_gain import InformationGainSelector

    threshold = information_gain_threshold(config, task_name, seed)
    return InformationGainSelector(threshold, config.robot.max_speed, config.robot.dt)


# The tuned baselines, by --policy name: the lmsel.selectors module that holds them, the name
# of its Parameter table, and ``make(module, config)`` -> the constructor of keyword values.
# Each is tuned on calibration episodes over the parameters not given (lmsel.selectors.tuning).
_TUNED = {
    # the strong baselines (issue 15)
    "spread": ("front_end", "SPREAD_PARAMETERS", lambda m, config: m.SpreadSelector),
    "track-length": (
        "front_end", "TRACK_LENGTH_PARAMETERS", lambda m, config: m.TrackLengthSelector,
    ),
    "anticipatory": (
        "anticipatory", "ANTICIPATORY_PARAMETERS",
        lambda m, config: partial(m.AnticipatorySelector, config),
    ),
    # with replacement (issue 17): M-first, and in a full filter a rule's eviction candidate
    "evict-oldest": (
        "replacement", "EVICT_OLDEST_PARAMETERS", lambda m, config: m.EvictOldestSelector,
    ),
    "evict-behind": (
        "replacement", "EVICT_BEHIND_PARAMETERS", lambda m, config: m.EvictBehindSelector,
    ),
    "evict-quality": (
        "replacement", "EVICT_QUALITY_PARAMETERS",
        lambda m, config: partial(
            m.EvictQualitySelector, max_range=config.sensor.max_range, fov=config.sensor.fov
        ),
    ),
}  # fmt: skip


def _module(name: str):
    """The module of a tuned baseline, imported when it is first named (they pull in scipy)."""
    return importlib.import_module(f"lmsel.selectors.{_TUNED[name][0]}")


def _parameters(name: str) -> dict:
    """The tunable parameters of a tuned baseline (its NAME:key=value keys)."""
    return getattr(_module(name), _TUNED[name][1])


def _tuned(name: str, config: Config, task_name: str, seed: int, given: dict):
    from lmsel.selectors.tuning import tune

    make = _TUNED[name][2](_module(name), config)
    return tune(name, config, task_name, seed, make, _parameters(name), given)


# Every heuristic, by its --policy name: a builder (config, task name, seed, runner) ->
# selector, ``runner`` the engine its calibration rollouts run on (None: numpy). The order is
# the one help texts and tables list them in.
_BUILDERS = {
    "none": lambda config, task_name, seed, runner: NoneSelector(),
    "all": lambda config, task_name, seed, runner: AllSelector(),
    "m-first": lambda config, task_name, seed, runner: MFirstSelector(),
    "equidistant": lambda config, task_name, seed, runner: EquidistantSelector(),
    "random": _random,
    "information-gain": _information_gain,
    **{name: None for name in _TUNED},
}
HEURISTICS = tuple(_BUILDERS)


def is_heuristic(spec: str) -> bool:
    """Whether a --policy value names a heuristic (a tuned one may carry NAME:key=value)."""
    return spec.partition(":")[0] in HEURISTICS


def build_selector(spec: str, config: Config, task_name: str, seed: int, runner=None):
    """A fresh selector for a policy name. ``seed`` feeds calibration rollouts only; random's
    (N_visible) run on ``runner``'s engine (None: numpy), as a training's do.

    A tuned baseline may fix parameters, ``spread:delta=3`` or
    ``anticipatory:horizon=8:threshold=1``; the others are tuned.
    """
    name, colon, rest = spec.partition(":")
    if name not in _BUILDERS:
        raise UserError(f"unknown policy {shown(spec)} (known: {', '.join(HEURISTICS)})")
    if colon and not rest:
        raise UserError(
            f"--policy {shown(spec)}: nothing follows the ':' (NAME:key=value, or NAME alone)"
        )
    if name in _TUNED:
        from lmsel.selectors.tuning import parse_given

        given = parse_given(spec, _parameters(name), rest.split(":") if rest else [])
        return _tuned(name, config, task_name, seed, given)
    if rest:
        raise UserError(f"--policy {spec}: {name} takes no parameters")
    return _BUILDERS[name](config, task_name, seed, runner)


def effective_config(selector, config: Config) -> Config:
    """The config a selector runs under: 'all' raises the capacity to N (M = N)."""
    if getattr(selector, "full_capacity", False):
        return config.with_overrides(**{"filter.capacity": max(config.world.n_landmarks, 1)})
    return config
