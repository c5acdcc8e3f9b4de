"""Render a firmware configuration into C99 files, byte-for-byte reproducibly.

The Environment is strict (StrictUndefined: a missing value is an error, never an empty
string), trims blocks, and keeps the trailing newline. Every real constant is emitted as an
exact hex-float literal of the scalar type, so the C holds the very values the Python model
computes with (``lmsel.exact.spec``). Banners name the lmsel version, the template and the
configuration's fingerprint, and carry no timestamp: generating twice gives identical bytes.
"""

from __future__ import annotations

import math
from functools import lru_cache
from importlib import resources
from pathlib import Path

import jinja2
import numpy as np

from lmsel.engines import LANDMARK_REJECTED, LANDMARK_UNSEEN
from lmsel.exact.spec import FirmwareSpec
from lmsel.exact.status import Status
from lmsel.io import write_text

C_FILES = {  # output file -> template
    "lmsel_config.h": "lmsel_config.h.j2",
    "lmsel.h": "lmsel.h.j2",
    "lmsel.c": "lmsel.c.j2",
    "README.md": "README.md.j2",
}


def c_literal(value, scalar: str) -> str:
    """The exact C literal of a float32 or float64 value: a hex float with its suffix."""
    if scalar == "float":
        value = np.float32(value)
        text = float(value).hex() + "f"
    else:
        text = float(np.float64(value)).hex()
    if not np.isfinite(value):
        raise ValueError(f"constant {value!r} is not finite")
    mantissa, exponent = text.split("p")
    if "." in mantissa:  # float.hex pads to 13 hex digits; the shortest text is the same value
        mantissa = mantissa.rstrip("0").rstrip(".")
    text = f"{mantissa}p{exponent}"
    return f"({text})" if text.startswith("-") else text


def horner(coeffs: list[str], z: str) -> str:
    """c0 + z * (c1 + z * (...)), the evaluation order of Numerics.horner."""
    text = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        text = f"{c} + {z} * ({text})"
    return text


@lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    """One Environment per process: it caches compiled templates, and compiling them is most
    of the cost of rendering (an evaluation piece renders its firmware to find its build)."""
    templates = resources.files("lmsel.codegen") / "templates" / "c"
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates)),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )
    env.globals["horner"] = horner
    return env


# The Numerics attributes that math.c.j2 reads: single constants, and tuples (series
# coefficients, the three-part pi/2).
MATH_REALS = (
    "zero", "one", "half", "two", "magic", "pi", "two_pi", "half_pi", "quarter_pi",
    "inv_two_pi", "two_over_pi", "sincos_limit", "tan_pi_8", "inv_ln2", "ln2_hi", "ln2_lo",
    "sqrt2",
)  # fmt: skip
MATH_SERIES = ("pio2", "sin_coeffs", "cos_coeffs", "atan_coeffs", "exp_coeffs", "log_coeffs")


def math_constants(spec: FirmwareSpec, scalar: str | None = None) -> dict:
    """The Numerics constants of a scalar type, as literals, for math.c.j2."""
    from lmsel.exact.numerics import numerics

    scalar = scalar or spec.scalar
    nm = numerics(scalar)

    def lit(v):
        return c_literal(v, scalar)

    double = scalar == "double"
    return {
        **{name: lit(getattr(nm, name)) for name in MATH_REALS},
        **{name: [lit(v) for v in getattr(nm, name)] for name in MATH_SERIES},
        "exp_limit": lit(nm.T(nm.exp_limit)),
        "precision": nm.precision,
        "exponent_bias": nm.exponent_bias,
        "exponent_shift": nm.exponent_shift,
        "exponent_mask": hex(nm.exponent_mask),
        "mantissa_mask": hex((1 << nm.exponent_shift) - 1) + ("ull" if double else "u"),
        "nan": "((double)NAN)" if double else "NAN",
        "uint": "uint64_t" if double else "uint32_t",
        "int": "int64_t" if double else "int32_t",
        "with_log": spec.uses_log,
    }


