"""Every parameter of lmsel, as frozen dataclasses with documented defaults.

The defaults are chosen so that landmark selection matters (see docs/PARAMETERS.md for the
measurements behind each choice). A TOML file may override any field; its sections mirror the
dataclasses below:

    [world]      arena, start, goal, number of landmarks
    [robot]      time step, speed and acceleration limits, motion noise, unmodelled drift
    [sensor]     range-bearing sensor: reach, field of view, noise
    [filter]     UKF-SLAM: capacity, unscented-transform parameters, filter noise model
    [controller] go-to-subgoal controller gains and tolerance
    [task]       episode step cap
    [learning]   Monte-Carlo learning: features, k-NN Q-function, exploration, checkpoints

Validation turns every bad value into a :class:`ConfigError` whose message names the field,
e.g. ``filter.capacity: must be >= 1, got 0``. The CLI prints it on one line and exits 2.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - exercised only on 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from lmsel.errors import ConfigError, clipped, shown
from lmsel.features import FEATURE_SETS
from lmsel.io import finite_number

TASKS = ("single-goal", "round-trip")

# Explicit limits on sizes, in one place (the README's "Limits" table is this table). A value
# above its limit is refused in one line naming the field or the flag, before anything is
# allocated or run: lmsel pre-draws an episode's noise, (steps, N, 2) floats, and a filter of
# capacity M holds a (3 + 2M)^2 covariance.
LIMITS = {
    "world.n_landmarks": 1_000,  # N; also the capacity of `all` (M = N): a 32 MB covariance
    "filter.capacity": 1_000,  # M (and never more than N)
    "filter.update_batch": 64,  # observations per joint update
    "episode steps": 100_000,  # an episode's step cap (task.step_cap_factor x route / (v dt))
    "steps x landmarks": 20_000_000,  # the pre-drawn sensor noise of one episode: 320 MB
    "episodes": 1_000_000,  # --episodes (evaluate, train, verify), learning.episodes
    "runs": 1_000,  # train --runs
    "rollouts": 1_000_000,  # compress --rollouts
    "generations": 10_000,  # compress --search-generations
    "jobs": 256,  # --jobs
    "horizons": 32,  # realdata --horizon's list
    "learning.calibration_episodes": 100_000,
    "learning.k": 100_000,  # neighbours per query
    "magnitude": 1e6,  # |any other number| in a config (lengths in m, rates, noise scales)
    "robot.drift": 1.0,  # rad per metre travelled (the lab scenario's is 0.1)
}


def check_limit(name: str, value: int, limit_name: str | None = None) -> int:
    """``value`` if it is within LIMITS[limit_name or name], else a ConfigError naming ``name``
    (a field such as ``world.n_landmarks`` or a flag such as ``--episodes``)."""
    limit = LIMITS[limit_name or name]
    if value > limit:
        raise ConfigError(f"{name}: must be <= {limit:,} (lmsel's limit), got {shown(value)}")
    return value


@dataclass(frozen=True)
class WorldConfig:
    """The arena: landmarks are redrawn uniformly inside it for every episode."""

    width: float = 60.0  # m, x extent
    height: float = 30.0  # m, y extent
    n_landmarks: int = 50  # N
    start: tuple[float, float] = (8.0, 15.0)  # A, m
    goal: tuple[float, float] = (52.0, 15.0)  # B, m; |B - A| = 44 m as in the paper


# The period (s) over which the motion noise below is stated. The velocity errors are white
# noise, a continuous-time density: a step of dt has standard deviation
# std * sqrt(NOISE_PERIOD / dt), so the uncertainty gathered per second does not depend on
# the rate. NOISE_PERIOD is the default dt, where the factor is exactly 1 (the reference
# results were computed there).
NOISE_PERIOD = 0.5

# The k-NN Q-function keeps each action's copy of the (normalised) state space this far
# apart (lmsel.learning.qfunction.ACTION_GAP = 2 x this), so a radius from here on would
# let one action's points answer for the other's.
KNN_RADIUS_LIMIT = 5.0


def chi_square_2(probability: float) -> float:
    """The chi-square quantile of 2 degrees of freedom, -2 ln(1 - p); infinite for p = 0
    (the test that never fails: a gate or robust threshold turned off)."""
    return math.inf if probability == 0 else -2.0 * math.log1p(-probability)


def noise_factor(dt: float) -> float:
    """sqrt(NOISE_PERIOD / dt): the motion noise's factor for a step of dt seconds."""
    return math.sqrt(NOISE_PERIOD / dt)


