"""The heuristic selectors the firmware ships: the Python twins of ``lmsel_selector``.

The generated firmware carries, beside (or instead of) the d-3-1 network, the baselines of
:mod:`lmsel.selectors.heuristics` that need no research context: none, m-first (and all,
which is m-first with M = N), equidistant and random. They exist in two forms:

* ready-made: ``lmsel_selector`` (a small struct) and ``lmsel_decide_heuristic``, an
  ``lmsel_decide_fn`` to pass to ``lmsel_step_external`` / ``lmsel_observe``, so that a
  firmware with the network can fall back to a heuristic chosen at run time
  (:class:`HeuristicSelector` is its twin);
* built in: an export with ``--selector NAME`` fixes ``LMSEL_SELECTOR`` in
  ``lmsel_config.h``, and ``lmsel_step`` / ``lmsel_observe`` with ``decide = NULL`` use it
  (:meth:`lmsel.exact.firmware.FirmwareModel.builtin_decide`).

Both decide through :func:`heuristic_accept`, the twin of the C's one function.

The random selector's coin: on the c engine (a simulated world around the firmware) it is the
landmark's reserved uniform ``world.decision_uniforms[id][0]``, the very coin of the research
engines, handed over as ``coins`` (one double per landmark index); on a robot ``coins`` is
NULL and the coin is the next draw of the selector's own generator, splitmix64 seeded by the
user (``lmsel_selector_init``'s seed; the built-in one starts from ``LMSEL_RANDOM_SEED`` at
``lmsel_init`` and ``lmsel_seed`` reseeds it). Either way the decision is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from lmsel.exact.status import Status

MASK64 = (1 << 64) - 1


class SelectorKind(IntEnum):
    """``LMSEL_SELECTOR_<NAME>``: what decides a first sighting (emitted into the C)."""

    EXTERNAL = 0  # nothing built in: every call needs a decide function
    NETWORK = 1  # the compressed d-3-1 network
    NONE = 2  # never accepts: dead reckoning
    M_FIRST = 3  # accepts every first sighting while a slot is free
    EQUIDISTANT = 4  # accepts once travelled >= n_integrated * spacing
    RANDOM = 5  # accepts with probability p (the coin below)


# The heuristics the firmware can ship, by their --policy name (lmsel.selectors.registry);
# "all" is m-first run with the capacity raised to N. Information gain is not among them: it
# needs the filter's full covariance per candidate, which the research engine computes.
FIRMWARE_HEURISTICS = {
    "none": SelectorKind.NONE,
    "all": SelectorKind.M_FIRST,
    "m-first": SelectorKind.M_FIRST,
    "equidistant": SelectorKind.EQUIDISTANT,
    "random": SelectorKind.RANDOM,
}


def not_on_firmware(engine: str, name: str) -> str:
    """The refusal of a selector ``name`` that --engine exact|c cannot run."""
    return (
        f"--engine {engine} runs the firmware, which takes a compressed or a k-NN policy or "
        f"the heuristics {', '.join(FIRMWARE_HEURISTICS)}; {name!r} is not among them (use "
        "--engine numpy)"
    )


HEURISTIC_KINDS = (
    SelectorKind.NONE,
    SelectorKind.M_FIRST,
    SelectorKind.EQUIDISTANT,
    SelectorKind.RANDOM,
)


def random_probability(capacity: int, expected_visible: float) -> float:
    """p = min(1, M / N_visible), in double (RandomSelector.reset's value)."""
    return min(1.0, capacity / float(expected_visible))


def route_spacing(selection_length: float, capacity: int) -> float:
    """Metres of selection route per slot, L / M (EquidistantSelector.reset's value)."""
    return selection_length / capacity


@dataclass(frozen=True)
class FirmwareHeuristic:
    """A firmware heuristic and its parameters: the export's compile-time choice in place of
    the network (FirmwareSpec.heuristic), or the ready-made selector an engine passes."""

    name: str  # its --policy name: none, all, m-first, equidistant, random
    spacing: float  # equidistant: route metres per slot (double; rounded once by the spec)
    probability: float  # random: min(1, M / N_visible)
    seed: int = 0  # random: the generator's start (built in: LMSEL_RANDOM_SEED)

    @property
    def kind(self) -> SelectorKind:
        return FIRMWARE_HEURISTICS[self.name]


def heuristic_of(config, task, selector, seed: int = 0) -> FirmwareHeuristic | None:
    """The firmware heuristic a research selector (lmsel.selectors.heuristics) is, with its
    parameters for ``config`` and ``task`` (which is M = N already for "all"); None for any
    other selector."""
    from lmsel.selectors import heuristics

    classes = (
        heuristics.NoneSelector, heuristics.MFirstSelector, heuristics.EquidistantSelector,
        heuristics.RandomSelector,
    )  # fmt: skip
    if not isinstance(selector, classes) or selector.name not in FIRMWARE_HEURISTICS:
        return None
    capacity = config.filter.capacity
    probability = 1.0
    if isinstance(selector, heuristics.RandomSelector):
        probability = random_probability(capacity, selector.expected_visible)
    spacing = route_spacing(task.first_leg_length, capacity)
    return FirmwareHeuristic(selector.name, spacing, probability, int(seed))


def splitmix64(state: int) -> tuple[int, int]:
    """One step of splitmix64: (the new state, the output)."""
    state = (state + 0x9E3779B97F4A7C15) & MASK64
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return state, z ^ (z >> 31)


def next_uniform(holder, num) -> np.generic:
    """The next U[0, 1) of ``holder.rng`` (advanced): the top 24 (float) or 53 (double) bits
    of a splitmix64 output times 2^-bits, exact in the scalar type."""
    holder.rng, z = splitmix64(holder.rng)
    bits = num.precision
    return num.T(z >> (64 - bits)) * num.T(2.0**-bits)


def heuristic_accept(kind, spacing, probability, holder, coins, model, landmark: int) -> bool:
    """Whether a heuristic of ``kind`` integrates ``landmark``; ``model`` is the firmware
    state (its ``travelled`` and ``n_landmarks``), ``holder.rng`` the generator, ``coins``
    the per-landmark coins or None."""
    num = model.num
    if kind == SelectorKind.M_FIRST:
        return True
    if kind == SelectorKind.EQUIDISTANT:
        return bool(model.travelled >= num.T(model.n_landmarks) * spacing)
    if kind == SelectorKind.RANDOM:
        u = num.T(coins[landmark]) if coins is not None else next_uniform(holder, num)
        return bool(probability >= num.one or u < probability)
    return False  # none, and any other kind: never


class HeuristicSelector:
    """``lmsel_selector`` with ``lmsel_decide_heuristic``: a ready-made external selector.

    ``state`` is the firmware whose ``travelled`` and ``n_landmarks`` equidistant reads;
    ``coins`` (one value per landmark index) replaces the generator when set."""

    def __init__(self, kind, state, spacing, probability, seed: int, coins=None):
        num = state.num
        self.kind = SelectorKind(kind)
        self.state = state
        self.num = num
        self.spacing = num.round(spacing)
        self.probability = num.round(probability)
        self.rng = int(seed) & MASK64
        self.coins = coins

    @staticmethod
    def init_status(kind, state) -> Status:
        """lmsel_selector_init's refusals: an unknown kind, or no state to read."""
        if kind not in [int(k) for k in HEURISTIC_KINDS]:
            return Status.ERR_ID
        if state is None:
            return Status.ERR_NULL
        return Status.OK

    def decide(self, landmark: int, features=None) -> bool:
        """lmsel_decide_heuristic(user, landmark, features): the features are not read."""
        return heuristic_accept(
            self.kind, self.spacing, self.probability, self, self.coins, self.state, landmark
        )
