r"""The feature registry: every state feature of a landmark decision, declared once by name.

At a first sighting with range rho and bearing phi, from the pose estimate (x, y, theta), the
new landmark would sit at (paper eq. 8)

    l_new = (x + rho cos(phi + theta), y + rho sin(phi + theta)).

Each :class:`Feature` declares its definition, its normalisation bounds and how they scale
with the scenario, whether the firmware needs a logarithm for it, its value in the numpy
engine, and the names of its two firmware implementations: a function of
``lmsel.exact.features`` (the exact engine) and a Jinja macro of
``codegen/templates/c/features.c.j2`` (the C). A feature set is a tuple of names
(:data:`FEATURE_SETS`); policy files, the firmware spec, the templates, the plots, the
reproduction and the command line read names, never positions.

Adding a feature: one :class:`Feature` entry here (and its place in a set), one function in
``lmsel/exact/features.py``, one macro in ``codegen/templates/c/features.c.j2``;
``tests/test_feature_registry.py`` checks that the three agree.

The paper's five features (sec. 5.2), in its order:

======  =================================================  ====================================
name    value                                              bounds [low, high]
======  =================================================  ====================================
d_est   |subgoal - (x, y)| (eq. 9)                         [0, L], L = length of the leg on
                                                           which selection is allowed
m       integrated landmarks / capacity, m/M (eq. 10,      [0, 1]
        as a share so that policies generalise, 5.3)
phi     bearing to the new landmark                        [-pi, pi]
d_l     distance from l_new to the closest integrated      [0, 2 r_max], r_max the sensor reach
        landmark (eq. 11); the top of its bounds while     (two landmarks seen from one pose are
        none is integrated yet ("nothing near")            at most 2 r_max apart)
H       pose entropy ln sqrt((2 pi e)^3 |Sigma_pp|)        [H(0.01 m, 0.01 m, 0.005 rad),
        (eq. 12)                                           H(5 m, 5 m, 0.5 rad)]
======  =================================================  ====================================

Beyond the paper, for the replacement decision (issue 17):

======  =================================================  ====================================
b_max   max over integrated landmarks of how far the       [-2 r_max, L]
        estimate lies behind the robot along the
        direction to the subgoal; -2 r_max while none is
        integrated
======  =================================================  ====================================

Beyond the paper, the strongest baseline's score as a feature (issue 15; numpy engine only):

======  =================================================  ====================================
g_ant   the anticipatory selector's look-ahead gain        [0, 16] nats (the top of the
        logdet(Omega_0 + Delta_j) - logdet(Omega_0) over   anticipatory threshold grid)
        H = 16 predicted steps
        (:func:`lmsel.selectors.anticipatory.gain_feature`)
======  =================================================  ====================================

Values outside the bounds are clipped. Bounds that scale with the scenario (L, r_max) let a
policy trained in one arena act sensibly in another; the bounds actually used are recorded in
every policy file. This module is a foundation (layer 0): it reads the decision context, the
configuration and the task by their attributes only.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache

import numpy as np

from lmsel.errors import ConfigError
from lmsel.io import finite_number

# Feature bounds a file may hold (FeatureSpec.from_dict): half the largest float32, so that a
# span is a float32 too, and spans of at least the smallest normal float32
BOUND_LIMIT = float(np.finfo(np.float32).max) / 2
SPAN_MINIMUM = float(np.finfo(np.float32).tiny)
HALF_LOG_2PI_E_CUBED = 1.5 * math.log(2.0 * math.pi * math.e)


def entropy_of_stds(std_x: float, std_y: float, std_theta: float) -> float:
    """H of a diagonal pose covariance with these standard deviations."""
    return HALF_LOG_2PI_E_CUBED + math.log(std_x * std_y * std_theta)


ENTROPY_BOUNDS = (entropy_of_stds(0.01, 0.01, 0.005), entropy_of_stds(5.0, 5.0, 0.5))


class Sighting:
    """What a feature may read at a first sighting, in the numpy engine: the decision
    context, the pose estimate as Python floats, the feature's own bounds, and the
    scenario's configuration (None in a spec read from a file and not yet bound to one)."""

    __slots__ = ("config", "context", "high", "low", "theta", "x", "y")

    def __init__(self, context, config=None):
        self.context, self.config = context, config
        mean = context.estimator.mean
        self.x, self.y, self.theta = float(mean[0]), float(mean[1]), float(mean[2])
        self.low = self.high = 0.0


def _d_est(s: Sighting) -> float:
    return math.hypot(s.context.subgoal[0] - s.x, s.context.subgoal[1] - s.y)


def _m(s: Sighting) -> float:
    estimator = s.context.estimator
    return estimator.n_landmarks / estimator.capacity


def _phi(s: Sighting) -> float:
    return s.context.bearing


def _d_l(s: Sighting) -> float:
    context, estimator = s.context, s.context.estimator
    if not estimator.n_landmarks:
        return s.high
    direction = context.bearing + s.theta
    new_x = s.x + context.range * math.cos(direction)
    new_y = s.y + context.range * math.sin(direction)
    positions = estimator.landmark_positions()
    return float(np.min(np.hypot(positions[:, 0] - new_x, positions[:, 1] - new_y)))


