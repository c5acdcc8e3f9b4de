"""Direct policy search of the network's parameters with CMA-ES (issue 18).

The distilled network imitates the k-NN's decisions; what matters is the episode error. So,
starting from the distilled parameters, CMA-ES (Hansen's ``cma`` package) minimises the mean
episode error over a fixed set of decision-log episodes (common random numbers: every
candidate meets the same worlds and noise, so the objective is a deterministic function of
the parameters). The start is evaluated first and the best parameters ever evaluated are
returned, so on the search episodes the result is never worse than the start.

Randomness: CMA-ES draws its samples through ``randn`` from a generator of the run's own
SeedSequence; its global ``numpy.random`` seed is set from the same sequence as well, in case
the package draws there. The candidates are evaluated one after another in one process, so
the result does not depend on how many runs are searched in parallel.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

# The guard after the search (lmsel.compression.compress.guard): decision-log episodes per
# run on which the network and its k-NN are compared. Here beside the search's budget, so
# that the CLI's parser reads both without importing the compression pipeline.
GUARD_EPISODES = 200


@dataclass(frozen=True)
class SearchSettings:
    """The search budget: ``generations`` x ``population`` candidates (plus the start), each
    evaluated on ``episodes`` decision-log episodes. ``population`` 12 is CMA-ES's default for
    19 parameters (4 + 3 ln n); ``sigma`` is the initial step in parameter units."""

    generations: int = 15
    population: int = 12
    episodes: int = 100
    sigma: float = 0.5

    def __post_init__(self):
        for name in ("generations", "population", "episodes"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"search {name} must be an integer >= 0, got {value!r}")
        if self.population < 2 and self.generations > 0:
            raise ValueError("search population must be at least 2")
        if not (math.isfinite(self.sigma) and self.sigma > 0.0):
            raise ValueError(f"search sigma must be > 0, got {self.sigma!r}")

    @property
    def evaluations(self) -> int:
        """Objective evaluations of a search that runs its budget out (the start included)."""
        return 1 + self.generations * self.population

    def to_dict(self) -> dict:
        return asdict(self) | {"evaluations": self.evaluations}


@dataclass
class SearchResult:
    theta: np.ndarray
    value: float  # the objective at theta: the lowest evaluated
    start_value: float
    evaluations: int
    history: list[float]  # the best value so far after the start and after each generation


def cma_search(
    objective: Callable[[np.ndarray], float],
    start: np.ndarray,
    settings: SearchSettings,
    seed: np.random.SeedSequence,
) -> SearchResult:
    """Minimise ``objective`` from ``start`` with CMA-ES within ``settings``' budget."""
    import cma

    start = np.array(start, dtype=float)
    best_theta, best = start.copy(), float(objective(start))
    start_value, evaluations, history = best, 1, [best]
    if settings.generations == 0:
        return SearchResult(best_theta, best, start_value, evaluations, history)
    rng = np.random.Generator(np.random.PCG64(seed))
    global_seed = int(seed.generate_state(1)[0]) % (2**31 - 1) + 1  # 0 would mean "time"
    options = {
        "popsize": settings.population,
        "maxiter": settings.generations,
        "seed": global_seed,
        "randn": lambda *shape: rng.standard_normal(shape),
        "verbose": -9,
        "verb_disp": 0,
        "verb_log": 0,  # no outcmaes/ files
        "tolfun": 0.0,  # the budget, not a plateau, ends the search
        "tolx": 0.0,
        "tolflatfitness": settings.generations,
        "tolstagnation": settings.generations + 1,
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # cma warns on flat fitness, which ties may give
        strategy = cma.CMAEvolutionStrategy(start, settings.sigma, options)
        for _ in range(settings.generations):
            candidates = strategy.ask()
            values = [float(objective(np.asarray(c, dtype=float))) for c in candidates]
            evaluations += len(values)
            strategy.tell(candidates, values)
            chosen = int(np.argmin(values))
            if values[chosen] < best:
                best, best_theta = values[chosen], np.array(candidates[chosen], dtype=float)
            history.append(best)
    return SearchResult(best_theta, best, start_value, evaluations, history)
