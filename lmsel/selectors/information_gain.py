"""A stronger baseline than the paper's: accept landmarks that promise to shrink the pose
entropy.

At a first sighting, on a copy of the filter: integrate the landmark from its observation,
move one control period straight ahead at the current speed (v = travelled pace, w = 0), and
re-observe it at its predicted range and bearing. The predicted information gain is

    gain = H(pose | predict, without the landmark) - H(pose | predict, then re-observe it),

the entropy (eq. 12) that one re-observation of this landmark removes after a step of motion.
Landmarks whose gain exceeds a threshold are accepted. The threshold is calibrated on
calibration seeds (never evaluation seeds) by bisection, so that on average M landmarks per
episode would be accepted if the filter had room for all of them
(:func:`lmsel.selectors.calibration.information_gain_threshold`).
"""

from __future__ import annotations

import math

import numpy as np

from lmsel.slam import models
from lmsel.tasks import DecisionContext, EpisodeInfo


def predicted_gain(context: DecisionContext, speed: float, dt: float) -> float:
    """The pose entropy one re-observation of the new landmark removes after one step."""
    look_ahead = context.estimator.copy()
    look_ahead.add_landmark(context.landmark_id, context.range, context.bearing)
    look_ahead.predict(speed, 0.0, dt)
    before = look_ahead.pose_entropy()
    n = look_ahead.dim
    state = look_ahead.mean[[0, 1, 2, n - 2, n - 1]][None, :]
    predicted = models.range_bearing(state, 1)[0]
    look_ahead.update(np.array([context.landmark_id]), predicted[:1], predicted[1:])
    return before - look_ahead.pose_entropy()


class InformationGainSelector:
    name = "information-gain"

    def __init__(self, threshold: float, speed: float, dt: float):
        if not math.isfinite(threshold):
            raise ValueError(f"threshold must be finite, got {threshold!r}")
        self.threshold, self.speed, self.dt = float(threshold), float(speed), float(dt)

    def reset(self, info: EpisodeInfo) -> None:
        pass

    def decide(self, context: DecisionContext) -> bool:
        return predicted_gain(context, self.speed, self.dt) > self.threshold
