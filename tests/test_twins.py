"""Every C function of the templates names its Python twin, and the twin exists.

The exact engine is the specification of the generated C, function by function. The line
directly above each C function definition is ``/* twin: <module>.<attribute path> */``,
naming the Python it must equal bit for bit (``lmsel.exact.firmware.FirmwareModel.update``
for ``lmsel_update``). The templates are rendered in configurations that switch on every
conditional function (float and double, with and without a network or a built-in heuristic,
2, 4 and 5 features, gate on and off, the robust update and the initialisation noise scale on),
and both sides are parsed: a C function without a twin
line, a twin that does not import, and a function of the public headers without a twinned
definition all fail.
"""

import importlib
import re

import numpy as np
import pytest
from lmsel.codegen.generate import render_c, render_sim

from lmsel.compression.network import parameter_count
from lmsel.config import Config
from lmsel.exact.selectors import FirmwareHeuristic
from lmsel.exact.spec import firmware_spec
from lmsel.features import FeatureSpec
from lmsel.tasks import make_task

TWIN = re.compile(r"^/\* twin: ([A-Za-z_][\w.]*) \*/$")
# A definition: a return type at column 0, the name, the parameters (maybe over several
# lines), then the body's brace alone on the next line.
DEFINITION = re.compile(r"^(?![#/ ]|typedef\b)[^\n;=(]*?\b(\w+)\(([^;{}]*?)\)\n\{$", re.M)
DECLARATION = re.compile(r"^(?![#/ ]|typedef\b)[^\n;=(]*?\b(lmsel_\w+)\([^;{}]*?\);", re.M)
SOURCES = ("lmsel.c", "sim.c")
HEADERS = ("lmsel.h", "lmsel_sim.h")


ROBUST = {"filter.robust_probability": 0.9, "filter.init_noise_scale": 2.0}


def _spec(scalar, features, network, gate, robust=False):
    """``network``: True (a network), False (external only) or a built-in heuristic's name;
    ``robust``: the robust update and an initialisation noise scale on."""
    config = Config().with_overrides(
        **{"learning.features": features, "filter.gate_probability": gate},
        **(ROBUST if robust else {}),
    )
    task = make_task(config)
    spec = FeatureSpec.for_scenario(features, config, task)
    theta = np.linspace(-1.0, 1.0, parameter_count(features)) if network is True else None
    heuristic = FirmwareHeuristic(network, 4.0, 0.5, 3) if isinstance(network, str) else None
    return firmware_spec(config, task, spec, theta, scalar, heuristic=heuristic)


CONFIGURATIONS = [
    (scalar, features, network, gate, robust)
    for scalar in ("float", "double")
    for features, network, gate, robust in (
        (2, False, 0.0, False),
        (4, True, 0.99, False),
        (5, True, 0.0, False),
        (5, False, 0.99, False),
        (4, "random", 0.0, False),
        (2, "equidistant", 0.0, False),
        (4, True, 0.99, True),
    )
]


def definitions(text: str) -> dict[str, str | None]:
    """C function name -> the twin named on the line directly above it (None if missing)."""
    found = {}
    for match in DEFINITION.finditer(text):
        above = text[: match.start()].rstrip("\n").rsplit("\n", 1)[-1]
        twin = TWIN.match(above)
        found[match[1]] = twin[1] if twin else None
    bodies = len(re.findall(r"^\{$", text, re.M))
    assert bodies == len(found), f"{bodies} function bodies but {len(found)} definitions parsed"
    return found


def resolve(path: str):
    """Import the longest module prefix of ``path`` and getattr the rest."""
    parts = path.split(".")
    for cut in range(len(parts) - 1, 0, -1):
        try:
            target = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for name in parts[cut:]:
            target = getattr(target, name)
        return target
    raise ImportError(path)


def _rendered(configuration) -> dict[str, str]:
    spec = _spec(*configuration)
    return {**render_c(spec), **render_sim(spec)}


@pytest.fixture(scope="module")
def rendered():
    return {configuration: _rendered(configuration) for configuration in CONFIGURATIONS}


def test_every_c_function_names_a_python_twin_that_exists(rendered):
    twins: dict[str, str] = {}
    missing, unresolved = set(), set()
    for files in rendered.values():
        for source in SOURCES:
            for function, twin in definitions(files[source]).items():
                if twin is None:
                    missing.add(f"{source}: {function}")
                    continue
                assert twins.setdefault(f"{source}: {function}", twin) == twin
                try:
                    assert callable(resolve(twin))
                except (ImportError, AttributeError, AssertionError):
                    unresolved.add(f"{source}: {function} -> {twin}")
    assert not missing, f"C functions without a twin comment: {sorted(missing)}"
    assert not unresolved, f"twins that do not exist: {sorted(unresolved)}"
    # the conditional functions were rendered at least once
    conditional = (
        "lmsel_log", "lmsel_real_to_bits", "pose_entropy", "sim_sincos", "lmsel_seed",
        "inflate_outliers",
    )  # fmt: skip
    for function in conditional:
        assert any(key.endswith(f": {function}") for key in twins), function
    assert twins["lmsel.c: lmsel_update"] == "lmsel.exact.firmware.FirmwareModel.update"


def test_every_public_function_is_defined_with_a_twin(rendered):
    for configuration, files in rendered.items():
        defined = {}
        for source in SOURCES:
            defined.update(definitions(files[source]))
        for header in HEADERS:
            for function in DECLARATION.findall(files[header]):
                assert function in defined, f"{configuration} {header}: {function} not defined"
                assert defined[function], f"{configuration} {header}: {function} has no twin"


def test_the_checker_catches_a_missing_or_a_wrong_twin():
    text = (
        "/* twin: lmsel.exact.firmware.FirmwareModel.cholesky */\n"
        "static int cholesky(T *a, int32_t stride,\n                    int32_t d)\n{\n}\n\n"
        "/* a comment, but no twin */\nstatic T min2(T a, T b)\n{\n}\n\n"
        "/* twin: lmsel.exact.firmware.FirmwareModel.no_such_function */\n"
        "void lmsel_x(void)\n{\n}\n"
    )
    found = definitions(text)
    assert found == {
        "cholesky": "lmsel.exact.firmware.FirmwareModel.cholesky",
        "min2": None,
        "lmsel_x": "lmsel.exact.firmware.FirmwareModel.no_such_function",
    }
    resolve(found["cholesky"])
    with pytest.raises(AttributeError):
        resolve(found["lmsel_x"])