def _status_rows() -> list[dict]:
    comments = {
        "OK": "success",
        "ERR_NULL": "a NULL pointer, or no selector",
        "ERR_OBSERVATION": "range/bearing NaN, Inf or outside [0, max range] x [-pi, pi]",
        "ERR_ID": "identity outside [0, N)",
        "ERR_ORDER": "identities not strictly ascending",
        "ERR_COUNT": "count < 0 or > N",
        "ERR_DT": "dt <= 0, NaN or Inf",
        "ERR_CONTROL": "v or w NaN or Inf",
        "ERR_FULL": "no free landmark slot",
        "ERR_NOT_INTEGRATED": "update of a landmark without a slot",
        "ERR_ALREADY_INTEGRATED": "landmark added twice",
        "ERR_DIVERGED": "a covariance lost positive definiteness",
        "ERR_FINISHED": "step after the last subgoal",
        "ERR_FEATURES": "a feature came out NaN",
    }
    return [{"name": s.name, "value": s.value, "comment": comments[s.name]} for s in Status]


def context(spec: FirmwareSpec) -> dict:
    def lit(v):
        return c_literal(v, spec.scalar)

    network = spec.network()
    if network is not None:
        network = {
            "w1": [[lit(v) for v in row] for row in network["w1"]],
            "b1": [lit(v) for v in network["b1"]],
            "w2": [lit(v) for v in network["w2"]],
            "b2": lit(network["b2"]),
        }
    return {
        "spec": spec,
        "info": spec.describe(),
        "fingerprint": spec.fingerprint(),
        "constants": {name: lit(v) for name, v in spec.constants().items()},
        "m": math_constants(spec),
        "statuses": _status_rows(),
        "unseen": LANDMARK_UNSEEN,
        "rejected": LANDMARK_REJECTED,
        "subgoals": [(lit(x), lit(y)) for x, y in spec.subgoals()],
        "feature_low": [lit(v) for v in spec.feature_low()],
        "feature_span": [lit(v) for v in spec.feature_span()],
        "feature_high": [lit(v) for v in spec.feature_high()],
        "network": network,
        "sub_dims": [5, *(3 + 2 * k for k in range(1, spec.update_batch + 1) if 3 + 2 * k != 5)],
        "max_sub": max(5, spec.max_sub_dim),
        "with_log": spec.uses_log,
        "slot_type": f"{spec.slot_dtype.name}_t",
    }


def render_c(spec: FirmwareSpec) -> dict[str, str]:
    """File name -> contents, for one configuration."""
    env = environment()
    ctx = context(spec)
    return {
        name: env.get_template(template).render(file=name, template=template, **ctx)
        for name, template in C_FILES.items()
    }


SIM_FILES = {"lmsel_sim.h": "lmsel_sim.h.j2", "sim.c": "sim.c.j2"}


def world_constants(spec: FirmwareSpec) -> dict:
    """The simulated world's parameters (true noise, not the filter's belief), as doubles."""
    from lmsel.exact.world import TURN_EPSILON

    c = spec.config
    robot, sensor = c.robot, c.sensor

    def lit(v):
        return c_literal(float(v), "double")

    return {
        "range_noise": lit(sensor.range_noise),
        "bearing_noise": lit(sensor.bearing_noise),
        "min_range": lit(sensor.min_range),
        "max_range": lit(sensor.max_range),
        "limited_fov": sensor.fov < 2.0 * math.pi,
        "half_fov": lit(0.5 * sensor.fov),
        "speed_noise": lit(robot.speed_noise),
        "turn_noise_per_metre": lit(robot.turn_noise_per_metre),
        "turn_noise": lit(robot.turn_noise),
        "drift": lit(robot.drift),
        "dt": lit(robot.dt),
        "turn_epsilon": lit(TURN_EPSILON),
    }


def render_sim(spec: FirmwareSpec) -> dict[str, str]:
    """The c engine's episode loop (world + firmware), compiled with the firmware by lmsel."""
    env = environment()
    ctx = context(spec)
    md = dict(math_constants(spec, "double"), with_log=False)
    ctx.update(md=md, world=world_constants(spec), scalar=spec.scalar)
    return {
        name: env.get_template(template).render(file=name, template=template, **ctx)
        for name, template in SIM_FILES.items()
    }


def write_c(spec: FirmwareSpec, out: Path) -> list[Path]:
    """Write the firmware files into ``out`` (created if needed); returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in render_c(spec).items():
        written.append(write_text(out / name, text))
    return written
