"""Hand-made selection policies: the baselines a learned policy has to beat."""

from __future__ import annotations

from lmsel.tasks.selection import DecisionContext, EpisodeInfo


class NoneSelector:
    """Never integrate: dead reckoning only."""

    name = "none"

    def reset(self, info: EpisodeInfo) -> None:
        pass

    def decide(self, context: DecisionContext) -> bool:
        return False


class MFirstSelector:
    """Integrate the first M landmarks seen (the episode loop stops asking once full)."""

    name = "m-first"

    def reset(self, info: EpisodeInfo) -> None:
        pass

    def decide(self, context: DecisionContext) -> bool:
        return True


class AllSelector(MFirstSelector):
    """Integrate every landmark; evaluated with the capacity raised to N (M = N)."""

    name = "all"
    full_capacity = True


class EquidistantSelector:
    """Spread the M slots evenly along the route: the j-th landmark (j = 0..M-1) may be
    integrated once the robot has travelled j L / M metres, L the selection route length.

    A slot not used on time stays available, so a stretch without landmarks is caught up.
    """

    name = "equidistant"

    def reset(self, info: EpisodeInfo) -> None:
        self._spacing = info.selection_length / info.capacity

    def decide(self, context: DecisionContext) -> bool:
        return context.travelled >= context.n_integrated * self._spacing


class RandomSelector:
    """Accept with probability M / N_visible, N_visible the expected number of landmarks
    first seen while selection is allowed (estimated by :mod:`lmsel.selectors.calibration`).
    Uses the landmark's reserved uniform draw, so the coin is shared across policies."""

    name = "random"

    def __init__(self, expected_visible: float):
        if not expected_visible > 0:
            raise ValueError(f"expected_visible must be > 0, got {expected_visible!r}")
        self.expected_visible = float(expected_visible)

    def reset(self, info: EpisodeInfo) -> None:
        self._probability = min(1.0, info.capacity / self.expected_visible)

    def decide(self, context: DecisionContext) -> bool:
        return bool(context.uniforms[0] < self._probability)
