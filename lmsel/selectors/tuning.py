"""The strong baselines' parameters, chosen on calibration episodes only.

A tuned baseline (``spread``, ``track-length``, ``anticipatory``) declares its parameters as
:class:`Parameter` rows, each with the grid it is tuned over. :func:`tune` runs every point of
the grid (the product over the parameters the user did not fix with ``NAME:key=value``) on
the same ``TUNING_EPISODES`` calibration episodes (fewer if ``learning.calibration_episodes``
is smaller), ``episode_seed(seed, CALIBRATION, i)``, and
keeps the lowest mean error (the first in grid order on a tie). Evaluation episodes are never
run here: their spawn keys differ by purpose (lmsel.seeding). The chosen values and the whole
table travel with the selector as its :class:`Tuning`, which the evaluation output and the
reproduction report print.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from lmsel.config import Config
from lmsel.errors import UserError, shown
from lmsel.io import decimal_integer, decimal_number, finite_number
from lmsel.seeding import Purpose, episode_seed
from lmsel.tasks import make_task, run_episode

TUNING_EPISODES = 30


@dataclass(frozen=True)
class Parameter:
    """One tunable parameter of a baseline: its type, its valid range and its grid."""

    name: str
    kind: type  # int or float
    minimum: float
    maximum: float
    grid: tuple

    def parse(self, policy: str, text: str) -> int | float:
        """The value of ``key=text`` in ``--policy policy``, or a UserError naming both."""
        try:  # ASCII only: int() and float() also read 1_0 and other scripts' digits
            value = (decimal_integer if self.kind is int else decimal_number)(text)
        except ValueError:
            value = None
        if not finite_number(value) or not self.minimum <= value <= self.maximum:
            kind = "an integer" if self.kind is int else "a number"
            raise UserError(
                f"--policy {policy}: {self.name} must be {kind} in "
                f"[{self.minimum:g}, {self.maximum:g}], got {shown(text)}"
            )
        return value


@dataclass(frozen=True)
class Tuning:
    """What tuning chose and from what: every grid point's mean calibration error."""

    policy: str
    chosen: dict
    grid: tuple  # of dicts, in the order run
    mean_errors: tuple  # per grid point; empty when the user fixed every parameter
    episodes: int
    seed: int

    def to_dict(self) -> dict:
        return {
            "policy": self.policy,
            "chosen": dict(self.chosen),
            "purpose": Purpose.CALIBRATION.name.lower(),
            "episodes": self.episodes,
            "seed": self.seed,
            "grid": [
                {**point, "mean_error": error}
                for point, error in zip(self.grid, self.mean_errors, strict=False)
            ],
        }

    @classmethod
    def from_dict(cls, data: dict) -> Tuning:
        """The inverse of :meth:`to_dict` (for a report's rows, which hold its JSON form)."""
        grid = [{k: v for k, v in point.items() if k != "mean_error"} for point in data["grid"]]
        errors = [point["mean_error"] for point in data["grid"] if "mean_error" in point]
        return cls(data["policy"], dict(data["chosen"]), tuple(grid), tuple(errors),
                   data["episodes"], data["seed"])  # fmt: skip

    def describe(self) -> str:
        """One line: the chosen values and how they were found."""
        values = ", ".join(f"{k}={v:g}" for k, v in self.chosen.items())
        if not self.mean_errors:
            return f"{self.policy}: {values} (given)"
        best = min(self.mean_errors)
        return (
            f"{self.policy}: {values} (tuned over {len(self.grid)} grid points on "
            f"{self.episodes} calibration episodes, mean error {best:.3f} m)"
        )


def parse_given(policy: str, parameters: dict[str, Parameter], pairs: list[str]) -> dict:
    """``key=value`` texts after ``NAME:`` as values; a UserError for anything else."""
    given = {}
    for pair in pairs:
        key, equals, text = pair.partition("=")
        if not equals or key not in parameters:
            raise UserError(
                f"--policy {policy}: expected key=value with key one of "
                f"{', '.join(parameters)}, got {shown(pair)}"
            )
        if key in given:
            raise UserError(f"--policy {policy}: {key} given twice")
        given[key] = parameters[key].parse(policy, text)
    return given


def tune(
    policy: str,
    config: Config,
    task_name: str,
    seed: int,
    make,
    parameters: dict[str, Parameter],
    given: dict,
    episodes: int | None = None,
    identity: str = "",
):
    """``make(**values)`` with the values of lowest mean calibration error over ``episodes``
    calibration episodes (default: TUNING_EPISODES, or ``learning.calibration_episodes`` if
    fewer); the selector carries its :class:`Tuning` as ``.tuning``. ``identity`` tells apart
    selectors of one name that ``make`` builds differently (a planner's base policy)."""
    if episodes is None:  # a reduced run's fewer calibration episodes (reproduce --quick)
        episodes = min(TUNING_EPISODES, config.learning.calibration_episodes)
    key = (policy, identity, config, task_name, seed, tuple(sorted(given.items())), episodes)
    if key not in _TUNED:  # a reproduction asks once per evaluation block, in one process
        if len(_TUNED) >= 64:
            _TUNED.clear()
        _TUNED[key] = _tuned(policy, config, task_name, seed, make, parameters, given, episodes)
    tuning = _TUNED[key]
    selector = make(**tuning.chosen)
    selector.tuning = tuning
    return selector


_TUNED: dict[tuple, Tuning] = {}  # (policy, identity, config, task, seed, given, episodes)


def _tuned(policy, config, task_name, seed, make, parameters, given, episodes) -> Tuning:
    parameters = list(parameters.values())
    free = [p for p in parameters if p.name not in given]
    grid = tuple(
        {**given, **dict(zip([p.name for p in free], values, strict=True))}
        for values in itertools.product(*(p.grid for p in free))
    )
    order = [p.name for p in parameters]
    grid = tuple({name: point[name] for name in order} for point in grid)
    if not free:
        return Tuning(policy, grid[0], grid, (), 0, seed)
    task = make_task(config, task_name)
    seeds = [episode_seed(seed, Purpose.CALIBRATION, i) for i in range(episodes)]
    errors = tuple(
        float(np.mean([run_episode(config, task, make(**point), s).error for s in seeds]))
        for point in grid
    )
    best = int(np.argmin(errors))
    return Tuning(policy, grid[best], grid, errors, episodes, seed)