@dataclass(frozen=True)
class RobotConfig:
    """A unicycle commanded in translational and rotational acceleration.

    True motion over one step of dt (constant velocities, exact arc), with
    k = sqrt(NOISE_PERIOD / dt) (white velocity noise stated over NOISE_PERIOD = 0.5 s):
        v_true = v + speed_noise * |v| * n1 * k
        w_true = w + (turn_noise_per_metre * |v| + turn_noise * |w|) * n2 * k + drift * v_true
    ``drift`` is the unmodelled rotational bias in rad per metre travelled: the filter does not
    know it, which is what makes landmarks necessary.
    """

    dt: float = 0.5  # s, control and sensing period
    max_speed: float = 1.0  # m/s
    max_turn_rate: float = 1.0  # rad/s
    max_accel: float = 0.5  # m/s^2
    max_turn_accel: float = 1.5  # rad/s^2
    # the motion noise, over NOISE_PERIOD (0.5 s; a step of dt scales it by sqrt(0.5 / dt))
    speed_noise: float = 0.05  # std of the speed error as a fraction of the speed
    turn_noise_per_metre: float = 0.01  # rad/m: std of the turn-rate error per m/s of speed
    turn_noise: float = 0.05  # std of the turn-rate error as a fraction of the turn rate
    drift: float = 0.01  # rad/m, unmodelled rotational bias


@dataclass(frozen=True)
class SensorConfig:
    """Range-bearing sensor with known landmark identities (visual markers)."""

    max_range: float = 12.0  # m
    min_range: float = 0.2  # m, closer landmarks are not detected
    fov: float = 2.0 * math.pi  # rad, full field of view centred on the heading
    range_noise: float = 0.1  # m, std
    bearing_noise: float = 0.02  # rad, std


@dataclass(frozen=True)
class FilterConfig:
    """Fixed-capacity UKF-SLAM.

    The unscented transform uses a fixed spread ``c = n + lambda`` for every sub-state it draws
    sigma points over; with that choice, taking sigma points over the pose and the observed
    landmarks only is *exactly* the full-state UKF (see lmsel/slam/unscented.py).
    """

    capacity: int = 10  # M, landmark slots
    update_batch: int = 4  # at most this many observations share one joint update
    ut_beta: float = 2.0  # covariance weight correction of the centre point (2: Gaussian)
    process_noise_scale: float = 2.0  # filter motion noise std / true one; >1 absorbs drift
    observation_noise_scale: float = 1.0  # the filter's sensor noise std / the true one
    initial_position_std: float = 0.01  # m, the start pose is known up to this
    initial_heading_std: float = 0.005  # rad
    # Innovation gate: an observation whose Mahalanobis distance exceeds the chi-square
    # quantile of this probability (2 degrees of freedom) is not fused, and is counted.
    # 0 turns the gate off (the simulation's sensor never lies); real data needs it.
    gate_probability: float = 0.0
    # Robust update (Huber): an observation whose squared Mahalanobis distance q exceeds the
    # chi-square(2) quantile k^2 of this probability is fused with its noise variances scaled
    # by sqrt(q / k^2), so its pull grows like its distance, not its square. 0 turns it off.
    # Real range errors are heavy-tailed (2-4% beyond 0.5 m): results/realdata-diagnosis/.
    robust_probability: float = 0.0
    # A landmark is placed from one reading with the sensor noise times this: the first
    # reading after a landmark comes into view is 1.1-3.9x as wrong as the later ones (MRCLAM,
    # training robots), and a landmark placed too confidently drags the pose. 1: the noise.
    init_noise_scale: float = 1.0
    # m per sqrt(s): every integrated landmark's position takes a random walk of this
    # density in the filter (variance landmark_noise^2 * dt added to its x and y at each
    # prediction). It bounds how certain the map becomes, which a float firmware needs for
    # runs of hours or a sensor far more precise than centimetres (README, "What a float
    # build holds": 1e-4 held 10^6 periods). 0: none, and every result's bits are as before.
    landmark_noise: float = 0.0

    @property
    def gate_threshold(self) -> float:
        """The chi-square(2) quantile: -2 ln(1 - p); infinite when the gate is off."""
        return chi_square_2(self.gate_probability)

    @property
    def robust_threshold(self) -> float:
        """k^2 of the robust update, a chi-square(2) quantile; infinite when it is off."""
        return chi_square_2(self.robust_probability)

    @property
    def sigma_spread(self) -> float:
        """c = n + lambda: the squared sigma-point distance, the same for every sub-state.

        The largest sub-state is a joint update of ``update_batch`` landmarks (3 + 2B); the
        prediction and the landmark initialisation draw over 5 dimensions. Taking c at least the
        largest dimension keeps the centre weight W0 = 1 - d/c non-negative everywhere.
        """
        return float(max(5, 3 + 2 * self.update_batch))