def _entropy(s: Sighting) -> float:
    return s.context.estimator.pose_entropy()


def distance_behind(x: float, y: float, subgoal, positions: np.ndarray) -> np.ndarray:
    """m, per landmark position: how far it lies behind (x, y) along the direction to the
    subgoal (negative: ahead); zeros when the position is the subgoal (no direction)."""
    gx, gy = subgoal
    norm = math.hypot(gx - x, gy - y)
    if norm == 0.0:
        return np.zeros(positions.shape[0])
    ux, uy = (gx - x) / norm, (gy - y) / norm
    return -((positions[:, 0] - x) * ux + (positions[:, 1] - y) * uy)


def _b_max(s: Sighting) -> float:
    estimator = s.context.estimator
    if not estimator.n_landmarks:
        return s.low
    behind = distance_behind(s.x, s.y, s.context.subgoal, estimator.landmark_positions())
    return float(np.max(behind))


@dataclass(frozen=True)
class Feature:
    """One state feature, declared once.

    ``value`` is a function of a :class:`Sighting`, or the "module:function" name of one in a
    higher layer (as ``exact`` and ``c`` name theirs), imported at the first decision.
    ``bounds(config, task)`` gives (low, high) for a scenario. ``bounds_from_scenario``: the
    firmware requires a policy's bounds to equal the scenario's (they depend on the sensor or
    are constants, not the policy's own choice of scaling). ``needs_log``: the firmware must
    carry its own logarithm. ``exact`` and ``c`` name the implementations: a function in
    ``lmsel.exact.features`` and a macro in ``codegen/templates/c/features.c.j2``.
    """

    name: str
    definition: str
    value: Callable[[Sighting], float] | str
    bounds: Callable[[object, object], tuple[float, float]]
    bounds_from_scenario: bool
    needs_log: bool
    exact: str
    c: str

    def compute(self, sighting: Sighting) -> float:
        """The feature's numpy value at a sighting."""
        value = self.value if callable(self.value) else _imported(self.value)
        return value(sighting)


@cache
def _imported(path: str) -> Callable[[Sighting], float]:
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


# The anticipatory score's horizon as a feature: what the anticipatory baseline's tuning chose
# on calibration episodes at N = 50, M = 10 in the reduced reproduction (H = 16, before its
# grid was widened to 32); the bounds' top is that grid's largest threshold.
GAIN_HORIZON = 16
GAIN_BOUNDS = (0.0, 16.0)

FEATURES: dict[str, Feature] = {
    f.name: f
    for f in (
        Feature(
            "d_est", "distance from the pose estimate to the subgoal (eq. 9)", _d_est,
            lambda config, task: (0.0, task.first_leg_length), False, False, "d_est", "d_est",
        ),
        Feature(
            "m", "share of the capacity in use, m/M (eq. 10)", _m,
            lambda config, task: (0.0, 1.0), False, False, "m", "m",
        ),
        Feature(
            "phi", "bearing to the new landmark", _phi,
            lambda config, task: (-math.pi, math.pi), False, False, "phi", "phi",
        ),
        Feature(
            "d_l", "distance from the new landmark to the closest integrated one (eq. 11)", _d_l,
            lambda config, task: (0.0, 2.0 * config.sensor.max_range), True, False, "d_l", "d_l",
        ),
        Feature(
            "H", "pose entropy ln sqrt((2 pi e)^3 |Sigma_pp|) (eq. 12)", _entropy,
            lambda config, task: ENTROPY_BOUNDS, True, True, "entropy", "entropy",
        ),
        Feature(
            "b_max", "how far the integrated landmark farthest behind the robot along the "
            "route lies behind it (the evict-behind candidate); the bottom of its bounds while "
            "none is integrated", _b_max,
            lambda config, task: (-2.0 * config.sensor.max_range, task.first_leg_length),
            False, False, "b_max", "b_max",
        ),
        Feature(
            "g_ant", f"anticipated information gain over H = {GAIN_HORIZON} predicted steps "
            "(the anticipatory baseline's score), numpy engine only",
            "lmsel.selectors.anticipatory:gain_feature",
            lambda config, task: GAIN_BOUNDS, True, False, "", "",
        ),
    )
}  # fmt: skip

# The state of a replacement decision (issue 17): a learned replacing policy asks, in a full
# filter, whether to evict the landmark farthest behind (b_max's) for the new one; m is 1
# there, so it is left out.
REPLACEMENT_FEATURES: tuple[str, ...] = ("d_est", "phi", "d_l", "b_max")


def in_firmware(name: str) -> bool:
    """Whether the firmware computes a feature (an exact function and a C macro); a feature
    may be declared for the numpy engine first, with empty ``exact`` and ``c``."""
    return bool(FEATURES[name].exact)


