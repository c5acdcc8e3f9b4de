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


def _spread(config: Config, task_name: str, seed: int, given: dict):
    from lmsel.selectors.front_end import SPREAD_PARAMETERS, SpreadSelector
    from lmsel.selectors.tuning import tune

    return tune("spread", config, task_name, seed, SpreadSelector, SPREAD_PARAMETERS, given)


def _track_length(config: Config, task_name: str, seed: int, given: dict):
    from lmsel.selectors.front_end import TRACK_LENGTH_PARAMETERS, TrackLengthSelector
    from lmsel.selectors.tuning import tune

    return tune(
        "track-length", config, task_name, seed, TrackLengthSelector, TRACK_LENGTH_PARAMETERS,
        given,
    )  # fmt: skip


def _anticipatory(config: Config, task_name: str, seed: int, given: dict):
    from lmsel.selectors.anticipatory import ANTICIPATORY_PARAMETERS, AnticipatorySelector
    from lmsel.selectors.tuning import tune

    def make(horizon, threshold):
        return AnticipatorySelector(config, horizon, threshold)

    return tune("anticipatory", config, task_name, seed, make, ANTICIPATORY_PARAMETERS, given)


def _evict_oldest(config: Config, task_name: str, seed: int, given: dict):
    from lmsel.selectors.replacement import EVICT_OLDEST_PARAMETERS, EvictOldestSelector
    from lmsel.selectors.tuning import tune

    return tune(
        "evict-oldest", config, task_name, seed, EvictOldestSelector, EVICT_OLDEST_PARAMETERS,
        given,
    )  # fmt: skip


def _evict_behind(config: Config, task_name: str, seed: int, given: dict):
    from lmsel.selectors.replacement import EVICT_BEHIND_PARAMETERS, EvictBehindSelector
    from lmsel.selectors.tuning import tune

    return tune(
        "evict-behind", config, task_name, seed, EvictBehindSelector, EVICT_BEHIND_PARAMETERS,
        given,
    )  # fmt: skip


def _evict_quality(config: Config, task_name: str, seed: int, given: dict):
    from lmsel.selectors.replacement import EVICT_QUALITY_PARAMETERS, EvictQualitySelector
    from lmsel.selectors.tuning import tune

    def make(threshold):
        return EvictQualitySelector(threshold, config.sensor.max_range, config.sensor.fov)

    return tune("evict-quality", config, task_name, seed, make, EVICT_QUALITY_PARAMETERS, given)


def _parameters(name: str) -> dict:
    """The tunable parameters of a tuned baseline (its NAME:key=value keys)."""
    if name.startswith("evict-"):
        from lmsel.selectors import replacement

        return getattr(replacement, name.upper().replace("-", "_") + "_PARAMETERS")
    if name == "anticipatory":
        from lmsel.selectors.anticipatory import ANTICIPATORY_PARAMETERS as parameters
    else:
        from lmsel.selectors.front_end import SPREAD_PARAMETERS, TRACK_LENGTH_PARAMETERS

        parameters = SPREAD_PARAMETERS if name == "spread" else TRACK_LENGTH_PARAMETERS
    return parameters


# The strong baselines (issue 15), by --policy name: a builder (config, task name, seed,
# given parameters) -> selector, tuned on calibration episodes over what is not given.
_TUNED = {
    "spread": _spread,
    "track-length": _track_length,
    "anticipatory": _anticipatory,
    # with replacement (issue 17): M-first, and in a full filter a rule's eviction candidate
    "evict-oldest": _evict_oldest,
    "evict-behind": _evict_behind,
    "evict-quality": _evict_quality,
}

# Every heuristic, by its --policy name: a builder (config, task name, seed) -> selector.
# The order is the one help texts and tables list them in.
_BUILDERS = {
    "none": lambda config, task_name, seed: NoneSelector(),
    "all": lambda config, task_name, seed: AllSelector(),
    "m-first": lambda config, task_name, seed: MFirstSelector(),
    "equidistant": lambda config, task_name, seed: EquidistantSelector(),
    "random": _random,
    "information-gain": _information_gain,
    **{name: None for name in _TUNED},
}
HEURISTICS = tuple(_BUILDERS)


def is_heuristic(spec: str) -> bool:
    """Whether a --policy value names a heuristic (a tuned one may carry NAME:key=value)."""
    return spec.partition(":")[0] in HEURISTICS


def build_selector(spec: str, config: Config, task_name: str, seed: int):
    """A fresh selector for a policy name. ``seed`` feeds calibration rollouts only.

    A tuned baseline may fix parameters, ``spread:delta=3`` or
    ``anticipatory:horizon=8:threshold=1``; the others are tuned.
    """
    name, _, rest = spec.partition(":")
    if name not in _BUILDERS:
        raise UserError(f"unknown policy {spec!r} (known: {', '.join(HEURISTICS)})")
    if name in _TUNED:
        from lmsel.selectors.tuning import parse_given

        given = parse_given(spec, _parameters(name), rest.split(":") if rest else [])
        return _TUNED[name](config, task_name, seed, given)
    if rest:
        raise UserError(f"--policy {spec}: {name} takes no parameters")
    return _BUILDERS[name](config, task_name, seed)


def effective_config(selector, config: Config) -> Config:
    """The config a selector runs under: 'all' raises the capacity to N (M = N)."""
    if getattr(selector, "full_capacity", False):
        return config.with_overrides(**{"filter.capacity": max(config.world.n_landmarks, 1)})
    return config
