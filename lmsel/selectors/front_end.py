"""Two practitioners' rules from visual-inertial front ends, as selectors.

* ``spread``: accept a landmark when its initial position estimate lies farther than delta
  from every integrated landmark's estimate (the penalty distance of ROVIO's candidate
  selection: landmarks spread over the scene constrain the pose in more directions);
* ``track-length``: admit a landmark only once it was seen in k consecutive steps, and
  initialise it from the k-th observation (OpenVINS' ``max_clone_size``, VINS-Mono's track
  counts: a landmark that stays in view is worth a slot). The episode loop does the waiting
  (:class:`lmsel.tasks.episode.SightingStreaks`); the selector then accepts, as M-first does.

delta and k are tuned on calibration episodes (:mod:`lmsel.selectors.tuning`).
"""

from __future__ import annotations

import math

import numpy as np

from lmsel.selectors.tuning import Parameter
from lmsel.tasks.selection import DecisionContext, EpisodeInfo

SPREAD_PARAMETERS = {
    # 0 is M-first (every distance exceeds 0), so tuning can fall back to it; the grid goes
    # past the sensor's default reach (12 m), because a reduced reproduction's tuning chose
    # its old edge, 8 m, in every scenario
    "delta": Parameter(
        "delta", float, 0.0, 1e6, (0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0, 16.0)
    ),
}
TRACK_LENGTH_PARAMETERS = {
    # 1 is M-first; at 0.5 s per step 12 is six seconds in view
    "k": Parameter("k", int, 1, 10_000, (1, 2, 3, 4, 6, 8, 12)),
}


def candidate_position(context: DecisionContext) -> np.ndarray:
    """The new landmark's position as the filter would initialise it: the estimated pose
    plus the measured range along the measured bearing."""
    x, y, theta = context.estimator.mean[:3]
    direction = theta + context.bearing
    reach = context.range
    return np.array([x + reach * math.cos(direction), y + reach * math.sin(direction)])


def nearest_integrated(context: DecisionContext) -> float:
    """m, from the new landmark's initial estimate to the nearest integrated one (inf if none)."""
    positions = context.estimator.landmark_positions()
    if not positions.size:
        return math.inf
    return float(np.hypot(*(positions - candidate_position(context)).T).min())


class SpreadSelector:
    """Accept when the nearest integrated landmark is farther than ``delta`` metres."""

    name = "spread"

    def __init__(self, delta: float):
        if not (math.isfinite(delta) and delta >= 0):
            raise ValueError(f"delta must be finite and >= 0, got {delta!r}")
        self.delta = float(delta)

    def reset(self, info: EpisodeInfo) -> None:
        pass

    def decide(self, context: DecisionContext) -> bool:
        return nearest_integrated(context) > self.delta


class TrackLengthSelector:
    """Accept every landmark the loop offers: at its ``k``-th consecutive sighting."""

    name = "track-length"

    def __init__(self, k: int):
        if not (isinstance(k, int) and k >= 1):
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        self.track_length = k

    def reset(self, info: EpisodeInfo) -> None:
        pass

    def decide(self, context: DecisionContext) -> bool:
        return True