# The sets by the name the configuration (learning.features) and the CLI use: the paper's
# three, and 4g (issue 15).
FEATURE_SETS: dict[int | str, tuple[str, ...]] = {
    2: ("d_est", "m"),
    4: ("d_est", "m", "phi", "d_l"),
    5: ("d_est", "m", "phi", "d_l", "H"),
    # issue 15: the 4-D set and the anticipatory baseline's score
    "4g": ("d_est", "m", "phi", "d_l", "g_ant"),
}


# The sets the paper compares in Fig. 3 (a set added later does not join that figure).
PAPER_SETS = (2, 4, 5)


def set_label(key) -> str:
    """How reports name a feature set: '4-D' for the set 4; a set named by a string keeps it."""
    if key not in FEATURE_SETS:
        raise ConfigError(f"features: no feature set {key!r}")
    return f"{key}-D" if isinstance(key, int) else str(key)


def _names_of(which) -> tuple[str, ...]:
    """A set's key, or a sequence of feature names, as the tuple of names."""
    if isinstance(which, (list, tuple)):
        names = tuple(which)
        unknown = [n for n in names if n not in FEATURES]
        if unknown or len(set(names)) != len(names) or not names:
            raise ConfigError(
                f"features: {list(names)!r} must be distinct names among {', '.join(FEATURES)}"
            )
        return names
    if which not in FEATURE_SETS:
        raise ConfigError(f"features: must be one of {tuple(FEATURE_SETS)}, got {which!r}")
    return FEATURE_SETS[which]


@dataclass(frozen=True)
class FeatureSpec:
    """Which features, by name, and the bounds that map each to [0, 1]."""

    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    # the scenario a feature such as g_ant reads (robot, controller, sensor); not part of the
    # spec's identity, nor of its file form
    config: object = field(default=None, compare=False, repr=False)

    @property
    def count(self) -> int:
        return len(self.names)

    @property
    def features(self) -> tuple[Feature, ...]:
        return tuple(FEATURES[n] for n in self.names)

    @property
    def needs_log(self) -> bool:
        return any(f.needs_log for f in self.features)

    def index(self, name: str) -> int | None:
        """The position of a feature in this set, or None if the set lacks it."""
        return self.names.index(name) if name in self.names else None

    @classmethod
    def for_scenario(cls, which, config, task) -> FeatureSpec:
        """The bounds of a set (its key, or its names) in a scenario."""
        names = _names_of(which)
        bounds = [FEATURES[n].bounds(config, task) for n in names]
        return cls(names, tuple(lo for lo, _ in bounds), tuple(hi for _, hi in bounds), config)

    @classmethod
    def from_dict(cls, data) -> FeatureSpec:
        """The inverse of :meth:`to_dict`, for files; ValueError names what is wrong."""
        if not isinstance(data, dict):
            raise ValueError("'features' must be a table of count, names, low and high")
        names, count = data.get("names"), data.get("count")
        if (
            not isinstance(names, list)
            or not names
            or not all(isinstance(n, str) and n in FEATURES for n in names)
            or len(set(names)) != len(names)
        ):
            raise ValueError(f"'features.names' must be distinct names among {list(FEATURES)}")
        if type(count) is not int or count != len(names):  # not 4.0, not true
            raise ValueError(f"'features.count' must be {len(names)}, the number of names")
        low, high = data.get("low"), data.get("high")
        if (
            not isinstance(low, list)
            or not isinstance(high, list)
            or len(low) != count
            or len(high) != count
            or not all(finite_number(v) for v in low + high)
        ):
            raise ValueError(f"feature bounds must be {count} finite low and high values")
        low, high = tuple(map(float, low)), tuple(map(float, high))
        for name, lo, hi in zip(names, low, high, strict=True):
            # the firmware normalises in float too: bounds and spans it can hold, whose
            # reciprocal is finite
            if not (max(abs(lo), abs(hi)) <= BOUND_LIMIT and hi - lo >= SPAN_MINIMUM):
                raise ValueError(
                    f"feature bounds of {name!r} must be within +-{BOUND_LIMIT:.3g} and "
                    f"high - low >= {SPAN_MINIMUM:.3g}, got [{lo!r}, {hi!r}]"
                )
        return cls(tuple(names), low, high)

    def to_dict(self) -> dict:
        return {
            "count": self.count,
            "names": list(self.names),
            "low": list(self.low),
            "high": list(self.high),
        }

    def raw(self, context) -> list[float]:
        """The un-normalised feature values."""
        sighting = Sighting(context, self.config)
        values = []
        for feature, low, high in zip(self.features, self.low, self.high, strict=True):
            sighting.low, sighting.high = low, high
            values.append(feature.compute(sighting))
        return values

    def __post_init__(self):
        # Built once: normalise runs at every decision.
        low = np.asarray(self.low, dtype=float)
        object.__setattr__(self, "_low", low)
        object.__setattr__(self, "_span", np.asarray(self.high, dtype=float) - low)

    def normalise(self, values) -> np.ndarray:
        return np.clip((np.asarray(values, dtype=float) - self._low) / self._span, 0.0, 1.0)

    def __call__(self, context) -> np.ndarray:
        """The normalised feature vector, shape (count,)."""
        return self.normalise(self.raw(context))
