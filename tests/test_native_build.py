"""The cffi build: declarations derived from the generated headers, and the build cache."""

import re

import cffi
import numpy as np
import pytest

from lmsel.compression.network import parameter_count
from lmsel.config import Config
from lmsel.exact.spec import firmware_spec
from lmsel.features import FeatureSpec
from lmsel.native import build as native_build
from lmsel.native.build import build, cdef, cdef_from_headers
from lmsel.native.request import spec_from_request
from lmsel.tasks import make_task


def _spec(scalar="float", features=4, network=True, capacity=10, gate=0.0):
    config = Config().with_overrides(
        **{
            "learning.features": features,
            "filter.capacity": capacity,
            "world.n_landmarks": max(50, capacity),
            "filter.gate_probability": gate,
        }
    )
    task = make_task(config)
    spec = FeatureSpec.for_scenario(features, config, task)
    theta = np.linspace(-1.0, 1.0, parameter_count(features)) if network else None
    return firmware_spec(config, task, spec, theta, scalar)


def _declared_functions(header: str) -> set[str]:
    return set(re.findall(r"^[\w ]*?\b(lmsel_\w+)\(", header, re.M))


@pytest.mark.parametrize("scalar", ["float", "double"])
@pytest.mark.parametrize(
    ("features", "network", "capacity", "gate"),
    [(2, False, 3, 0.99), (4, True, 10, 0.0), (5, True, 200, 0.99), (5, False, 1, 0.0)],
)
def test_the_cffi_declarations_are_the_headers_own(scalar, features, network, capacity, gate):
    """cffi parses them; every function of lmsel.h and lmsel_sim.h is declared with the
    header's own prototype; the sizes are this configuration's; only lmsel_scratch is
    opaque and only the Python callback is added."""
    from lmsel.codegen.generate import render_c, render_sim

    spec = _spec(scalar, features, network, capacity, gate)
    files = {**render_c(spec), **render_sim(spec)}
    text = cdef_from_headers(files)
    assert text == cdef(spec)
    cffi.FFI().cdef(text)
    functions = _declared_functions(files["lmsel.h"]) | _declared_functions(files["lmsel_sim.h"])
    assert functions == _declared_functions(text) - {"lmsel_python_decide"}
    assert ("lmsel_log" in functions) == (features >= 5)
    assert not re.search(r"#|/\*|//", text)
    sizes = re.findall(r"^#define (LMSEL_\w+) \d+", files["lmsel_config.h"], re.M)
    assert "LMSEL_STATE_DIM" in sizes and not any(re.search(rf"\b{s}\b", text) for s in sizes)
    assert f"lmsel_scalar mean[{spec.state_dim}];" in text
    assert f"lmsel_scalar cov[{spec.packed_size}];" in text
    assert f"lmsel_slot status[{spec.n_ids}];" in text
    assert f"typedef {spec.slot_dtype.name}_t lmsel_slot;" in text
    assert "typedef struct { ...; } lmsel_scratch;" in text
    assert text.count("...;") == 1 and text.count('extern "Python"') == 1


def test_a_header_construct_the_derivation_does_not_know_is_refused():
    from lmsel.codegen.generate import render_c, render_sim

    spec = _spec()
    files = {**render_c(spec), **render_sim(spec)}
    files["lmsel.h"] = files["lmsel.h"].replace("#ifdef __cplusplus", "#if LMSEL_WHATEVER", 1)
    with pytest.raises(ValueError, match="LMSEL_WHATEVER"):
        cdef_from_headers(files)


def test_the_build_is_cached_on_disk_and_reused(tmp_path, monkeypatch):
    """A fresh cache compiles once; the same spec again loads the stored library, whose
    self-description passes the ABI check; every header function is reachable."""
    monkeypatch.setenv("LMSEL_CACHE", str(tmp_path))
    compiles = []
    original = cffi.FFI.compile

    def counting(self, *args, **kwargs):
        compiles.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cffi.FFI, "compile", counting)
    spec = spec_from_request(Config().with_overrides(**{"filter.capacity": 2}), None, "double")
    first = build(spec)
    assert len(compiles) == 1 and first.path.parent == tmp_path / "ffi"
    second = build(spec)
    assert len(compiles) == 1 and second.path == first.path
    native_build.check_abi(second)
    from lmsel.codegen.generate import render_c

    for name in _declared_functions(render_c(spec)["lmsel.h"]):
        assert hasattr(second.lib, name), name
