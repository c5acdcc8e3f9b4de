r"""The state features of a landmark decision (paper sec. 5.2), normalised to [0, 1].

At a first sighting with range rho and bearing phi, from the pose estimate (x, y, theta), the
new landmark would sit at (eq. 8)

    l_new = (x + rho cos(phi + theta), y + rho sin(phi + theta)).

The five features, in the paper's order, and their normalisation bounds:

======  =================================================  ====================================
name    value                                              bounds [low, high]
======  =================================================  ====================================
d_est   |subgoal - (x, y)| (eq. 9)                         [0, L], L = length of the leg on
                                                           which selection is allowed
m       integrated landmarks / capacity, m/M (eq. 10,      [0, 1]
        as a share so that policies generalise, 5.3)
phi     bearing to the new landmark                        [-pi, pi]
d_l     distance from l_new to the closest integrated      [0, 2 r_max], r_max the sensor reach
        landmark (eq. 11); 2 r_max while none is           (two landmarks seen from one pose are
        integrated yet ("nothing near")                    at most 2 r_max apart)
H       pose entropy ln sqrt((2 pi e)^3 |Sigma_pp|)        [H(0.01 m, 0.01 m, 0.005 rad),
        (eq. 12)                                           H(5 m, 5 m, 0.5 rad)]
======  =================================================  ====================================

Values outside the bounds are clipped. The 2-D set is (d_est, m), 4-D adds (phi, d_l), 5-D
adds H. Bounds that scale with the scenario (L, r_max) let a policy trained in one arena act
sensibly in another; the bounds actually used are recorded in every policy file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmsel.config import FEATURE_SETS, Config
from lmsel.errors import ConfigError
from lmsel.tasks import DecisionContext, Task

FEATURE_NAMES = ("d_est", "m", "phi", "d_l", "H")
HALF_LOG_2PI_E_CUBED = 1.5 * math.log(2.0 * math.pi * math.e)


def entropy_of_stds(std_x: float, std_y: float, std_theta: float) -> float:
    """H of a diagonal pose covariance with these standard deviations."""
    return HALF_LOG_2PI_E_CUBED + math.log(std_x * std_y * std_theta)


ENTROPY_BOUNDS = (entropy_of_stds(0.01, 0.01, 0.005), entropy_of_stds(5.0, 5.0, 0.5))


@dataclass(frozen=True)
class FeatureSpec:
    """Which features, and the bounds that map each to [0, 1]."""

    count: int
    low: tuple[float, ...]
    high: tuple[float, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return FEATURE_NAMES[: self.count]

    @classmethod
    def for_scenario(cls, count: int, config: Config, task: Task) -> FeatureSpec:
        if count not in FEATURE_SETS:
            raise ConfigError(f"features: must be one of {FEATURE_SETS}, got {count!r}")
        low = (0.0, 0.0, -math.pi, 0.0, ENTROPY_BOUNDS[0])
        high = (
            task.first_leg_length,
            1.0,
            math.pi,
            2.0 * config.sensor.max_range,
            ENTROPY_BOUNDS[1],
        )
        return cls(count, low[:count], high[:count])

    @classmethod
    def from_dict(cls, data) -> FeatureSpec:
        """The inverse of :meth:`to_dict`, for files; ValueError names what is wrong."""
        if not isinstance(data, dict) or data.get("count") not in FEATURE_SETS:
            raise ValueError(f"'features' must name a count in {FEATURE_SETS}")
        count = data["count"]
        low, high = data.get("low"), data.get("high")
        if (
            not isinstance(low, list)
            or not isinstance(high, list)
            or len(low) != count
            or len(high) != count
            or data.get("names") != list(FEATURE_NAMES[:count])
            or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in low + high)
        ):
            raise ValueError(f"feature bounds must be {count} finite low and high values")
        return cls(count, tuple(map(float, low)), tuple(map(float, high)))

    def to_dict(self) -> dict:
        return {
            "count": self.count,
            "names": list(self.names),
            "low": list(self.low),
            "high": list(self.high),
        }

    def raw(self, context: DecisionContext) -> list[float]:
        """The un-normalised feature values."""
        estimator = context.estimator
        mean = estimator.mean
        x, y, theta = float(mean[0]), float(mean[1]), float(mean[2])
        values = [
            math.hypot(context.subgoal[0] - x, context.subgoal[1] - y),
            estimator.n_landmarks / estimator.capacity,
        ]
        if self.count >= 4:
            direction = context.bearing + theta
            new_x = x + context.range * math.cos(direction)
            new_y = y + context.range * math.sin(direction)
            if estimator.n_landmarks:
                positions = estimator.landmark_positions()
                nearest = float(np.min(np.hypot(positions[:, 0] - new_x, positions[:, 1] - new_y)))
            else:
                nearest = self.high[3]
            values += [context.bearing, nearest]
        if self.count == 5:
            values.append(estimator.pose_entropy())
        return values

    def __post_init__(self):
        # Built once: normalise runs at every decision.
        low = np.asarray(self.low, dtype=float)
        object.__setattr__(self, "_low", low)
        object.__setattr__(self, "_span", np.asarray(self.high, dtype=float) - low)

    def normalise(self, values) -> np.ndarray:
        return np.clip((np.asarray(values, dtype=float) - self._low) / self._span, 0.0, 1.0)

    def __call__(self, context: DecisionContext) -> np.ndarray:
        """The normalised feature vector, shape (count,)."""
        return self.normalise(self.raw(context))