@dataclass(frozen=True)
class ControllerConfig:
    """Go-to-subgoal controller (paper sec. 5.1)."""

    heading_gain: float = 1.5  # 1/s, desired turn rate per rad of heading error
    goal_tolerance: float = 0.3  # m, a subgoal is reached when the estimate is this close


@dataclass(frozen=True)
class TaskConfig:
    name: str = "single-goal"
    step_cap_factor: float = 3.0  # cap = factor * nominal steps of the whole route + 40


# learning.replacement: who names the eviction candidate of a learned replacing policy
REPLACEMENT = ("none", "behind")


@dataclass(frozen=True)
class LearningConfig:
    """Monte-Carlo learning with a k-NN Q-function (paper sec. 3.3 and 5.2)."""

    features: int | str = 4  # a FEATURE_SETS key: 2, 4 or 5 state features (sec. 5.2), or 4g
    episodes: int = 1000  # training episodes per run
    k: int = 50  # neighbours averaged by a Q query
    k_min: int = 10  # fewer neighbours inside the radius -> R_prior
    radius: float = 0.15  # query radius in the normalised feature space [0, 1]^d
    epsilon: float = 0.1  # exploration probability of the soft policy (eq. 14)
    rebuild_fraction: float = 0.1  # rebuild a kd-tree when its buffer passes this share
    checkpoint_every: int = 100  # episodes between checkpoints of a run
    calibration_episodes: int = 50  # rollouts that estimate N_visible and R_prior
    # "none": the paper's accept-only policy; "behind": in a full filter, a second k-NN
    # learns whether to evict the landmark farthest behind for the new one (issue 17)
    replacement: str = "none"


