"""The firmware's own transcendentals: accuracy against numpy, and C == Python bit for bit.

Measured maximum errors over this test's 100k inputs per function, against numpy in x86
long double (64-bit significand): float32 sin 1.39 ulp, cos 1.41, atan2 2.70, exp 1.15,
log 1.75; float64 sin 1.39, cos 1.40, atan2 2.61, exp 1.11, log 1.65 (docs/ARCHITECTURE.md).
The bounds below are those rounded up to the next half ulp.
"""

import numpy as np
import pytest

from lmsel.config import Config
from lmsel.exact.numerics import numerics
from lmsel.native.build import build

BOUNDS = {  # maximum ulps
    "float": {"sin": 1.5, "cos": 1.5, "atan2": 3.0, "exp": 1.5, "log": 2.0},
    "double": {"sin": 1.5, "cos": 1.5, "atan2": 3.0, "exp": 1.5, "log": 2.0},
}
DTYPES = {"float": np.float32, "double": np.float64}


def ulp_error(value, reference, dtype) -> float:
    reference = np.asarray(reference, dtype=np.longdouble)
    spacing = np.spacing(np.abs(reference).astype(dtype)).astype(np.longdouble)
    return float(np.max(np.abs(value.astype(np.longdouble) - reference) / spacing))


def inputs(scalar):
    rng = np.random.default_rng(np.random.SeedSequence(2026))
    dtype = DTYPES[scalar]
    return {
        "angle": rng.uniform(-50, 50, 100_000).astype(dtype),
        "y": rng.normal(size=100_000).astype(dtype),
        "x": rng.normal(size=100_000).astype(dtype),
        "exp": rng.uniform(-80, 80, 100_000).astype(dtype),
        "log": np.exp(rng.uniform(-40, 40, 100_000)).astype(dtype),
    }


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_accuracy_against_numpy(scalar):
    nm, data, bound = numerics(scalar), inputs(scalar), BOUNDS[scalar]
    wide = {k: v.astype(np.longdouble) for k, v in data.items()}
    sin, cos = nm.sincos(data["angle"])
    assert ulp_error(sin, np.sin(wide["angle"]), nm.dtype) <= bound["sin"]
    assert ulp_error(cos, np.cos(wide["angle"]), nm.dtype) <= bound["cos"]
    atan2 = nm.atan2(data["y"], data["x"])
    assert ulp_error(atan2, np.arctan2(wide["y"], wide["x"]), nm.dtype) <= bound["atan2"]
    assert ulp_error(nm.exp(data["exp"]), np.exp(wide["exp"]), nm.dtype) <= bound["exp"]
    assert ulp_error(nm.log(data["log"]), np.log(wide["log"]), nm.dtype) <= bound["log"]


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_edges(scalar):
    nm = numerics(scalar)
    T = nm.T
    # atan2 at the axes and at +-pi; the zero case is defined as 0
    assert nm.atan2(T(0), T(-1)) == nm.pi
    assert nm.atan2(T(-0.0), T(-1)) == nm.pi  # no signed-zero branch: +pi, wrapped later
    assert nm.atan2(T(1), T(0)) == nm.half_pi
    assert nm.atan2(T(0), T(0)) == 0
    assert np.isnan(nm.atan2(T(np.nan), T(1)))
    # sin/cos outside the domain, NaN and Inf are NaN
    for bad in (np.nan, np.inf, 1e6):
        assert np.isnan(nm.sin(T(bad))) and np.isnan(nm.cos(T(bad)))
    assert nm.exp(T(1e9)) == nm.exp(T(nm.exp_limit)) and np.isfinite(nm.exp(T(1e9)))
    assert np.isnan(nm.log(T(-1))) and np.isnan(nm.log(T(0)))
    # wrap: inside unchanged bit for bit, +pi maps to -pi
    inside = np.array([1e-30, -3.0, 3.0], dtype=nm.dtype)
    assert (nm.wrap(inside) == inside).all()
    assert nm.wrap(nm.pi) == -nm.pi


@pytest.fixture(scope="module", params=["float", "double"])
def native(request):
    config = Config().with_overrides(**{"learning.features": 5})
    from lmsel.exact.spec import firmware_spec
    from lmsel.features import FeatureSpec
    from lmsel.tasks import make_task

    task = make_task(config)
    # the log function is only generated for the entropy feature: build a 5-feature library
    features = FeatureSpec.for_scenario(5, config, task)
    spec = firmware_spec(config, task, features, np.zeros(22), request.param, "zeros")
    return build(spec)


def test_c_math_is_bit_identical_to_the_model(native):
    nm = native.spec.numerics
    data = inputs(native.spec.scalar)
    lib, ffi = native.lib, native.ffi
    pair = ffi.new("lmsel_scalar[2]")
    count = 3000
    angles = np.concatenate([data["angle"][:count], nm.array([np.pi, -np.pi, 0.0, 1e-30])])
    sin, cos = nm.sincos(angles)
    for i, a in enumerate(angles):
        lib.lmsel_sincos(a, pair, pair + 1)
        assert nm.T(pair[0]).tobytes() == sin[i].tobytes(), f"sin({a!r})"
        assert nm.T(pair[1]).tobytes() == cos[i].tobytes(), f"cos({a!r})"
    y, x = data["y"][:count], data["x"][:count]
    expected = nm.atan2(y, x)
    got = np.array([lib.lmsel_atan2(a, b) for a, b in zip(y, x, strict=True)], dtype=nm.dtype)
    assert got.tobytes() == expected.tobytes()
    for name, values in (("exp", data["exp"]), ("log", data["log"]), ("wrap", data["angle"])):
        expected = getattr(nm, name)(values[:count])
        got = np.array([getattr(lib, f"lmsel_{name}")(v) for v in values[:count]], nm.dtype)
        assert got.tobytes() == expected.tobytes(), name
    z = data["exp"][:count] / nm.T(10)
    got = np.array([lib.lmsel_sigmoid(v) for v in z], nm.dtype)
    assert got.tobytes() == nm.sigmoid(z).tobytes()
