"""Baselines that replace landmarks (issue 17, item 4): M-first while a slot is free, and in
a full filter a fixed rule that names an eviction candidate and a threshold that says whether
it goes.

* ``evict-oldest``: the candidate is the integrated landmark observed least recently; it is
  evicted when it has not been observed for at least ``stale`` steps;
* ``evict-behind``: the candidate is the one farthest behind the robot along the route (its
  estimate projected on the direction from the estimated position to the current subgoal);
  evicted when it is more than ``behind`` metres behind;
* ``evict-quality``: a ROVIO-like track quality per integrated landmark, 1 when integrated;
  at each set of observations, every landmark the estimate predicts visible (within the
  sensor's reach and field of view) moves by ``QUALITY_RATE`` towards 1 if it is observed
  and towards 0 if not. The candidate is the lowest quality, evicted below ``threshold``.
  (ROVIO also charges a failed innovation gate; the filter does not report which observation
  the gate refused, and the simulation's gate is off, so here only the missed predictions
  count.)

Each threshold is tuned on calibration episodes (:mod:`lmsel.selectors.tuning`); every grid
holds a value at which the rule never evicts, so tuning can fall back to M-first. The rules
run on the numpy engine (the episode loop in :mod:`lmsel.tasks.episode` does the eviction).
"""

from __future__ import annotations

import math

import numpy as np

from lmsel.features import distance_behind
from lmsel.selectors.tuning import Parameter
from lmsel.tasks.selection import DecisionContext, EpisodeInfo, Evict

EVICT_OLDEST_PARAMETERS = {
    # steps unobserved (0.5 s each); 10**6 (longer than any episode): no eviction
    "stale": Parameter("stale", int, 1, 10**6, (4, 10, 20, 40, 10**6)),
}
EVICT_BEHIND_PARAMETERS = {
    # metres behind along the route; 1e6 (beyond any map): no eviction
    "behind": Parameter("behind", float, -1e6, 1e6, (0.0, 4.0, 8.0, 16.0, 1e6)),
}
EVICT_QUALITY_PARAMETERS = {
    # quality below which the worst landmark goes; 0: no eviction (quality stays > 0)
    "threshold": Parameter("threshold", float, 0.0, 1.0, (0.0, 0.3, 0.6, 0.8, 0.95)),
}
QUALITY_RATE = 0.25  # how far one predicted sighting moves a landmark's quality


class _Replacing:
    """M-first with a free slot; in a full filter, evict the candidate when it qualifies."""

    replaces = True
    name = ""

    def reset(self, info: EpisodeInfo) -> None:
        self.n_ids = info.n_landmarks

    def observed(self, step: int, ids: np.ndarray, estimator) -> None:
        pass

    def decide(self, context: DecisionContext):
        if not context.estimator.is_full:
            return True
        landmark = self.candidate(context)
        return Evict(landmark) if landmark is not None else False

    def candidate(self, context: DecisionContext) -> int | None:
        raise NotImplementedError


class EvictOldestSelector(_Replacing):
    """Evict the least recently observed landmark once unobserved for ``stale`` steps."""

    name = "evict-oldest"

    def __init__(self, stale: int):
        if not stale >= 1:
            raise ValueError(f"stale must be >= 1, got {stale!r}")
        self.stale = stale

    def reset(self, info: EpisodeInfo) -> None:
        super().reset(info)
        self.last_seen = np.zeros(info.n_landmarks, dtype=np.int64)

    def observed(self, step: int, ids: np.ndarray, estimator) -> None:
        self.last_seen[ids] = step

    def candidate(self, context: DecisionContext) -> int | None:
        integrated = np.asarray(context.estimator.slot_ids)
        seen = self.last_seen[integrated]
        oldest = int(np.argmin(seen))  # the first slot on a tie: the earliest integrated
        if context.step - seen[oldest] >= self.stale:
            return int(integrated[oldest])
        return None


def behind_of(context: DecisionContext) -> np.ndarray:
    """m, per integrated landmark: how far its estimate lies behind the estimated position
    along the direction to the current subgoal (negative: ahead)."""
    x, y = context.estimator.mean[:2]
    positions = context.estimator.landmark_positions()
    return distance_behind(float(x), float(y), context.subgoal, positions)


class EvictBehindSelector(_Replacing):
    """Evict the landmark farthest behind along the route once more than ``behind`` m."""

    name = "evict-behind"

    def __init__(self, behind: float):
        if not math.isfinite(behind):
            raise ValueError(f"behind must be finite, got {behind!r}")
        self.behind = float(behind)

    def candidate(self, context: DecisionContext) -> int | None:
        behind = behind_of(context)
        farthest = int(np.argmax(behind))
        if behind[farthest] > self.behind:
            return int(context.estimator.slot_ids[farthest])
        return None


class EvictQualitySelector(_Replacing):
    """Evict the landmark of lowest track quality once below ``threshold``."""

    name = "evict-quality"

    def __init__(self, threshold: float, max_range: float, fov: float):
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must be in [0, 1], got {threshold!r}")
        self.threshold = float(threshold)
        self.max_range, self.half_fov = float(max_range), 0.5 * float(fov)

    def reset(self, info: EpisodeInfo) -> None:
        super().reset(info)
        self.quality: dict[int, float] = {}

    def observed(self, step: int, ids: np.ndarray, estimator) -> None:
        integrated = estimator.slot_ids
        self.quality = {i: self.quality.get(i, 1.0) for i in integrated}  # new ones start at 1
        if not integrated:
            return
        x, y, theta = estimator.mean[:3]
        d = estimator.landmark_positions() - (x, y)
        bearing = np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - theta)))
        visible = (np.hypot(d[:, 0], d[:, 1]) <= self.max_range) & (
            np.abs(bearing) <= self.half_fov
        )
        seen = set(int(i) for i in ids)
        for slot in np.flatnonzero(visible):
            landmark = integrated[slot]
            target = 1.0 if landmark in seen else 0.0
            self.quality[landmark] += QUALITY_RATE * (target - self.quality[landmark])

    def candidate(self, context: DecisionContext) -> int | None:
        integrated = context.estimator.slot_ids
        quality = [self.quality.get(i, 1.0) for i in integrated]
        worst = int(np.argmin(quality))
        if quality[worst] < self.threshold:
            return int(integrated[worst])
        return None
