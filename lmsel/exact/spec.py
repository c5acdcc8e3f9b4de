"""One firmware configuration: every constant the generated C and its Python model share.

A :class:`FirmwareSpec` is built from a :class:`~lmsel.config.Config`, a task, a compressed
policy (or a feature spec alone, for an external selector) and the scalar type. Each real
constant is computed once in double from the configuration and rounded once to the scalar
type; the Python model computes with exactly these values and the code generator emits them
as exact hex literals, so the two cannot drift apart.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

from lmsel import __version__
from lmsel.compression.network import parameter_count
from lmsel.config import NOISE_PERIOD, REPLACEMENT, Config, FilterConfig, LearningConfig
from lmsel.engines import SCALARS
from lmsel.errors import UserError
from lmsel.exact.numerics import Numerics, numerics
from lmsel.exact.selectors import FirmwareHeuristic, SelectorKind
from lmsel.features import HALF_LOG_2PI_E_CUBED, FeatureSpec, in_firmware
from lmsel.tasks import Task

# Bumped whenever the C API or the state layout changes; Python refuses a library that reports
# another version.
FORMAT_VERSION = 1


# The largest sizes the generated C's types hold (identities as int16_t; the packed index
# i (i + 1) / 2 + j of a 3 + 2M state in int32_t).
MAX_IDS = 32767
MAX_CAPACITY = 16383


class ExportError(UserError):
    """A firmware request that cannot be honoured (inconsistent policy and configuration)."""


# The replacement proposers the firmware implements (learning.replacement's values but "none")
FIRMWARE_PROPOSERS = tuple(name for name in REPLACEMENT if name != "none")


@dataclass(frozen=True)
class FirmwareReplacement:
    """The replacement decision built into a firmware (issue 17). In a full filter, while
    selection is allowed and the built-in selector decides, the proposer names the candidate
    (``"behind"``: the integrated landmark farthest behind along the direction to the goal,
    ``FirmwareModel.farthest_behind``) and a second d-3-1 network over ``features`` decides:
    >= 1/2 forgets the candidate and integrates the new landmark, else the new one is
    rejected."""

    proposer: str
    features: FeatureSpec
    theta: tuple[float, ...]


@dataclass(frozen=True)
class FirmwareSpec:
    scalar: str  # "float" or "double"
    config: Config
    task: Task
    features: FeatureSpec
    theta: tuple[float, ...] | None  # the d-3-1 network, or None for an external selector
    policy_name: str
    # Sensor identity of each landmark index (entry i is the marker id of landmark i), or None
    # when the sensor reports the indices 0..N-1 themselves; lmsel_landmark_index inverts it.
    id_map: tuple[int, ...] | None = None
    # A heuristic built in instead of the network (export --selector), or None.
    heuristic: FirmwareHeuristic | None = None
    # The built-in replacement decision beside the network, or None (accept-only).
    replacement: FirmwareReplacement | None = None
    # Host builds of the parameter search only (lmsel.native.search_runner), never exported:
    # the network's tables are variables set at run time, so one build serves every
    # candidate. theta is then a placeholder.
    runtime_network: bool = False

    # -- sizes -----------------------------------------------------------------------------

    @property
    def numerics(self) -> Numerics:
        return numerics(self.scalar)

    @property
    def capacity(self) -> int:
        return self.config.filter.capacity

    @property
    def state_dim(self) -> int:
        return 3 + 2 * self.capacity

    @property
    def packed_size(self) -> int:
        return self.state_dim * (self.state_dim + 1) // 2

    @property
    def slot_dtype(self) -> np.dtype:
        """The identity table's entries: a slot index or a negative marker; int8 fits M <= 127."""
        return np.dtype(np.int8 if self.capacity <= 127 else np.int16)

    @property
    def n_ids(self) -> int:
        return self.config.world.n_landmarks

    @property
    def update_batch(self) -> int:
        return self.config.filter.update_batch

    @property
    def max_sub_dim(self) -> int:
        return 3 + 2 * self.update_batch

    @property
    def feature_count(self) -> int:
        return self.features.count

    @property
    def has_network(self) -> bool:
        return self.theta is not None

    @property
    def replaces(self) -> bool:
        """Whether the built-in selector may evict a landmark for a new one (issue 17)."""
        return self.replacement is not None

    @property
    def replace_feature_count(self) -> int:
        return self.replacement.features.count if self.replacement is not None else 0

    @property
    def selector_kind(self) -> SelectorKind:
        """What lmsel_step decides with (LMSEL_SELECTOR)."""
        if self.heuristic is not None:
            return self.heuristic.kind
        return SelectorKind.NETWORK if self.has_network else SelectorKind.EXTERNAL

    @property
    def has_builtin(self) -> bool:
        """Whether lmsel_step / lmsel_observe decide without a decide function."""
        return self.selector_kind != SelectorKind.EXTERNAL

    @property
    def has_builtin_rng(self) -> bool:
        """Whether the state holds the built-in random selector's generator."""
        return self.selector_kind == SelectorKind.RANDOM

    @property
    def has_gate(self) -> bool:
        return self.config.filter.gate_probability > 0

    @property
    def has_robust(self) -> bool:
        """Whether the update inflates the noise of distant observations (Huber)."""
        return self.config.filter.robust_probability > 0

    @property
    def has_init_noise_scale(self) -> bool:
        """Whether a landmark is placed with other noise than the update's (a scale != 1)."""
        return self.config.filter.init_noise_scale != 1.0

    @property
    def has_landmark_noise(self) -> bool:
        """Whether the prediction adds a random walk to every landmark (filter.landmark_noise)."""
        return self.config.filter.landmark_noise > 0

    @property
    def uses_log(self) -> bool:
        replace_log = self.replacement is not None and self.replacement.features.needs_log
        return self.features.needs_log or replace_log

    # -- constants, in the scalar type -----------------------------------------------------

    def constants(self) -> dict[str, np.generic]:
        """Every real constant by its C name (without the LMSEL_ prefix)."""
        r = self.numerics.round
        c = self.config
        f, robot, sensor, gains = c.filter, c.robot, c.sensor, c.controller
        spread = f.sigma_spread
        (ax, ay), (bx, by) = c.world.start, c.world.goal
        scale_q, scale_r = f.process_noise_scale, f.observation_noise_scale
        out = {
            "DT": r(robot.dt),
            "NOISE_PERIOD": r(NOISE_PERIOD),
            "ROOT_C": r(math.sqrt(spread)),
            "INV_TWO_ROOT_C": r(1.0 / (2.0 * math.sqrt(spread))),
            "W_I": r(1.0 / (2.0 * spread)),
            "SPEED_NOISE": r(robot.speed_noise * scale_q),
            "TURN_NOISE_PER_METRE": r(robot.turn_noise_per_metre * scale_q),
            "TURN_NOISE": r(robot.turn_noise * scale_q),
            "RANGE_STD": r(sensor.range_noise * scale_r),
            "BEARING_STD": r(sensor.bearing_noise * scale_r),
            "RANGE_VAR": r((sensor.range_noise * scale_r) ** 2),
            "BEARING_VAR": r((sensor.bearing_noise * scale_r) ** 2),
            "MAX_RANGE": r(sensor.max_range),
            "INITIAL_X": r(ax),
            "INITIAL_Y": r(ay),
            "INITIAL_THETA": r(math.atan2(by - ay, bx - ax)),
            "INITIAL_POSITION_VAR": r(f.initial_position_std**2),
            "INITIAL_HEADING_VAR": r(f.initial_heading_std**2),
            "MAX_SPEED": r(robot.max_speed),
            "MAX_TURN_RATE": r(robot.max_turn_rate),
            "MAX_ACCEL": r(robot.max_accel),
            "TWO_MAX_ACCEL": r(2.0 * robot.max_accel),
            "MAX_TURN_ACCEL": r(robot.max_turn_accel),
            "HEADING_GAIN": r(gains.heading_gain),
            "GOAL_TOLERANCE": r(gains.goal_tolerance),
            "HALF_GOAL_TOLERANCE": r(0.5 * gains.goal_tolerance),
            "HALF_LOG_2PI_E_CUBED": r(HALF_LOG_2PI_E_CUBED),
        }
        if self.has_gate:
            out["GATE_THRESHOLD"] = r(f.gate_threshold)
        if self.has_robust:
            out["ROBUST_THRESHOLD"] = r(f.robust_threshold)
        if self.has_init_noise_scale:  # the numpy engine's order: (noise * scale_r) * scale
            out["INIT_RANGE_STD"] = r(sensor.range_noise * scale_r * f.init_noise_scale)
            out["INIT_BEARING_STD"] = r(sensor.bearing_noise * scale_r * f.init_noise_scale)
        if self.has_landmark_noise:  # a variance per second: times dt at each prediction
            out["LANDMARK_VAR_RATE"] = r(f.landmark_noise**2)
        if self.heuristic is not None:
            out["SELECTOR_SPACING"] = r(self.heuristic.spacing)
            out["SELECTOR_PROBABILITY"] = r(self.heuristic.probability)
        for d in [5, *(3 + 2 * k for k in range(1, self.update_batch + 1))]:
            out[f"WM0_{d}"] = r(1.0 - d / spread)
            out[f"WC0_{d}"] = r(1.0 - d / spread + f.ut_beta)
        return out

    def subgoals(self) -> list[tuple[np.generic, np.generic]]:
        r = self.numerics.round
        return [(r(x), r(y)) for x, y in self.task.subgoals]

    def feature_low(self, features: FeatureSpec | None = None) -> list[np.generic]:
        """The bottom of each feature's bounds: the accept decision's, or ``features``'."""
        return [self.numerics.round(v) for v in (features or self.features).low]

    def feature_high(self, features: FeatureSpec | None = None) -> list[np.generic]:
        return [self.numerics.round(v) for v in (features or self.features).high]

    def feature_span(self, features: FeatureSpec | None = None) -> list[np.generic]:
        features = features or self.features
        return [
            self.numerics.round(h - lo) for lo, h in zip(features.low, features.high, strict=True)
        ]

    def network(self) -> dict[str, list] | None:
        """The accept decision's d-3-1 network in the scalar type, or None."""
        return None if self.theta is None else self._tables(self.theta, self.feature_count)

    def replace_network(self) -> dict[str, list] | None:
        """The replacement decision's d-3-1 network in the scalar type, or None."""
        if self.replacement is None:
            return None
        return self._tables(self.replacement.theta, self.replacement.features.count)

    def _tables(self, theta, d: int) -> dict[str, list]:
        r = self.numerics.round
        cut = 3 * d
        return {
            "w1": [[r(theta[j * d + i]) for i in range(d)] for j in range(3)],
            "b1": [r(v) for v in theta[cut : cut + 3]],
            "w2": [r(v) for v in theta[cut + 3 : cut + 6]],
            "b2": r(theta[-1]),
        }

    # -- identity --------------------------------------------------------------------------

    def describe(self) -> dict:
        """What a generated library is, for its banner, its README and the ABI check."""
        return {
            "lmsel_version": __version__,
            "format_version": FORMAT_VERSION,
            "scalar": self.scalar,
            "capacity": self.capacity,
            "state_dim": self.state_dim,
            "n_ids": self.n_ids,
            "update_batch": self.update_batch,
            "task": self.task.name,
            "features": self.features.to_dict(),
            "selector": self._selector_name(),
            **({"id_map": list(self.id_map)} if self.id_map is not None else {}),
            **({"replacement": self._replacement_record()} if self.replaces else {}),
        }

    def _replacement_record(self) -> dict:
        return {
            "proposer": self.replacement.proposer,
            "features": self.replacement.features.to_dict(),
        }

    def _selector_name(self) -> str:
        if self.heuristic is not None:
            return self.heuristic.name
        return self.policy_name if self.has_network else "external"

    def id_table(self) -> list[tuple[int, int]]:
        """(sensor id, landmark index), sorted by sensor id: the C's binary-search table."""
        ids = self.id_map if self.id_map is not None else range(self.n_ids)
        return sorted((int(sensor), index) for index, sensor in enumerate(ids))

    def fingerprint(self) -> str:
        """A short hash of everything that changes the generated code."""
        config = self.config.to_dict()
        # The generated code reads no learning setting (its features are in describe()): a
        # training's episodes, k or epsilon must not make another firmware, nor another build
        # in the compile cache for every new --episodes. They are recorded at their defaults,
        # so that every firmware keeps the fingerprint it had at the defaults.
        config["learning"] = Config().to_dict()["learning"]
        # Options that came after firmwares were fingerprinted are recorded only when set, so
        # that a firmware which does not use them keeps its fingerprint (and its golden copy).
        for (section, name), default in LATER_OPTIONS.items():
            if config[section][name] == default:
                del config[section][name]
        record = {
            "describe": self.describe(),
            "config": config,
            "theta": [float(v).hex() for v in self.theta] if self.theta is not None else None,
        }
        if self.heuristic is not None:
            h = self.heuristic
            record["heuristic"] = [h.name, h.spacing.hex(), h.probability.hex(), h.seed]
        if self.replacement is not None:  # describe() holds its proposer and features
            record["replace_theta"] = [float(v).hex() for v in self.replacement.theta]
        if self.runtime_network:
            record["runtime_network"] = True
        text = json.dumps(record, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# options added after the first firmwares, with their defaults ("off"): the filter's of issue
# 16 and the float builds' landmark_noise, and issue 17's learning.replacement (a replacing
# firmware is told by its policy's replacement network, FirmwareSpec.replacement, whatever
# the configuration says)
LATER_OPTIONS = {
    **{("filter", name): getattr(FilterConfig(), name)
       for name in ("robust_probability", "init_noise_scale", "landmark_noise")},
    ("learning", "replacement"): LearningConfig().replacement,
}  # fmt: skip


def firmware_replacement(selector) -> FirmwareReplacement | None:
    """The built-in replacement decision of a compressed selector (``ReplacingMlpPolicy``:
    its proposer, its replacement features and network), or None for an accept-only one."""
    if not getattr(selector, "replaces", False):
        return None
    return FirmwareReplacement(
        selector.proposer, selector.replace_features, tuple(selector.replace_theta)
    )


def firmware_spec(
    config: Config,
    task: Task,
    features: FeatureSpec,
    theta=None,
    scalar: str = "float",
    policy_name: str = "external",
    id_map=None,
    heuristic: FirmwareHeuristic | None = None,
    replacement: FirmwareReplacement | None = None,
) -> FirmwareSpec:
    """Check that the request is consistent and build the spec; ExportError names the problem."""
    if scalar not in SCALARS:
        raise ExportError(f"scalar must be one of {SCALARS}, got {scalar!r}")
    # What the generated types hold: identities are reported as int16_t, slots as int16_t at
    # most, and the packed covariance is indexed in 32 bits (i (i + 1) for i < 3 + 2M).
    if config.world.n_landmarks < 1:  # C has no arrays of length zero
        raise ExportError(
            "world.n_landmarks (--landmarks) = 0: the firmware needs at least one landmark"
        )
    if config.world.n_landmarks > MAX_IDS:
        raise ExportError(
            f"world.n_landmarks (--landmarks) = {config.world.n_landmarks}: the firmware's "
            f"identity type (int16_t) holds at most {MAX_IDS}"
        )
    if config.filter.capacity > MAX_CAPACITY:
        raise ExportError(
            f"filter.capacity (--capacity) = {config.filter.capacity}: the firmware's "
            f"32-bit covariance index holds at most M = {MAX_CAPACITY}"
        )
    if theta is not None:
        theta = _checked_theta(theta, features, "policy")
    check_policy_features(features, config, task, "policy")
    if replacement is not None:
        if theta is None:
            raise ExportError("a replacing firmware needs the accept decision's network too")
        if replacement.proposer not in FIRMWARE_PROPOSERS:
            raise ExportError(
                f"replacement.proposer must be one of {', '.join(FIRMWARE_PROPOSERS)}, got "
                f"{replacement.proposer!r}"
            )
        check_policy_features(replacement.features, config, task, "replacement decision")
        replace_theta = _checked_theta(replacement.theta, replacement.features,
                                       "replacement decision")  # fmt: skip
        replacement = FirmwareReplacement(replacement.proposer, replacement.features,
                                          replace_theta)  # fmt: skip
    if id_map is not None:
        id_map = tuple(int(v) for v in id_map)
        n = config.world.n_landmarks
        if len(id_map) != n:
            raise ExportError(
                f"--id-map: {len(id_map)} sensor ids for world.n_landmarks = {n} landmarks"
            )
        seen: dict[int, int] = {}
        for landmark, sensor_id in enumerate(id_map):
            if not 0 <= sensor_id <= 2**31 - 1:
                raise ExportError(
                    f"--id-map: landmark {landmark}'s sensor id {sensor_id} is outside [0, 2^31)"
                )
            if sensor_id in seen:
                raise ExportError(
                    f"--id-map: sensor id {sensor_id} is given twice (landmarks "
                    f"{seen[sensor_id]} and {landmark}); the ids must be distinct"
                )
            seen[sensor_id] = landmark
    if heuristic is not None and theta is not None:
        raise ExportError("a firmware has one built-in selector: a network or a heuristic")
    spec = FirmwareSpec(
        scalar, config, task, features, theta, policy_name, id_map, heuristic, replacement
    )
    _check_noise_in_scalar(spec)
    return spec


class NoiseError(ExportError):
    """A configuration the firmware's scalar type cannot hold: the config's, not the
    policy's (lmsel.native.request does not put the policy's path before it)."""


# The observation variances by the config fields whose product they square: one that the
# scalar type rounds to zero or to a subnormal makes every innovation covariance singular
# (sensor.range_noise = 1e-30 exported LMSEL_RANGE_VAR 0x0p+0f, and the firmware diverged),
# where the numpy engine's doubles still run. The other noise constants may be tiny: a
# subnormal initial variance or a zero process noise still filters (verified bit-exact).
OBSERVATION_VARIANCES = {
    "RANGE_VAR": ("sensor.range_noise", "filter.observation_noise_scale"),
    "BEARING_VAR": ("sensor.bearing_noise", "filter.observation_noise_scale"),
}


def _check_noise_in_scalar(spec: FirmwareSpec) -> None:
    tiny = float(np.finfo(np.float32 if spec.scalar == "float" else np.float64).tiny)
    constants = spec.constants()
    for name, fields in OBSERVATION_VARIANCES.items():
        value = float(constants[name])
        if value >= tiny:
            continue
        given = " x ".join(f"{f} = {spec.config.field(f):g}" for f in fields)
        raise NoiseError(
            f"{given}: the firmware's {name} (their product, squared) is {value:g} in "
            f"--scalar {spec.scalar}, below its smallest normal number ({tiny:.3g}), and its "
            "filter cannot work with it; use a larger noise"
            + (" or --scalar double" if spec.scalar == "float" else "")
        )


def _checked_theta(theta, features: FeatureSpec, what: str) -> tuple[float, ...]:
    theta = tuple(float(v) for v in theta)
    if len(theta) != parameter_count(features.count):
        raise ExportError(
            f"{what} has {len(theta)} parameters; {features.count} features need "
            f"{parameter_count(features.count)}"
        )
    return theta


def check_firmware_features(features: FeatureSpec) -> None:
    """Every feature of ``features`` computed by the firmware."""
    outside = [name for name in features.names if not in_firmware(name)]
    if outside:
        raise ExportError(
            f"feature {outside[0]!r} is computed on the numpy engine only, not by the firmware"
        )


def check_policy_features(features: FeatureSpec, config: Config, task: Task, what: str) -> None:
    """Every feature computed by the firmware, and the bounds that come from the scenario
    equal to the scenario's (they depend on the sensor or are constants: a policy normalised
    otherwise would see shifted features; the others, as d_est's, scale with the scenario,
    and a policy's file records its training scenario's)."""
    check_firmware_features(features)
    expected = FeatureSpec.for_scenario(features.names, config, task)
    for i, feature in enumerate(features.features):
        ours, theirs = (features.low[i], features.high[i]), (expected.low[i], expected.high[i])
        if feature.bounds_from_scenario and ours != theirs:
            raise ExportError(
                f"{what} normalises {feature.name} to [{ours[0]}, {ours[1]}] but the "
                f"configuration gives [{theirs[0]}, {theirs[1]}]; the firmware takes these "
                "bounds from the configuration (its sensor), so no option, --allow-mismatch "
                "included, exports the policy for it"
            )


def heuristic_spec(
    config: Config, task: Task, heuristic: FirmwareHeuristic, scalar: str, built_in: bool
) -> FirmwareSpec:
    """The firmware of a heuristic: the configuration's feature set (computed, not read by the
    heuristic) and no network; with ``built_in`` the heuristic is LMSEL_SELECTOR (an export's
    --selector), else it is passed at run time (the engines' lmsel_decide_heuristic)."""
    from lmsel.features import FEATURE_SETS

    features = FeatureSpec.for_scenario(FEATURE_SETS[config.learning.features], config, task)
    try:  # the firmware computes the configuration's features, which a heuristic does not read
        check_firmware_features(features)
    except ExportError as exc:
        raise ExportError(
            f"learning.features = {config.learning.features!r}: {exc} (a heuristic's firmware "
            "computes the configuration's features too; use a set of the firmware's, e.g. 4)"
        ) from None
    return firmware_spec(
        config, task, features, None, scalar, heuristic.name,
        heuristic=heuristic if built_in else None,
    )  # fmt: skip