@dataclass(frozen=True)
class Config:
    world: WorldConfig = field(default_factory=WorldConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    learning: LearningConfig = field(default_factory=LearningConfig)

    def field(self, dotted: str) -> Any:
        """A field by its dotted name, as with_overrides takes it: ``"sensor.range_noise"``."""
        section, _, name = dotted.partition(".")
        return getattr(getattr(self, section), name)

    def with_overrides(self, **dotted: Any) -> Config:
        """Return a validated copy with fields replaced, e.g. ``{"filter.capacity": 5}``."""
        config = self
        for key, value in dotted.items():
            if value is None:
                continue
            section_name, _, field_name = key.partition(".")
            section = getattr(config, section_name)
            config = replace(config, **{section_name: replace(section, **{field_name: value})})
        validate(config)
        return config

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------------
# Validation


def _check(ok: bool, name: str, message: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"{name}: {message}, got {shown(value)}")


def _finite(name: str, value: Any) -> None:
    _check(
        finite_number(value),
        name,
        "must be a finite number",
        value,
    )
    bound = LIMITS["magnitude"]
    _check(abs(value) <= bound, name, f"must be within +-{bound:g} (lmsel's limit)", value)


def _positive(name: str, value: Any) -> None:
    _finite(name, value)
    _check(value > 0, name, "must be > 0", value)


def _non_negative(name: str, value: Any) -> None:
    _finite(name, value)
    _check(value >= 0, name, "must be >= 0", value)


def _whole(name: str, value: Any, minimum: int) -> None:
    _check(
        isinstance(value, int) and not isinstance(value, bool), name, "must be an integer", value
    )
    _check(value >= minimum, name, f"must be >= {minimum}", value)
    if name in LIMITS:
        check_limit(name, value)


def validate(config: Config) -> None:
    """Raise ConfigError naming the first field that is out of its domain."""
    w, r, s, f, c, t, lc = (
        config.world,
        config.robot,
        config.sensor,
        config.filter,
        config.controller,
        config.task,
        config.learning,
    )
    _positive("world.width", w.width)
    _positive("world.height", w.height)
    _whole("world.n_landmarks", w.n_landmarks, 0)
    for name, point in (("world.start", w.start), ("world.goal", w.goal)):
        _check(len(point) == 2, name, "must be a pair [x, y]", point)
        for v in point:
            _finite(name, v)
        _check(
            0 <= point[0] <= w.width and 0 <= point[1] <= w.height,
            name,
            f"must lie inside the {w.width} x {w.height} arena",
            point,
        )
    _check(math.dist(w.start, w.goal) > 0, "world.goal", "must differ from world.start", w.goal)

    _positive("robot.dt", r.dt)
    _positive("robot.max_speed", r.max_speed)
    _positive("robot.max_turn_rate", r.max_turn_rate)
    _positive("robot.max_accel", r.max_accel)
    _positive("robot.max_turn_accel", r.max_turn_accel)
    _non_negative("robot.speed_noise", r.speed_noise)
    _non_negative("robot.turn_noise_per_metre", r.turn_noise_per_metre)
    _non_negative("robot.turn_noise", r.turn_noise)
    _finite("robot.drift", r.drift)
    _check(
        abs(r.drift) <= LIMITS["robot.drift"],
        "robot.drift",
        f"must be within +-{LIMITS['robot.drift']:g} rad/m (lmsel's limit)",
        r.drift,
    )

    _positive("sensor.max_range", s.max_range)
    _non_negative("sensor.min_range", s.min_range)
    _check(s.min_range < s.max_range, "sensor.min_range", "must be < sensor.max_range", s.min_range)
    _positive("sensor.fov", s.fov)
    _check(s.fov <= 2 * math.pi, "sensor.fov", "must be <= 2*pi rad", s.fov)
    _positive("sensor.range_noise", s.range_noise)
    _positive("sensor.bearing_noise", s.bearing_noise)

    _whole("filter.capacity", f.capacity, 1)
    _check(
        f.capacity <= max(w.n_landmarks, 1),
        "filter.capacity",
        f"must be <= world.n_landmarks ({w.n_landmarks})",
        f.capacity,
    )
    _whole("filter.update_batch", f.update_batch, 1)
    _non_negative("filter.ut_beta", f.ut_beta)
    _positive("filter.process_noise_scale", f.process_noise_scale)
    _positive("filter.observation_noise_scale", f.observation_noise_scale)
    _positive("filter.initial_position_std", f.initial_position_std)
    _positive("filter.initial_heading_std", f.initial_heading_std)
    _finite("filter.gate_probability", f.gate_probability)
    _check(
        0.0 <= f.gate_probability < 1.0,
        "filter.gate_probability",
        "must be in [0, 1) (0: no gate)",
        f.gate_probability,
    )
    _finite("filter.robust_probability", f.robust_probability)
    _check(
        0.0 <= f.robust_probability < 1.0,
        "filter.robust_probability",
        "must be in [0, 1) (0: no robust update)",
        f.robust_probability,
    )
    _positive("filter.init_noise_scale", f.init_noise_scale)
    _non_negative("filter.landmark_noise", f.landmark_noise)

    _positive("controller.heading_gain", c.heading_gain)
    _positive("controller.goal_tolerance", c.goal_tolerance)
    leg = math.dist(w.start, w.goal)
    _check(
        c.goal_tolerance < leg,
        "controller.goal_tolerance",
        f"must be < the distance from world.start to world.goal ({leg:g} m), or the goal is "
        "reached before the first step",
        c.goal_tolerance,
    )

    _check(t.name in TASKS, "task.name", f"must be one of {', '.join(TASKS)}", t.name)
    _positive("task.step_cap_factor", t.step_cap_factor)
    _check(t.step_cap_factor >= 1, "task.step_cap_factor", "must be >= 1", t.step_cap_factor)

    _check(
        lc.features in FEATURE_SETS,
        "learning.features",
        f"must be one of {FEATURE_SET_VALUES}",
        lc.features,
    )
    _whole("learning.episodes", lc.episodes, 1)
    check_limit("learning.episodes", lc.episodes, "episodes")
    _whole("learning.k", lc.k, 1)
    _whole("learning.k_min", lc.k_min, 1)
    _check(lc.k_min <= lc.k, "learning.k_min", f"must be <= learning.k ({lc.k})", lc.k_min)
    _positive("learning.radius", lc.radius)
    _check(lc.radius < KNN_RADIUS_LIMIT, "learning.radius", f"must be below {KNN_RADIUS_LIMIT}",
           lc.radius)  # fmt: skip
    _finite("learning.epsilon", lc.epsilon)
    _check(0 <= lc.epsilon <= 1, "learning.epsilon", "must be in [0, 1]", lc.epsilon)
    _positive("learning.rebuild_fraction", lc.rebuild_fraction)
    _whole("learning.checkpoint_every", lc.checkpoint_every, 1)
    _whole("learning.calibration_episodes", lc.calibration_episodes, 1)
    _check(
        lc.replacement in REPLACEMENT,
        "learning.replacement",
        f"must be one of {', '.join(REPLACEMENT)}",
        lc.replacement,
    )
    _check_episode_size(config)


def _check_episode_size(config: Config) -> None:
    """The step cap of the configured task (as lmsel.tasks computes it) and the noise it
    pre-draws, against LIMITS; the message names the fields that set them."""
    legs = 4 if config.task.name == "round-trip" else 1
    route = legs * math.dist(config.world.start, config.world.goal)
    pace = config.robot.max_speed * config.robot.dt  # metres per control period
    # a pace of 5e-324 m, or one that underflows to 0, makes the cap infinite: no int holds it
    capped = config.task.step_cap_factor * route / pace if pace > 0.0 else math.inf
    steps = math.ceil(capped) + 40 if math.isfinite(capped) else math.inf
    fields_ = "task.step_cap_factor x route / (robot.max_speed x robot.dt)"
    if steps > LIMITS["episode steps"]:
        count = (
            f"{steps:,}" if steps < 1e15 else f"{float(steps):.3g}" if math.isfinite(steps)
            else "more than 1e308"
        )  # fmt: skip
        raise ConfigError(
            f"{fields_}: an episode of {count} steps is above lmsel's limit of "
            f"{LIMITS['episode steps']:,}"
        )
    cells = steps * config.world.n_landmarks
    if cells > LIMITS["steps x landmarks"]:
        raise ConfigError(
            f"world.n_landmarks: {config.world.n_landmarks} landmarks over {steps:,} steps "
            f"pre-draw {cells:,} noise pairs, above lmsel's limit of "
            f"{LIMITS['steps x landmarks']:,}"
        )


# ---------------------------------------------------------------------------------------------
# TOML


# The feature sets' keys as TOML writes them: numbers bare, names quoted (2, 4, 5, "4g").
FEATURE_SET_VALUES = ", ".join(str(k) if isinstance(k, int) else f'"{k}"' for k in FEATURE_SETS)


def _coerce(name: str, default: Any, value: Any) -> Any:
    """Turn a TOML value into the type of the field's default, refusing what does not fit."""
    if name == "learning.features":  # a set's key: an int (2, 4, 5) or a name (4g)
        if isinstance(value, str) and value.strip().isdigit() and value not in FEATURE_SETS:
            # "4g" is quoted, so "4" looks right: say that a number goes bare
            raise ConfigError(
                f"{name}: must be one of {FEATURE_SET_VALUES}, got the string {shown(value)} "
                f"(a number is written without quotes: features = {clipped(value.strip(), 20)})"
            )
        _check(
            isinstance(value, (int, str)) and not isinstance(value, bool),
            name,
            f"must be one of {FEATURE_SET_VALUES}",
            value,
        )
        return value
    if isinstance(default, bool):
        _check(isinstance(value, bool), name, "must be true or false", value)
        return value
    if isinstance(default, int):
        _check(
            isinstance(value, int) and not isinstance(value, bool),
            name,
            "must be an integer",
            value,
        )
        return value
    if isinstance(default, float):
        _check(
            isinstance(value, (int, float)) and not isinstance(value, bool),
            name,
            "must be a number",
            value,
        )
        # TOML reads 9999...9 as an int of any size; inf and NaN are refused later, by name
        _check(isinstance(value, float) or finite_number(value), name,
               "must be a number within the range of a float", str(value)[:40])  # fmt: skip
        return float(value)
    if isinstance(default, tuple):
        _check(
            isinstance(value, list) and len(value) == len(default),
            name,
            f"must be a list of {len(default)} numbers",
            value,
        )
        return tuple(_coerce(name, d, v) for d, v in zip(default, value, strict=True))
    if isinstance(default, str):
        _check(isinstance(value, str), name, "must be a string", value)
        return value
    raise ConfigError(f"{name}: unsupported field type")  # pragma: no cover


def from_mapping(data: dict[str, Any], base: Config | None = None) -> Config:
    """Build a validated Config from nested mappings (as read from TOML); unknown keys fail."""
    config = base or Config()
    sections = {f.name: f for f in fields(Config)}
    for section_name, values in data.items():
        if section_name not in sections:
            raise ConfigError(
                f"{clipped(section_name, 60)}: unknown section (known: {', '.join(sections)})"
            )
        if not isinstance(values, dict):
            raise ConfigError(f"{section_name}: must be a table")
        section = getattr(config, section_name)
        known = {f.name: f for f in fields(section)}
        updates = {}
        for key, value in values.items():
            name = f"{section_name}.{key}"
            if key not in known:
                raise ConfigError(
                    f"{section_name}.{clipped(key, 60)}: unknown field (known: {', '.join(known)})"
                )
            updates[key] = _coerce(name, getattr(section, key), value)
        config = replace(config, **{section_name: replace(section, **updates)})
    validate(config)
    return config


# A dotted key of more parts than this is no config's: tomllib's time and memory grow with the
# square of a key's parts (a 20 KB key of 10^4 parts took 7 s and 423 MB, 10^5 parts were
# killed), so such a chain is refused before tomllib reads the file (bare or quoted parts, on
# one line). The search costs up to ~2 s per MB of adversarial text, so a config, a few KB,
# may be at most CONFIG_BYTES.
KEY_PARTS_LIMIT = 64
CONFIG_BYTES = 1 << 20
_DEEP_KEY = re.compile(
    r"(?<![A-Za-z0-9_-])(?:(?:[A-Za-z0-9_-]+|\"[^\"\n]*\"|'[^'\n]*')[ \t]*\.[ \t]*)"
    + f"{{{KEY_PARTS_LIMIT}}}"
)


def _keys_only(text: str) -> str:
    """``text`` with every string's contents and every comment blanked out (quotes and line
    breaks kept), so that the dotted-key scan sees keys only: a comment or a string value
    that looks like a.b.c... is no key (tomllib's cost grows only with a key's parts)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if c == "#":
            end = text.find("\n", i)
            i = n if end < 0 else end
            continue
        if c in "\"'":
            quote = c * 3 if text.startswith(c * 3, i) else c
            j = i + len(quote)
            while j < n and not text.startswith(quote, j):
                if c == '"' and text[j] == "\\":
                    j += 1  # an escape: the next character is the string's
                elif text[j] == "\n" and len(quote) == 1:
                    j -= len(quote)  # unterminated (tomllib will say so): the line break stays
                    break
                j += 1
            out.append(quote + "\n" * text.count("\n", i, j) + quote)
            i = j + len(quote)
            continue
        out.append(c)
        i += 1
    return "".join(out)


def load(path: str | Path) -> Config:
    """Read a TOML config file; any problem becomes a one-line ConfigError naming the file."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > CONFIG_BYTES:
            raise ConfigError(
                f"{path}: {size:,} bytes, more than a config can be ({CONFIG_BYTES:,})"
            )
        text = path.read_bytes().decode("utf-8")
        if text.startswith("\ufeff"):  # tomllib's own message would be "Invalid statement"
            raise ConfigError(
                f"{path}: begins with a byte-order mark (U+FEFF), which TOML does not allow; "
                "save it as UTF-8 without one"
            )
        keys = _keys_only(text)  # its lines are the text's
        deep = _DEEP_KEY.search(keys)
        if deep:
            line = keys.count("\n", 0, deep.start()) + 1
            raise ConfigError(
                f"{path}: line {line}: a dotted key of more than {KEY_PARTS_LIMIT} parts"
            )
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: not UTF-8 text (byte {exc.start})") from None
    except (ValueError, RecursionError) as exc:  # e.g. a NUL byte, absurd nesting
        raise ConfigError(f"{path}: not valid TOML: {clipped(exc)}") from None
    try:
        return from_mapping(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def to_toml(config: Config) -> str:
    """Render a Config as TOML that :func:`load` reads back to an equal Config."""
    lines: list[str] = []
    for section in fields(Config):
        lines.append(f"[{section.name}]")
        for f in fields(getattr(config, section.name)):
            value = getattr(getattr(config, section.name), f.name)
            lines.append(f"{f.name} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'
