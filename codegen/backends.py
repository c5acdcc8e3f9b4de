"""Code-generation backends: one frozen config object per target language.

In the manner of SymForce's per-language codegen configs, a :class:`Backend` names everything
that is specific to one target: its template folder (under ``codegen/templates``), the files
it renders (the firmware, and the c engine's simulation loop), how it prints a literal of the
scalar type, and the names of its types. :mod:`lmsel.codegen.generate` takes a backend and
holds nothing language-specific itself; the templates hold the syntax.

C99 (:data:`C_BACKEND`) is the only backend today. :func:`get_backend` resolves a target name,
as ``lmsel export --target NAME`` gives it, and refuses an unknown one in one line.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from lmsel.errors import UserError, shown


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


def _frozen(mapping: dict) -> Mapping:
    return MappingProxyType(dict(mapping))


@dataclass(frozen=True)
class Backend:
    """What one target language needs from the generator.

    ``literal(value, scalar)`` prints a real constant exactly in the scalar type ("float" or
    "double"); ``unsigned_suffix[scalar]`` ends an unsigned integer literal of the scalar's
    width and ``nan[scalar]`` is its quiet NaN. The type names are keyed by lmsel's scalar
    names (``scalar_types``) and by numpy integer dtype names (``int_types``: the slot type,
    and the integers of the scalar's width that the own math reinterprets bits with).
    """

    name: str  # the --target name
    template_dir: str  # folder under codegen/templates
    firmware_files: Mapping[str, str] = field(hash=False)  # output file -> template
    sim_files: Mapping[str, str] = field(hash=False)  # the c engine's episode loop
    # what `lmsel export` adds around the firmware: example, build packages (not compiled
    # by lmsel itself, so not part of the cffi build's key)
    package_files: Mapping[str, str] = field(hash=False)
    # the replay harness written beside golden vectors (static: no configuration in them)
    check_files: Mapping[str, str] = field(hash=False)
    literal: Callable[[object, str], str]
    scalar_types: Mapping[str, str] = field(hash=False)
    int_types: Mapping[str, str] = field(hash=False)
    unsigned_suffix: Mapping[str, str] = field(hash=False)
    nan: Mapping[str, str] = field(hash=False)

    def scalar_type(self, scalar: str) -> str:
        return self.scalar_types[scalar]

    def int_type(self, dtype) -> str:
        """The name of a numpy integer dtype (int8 ... uint64) in this language."""
        return self.int_types[np.dtype(dtype).name]

    def unsigned_literal(self, value: int, scalar: str) -> str:
        """A hex unsigned literal of the scalar's width, e.g. ``0x7fffffu``."""
        return hex(value) + self.unsigned_suffix[scalar]


C_BACKEND = Backend(
    name="c",
    template_dir="c",
    firmware_files=_frozen(
        {
            "lmsel_config.h": "lmsel_config.h.j2",
            "lmsel.h": "lmsel.h.j2",
            "lmsel.c": "lmsel.c.j2",
        }
    ),
    sim_files=_frozen({"lmsel_sim.h": "lmsel_sim.h.j2", "sim.c": "sim.c.j2"}),
    package_files=_frozen(
        {
            "README.md": "README.md.j2",
            "examples/robot.c": "robot.c.j2",
            "examples/robot.cpp": "robot.cpp.j2",
            "CMakeLists.txt": "CMakeLists.txt.j2",
            "cmake/config.cmake.in": "config.cmake.in.j2",
            "cmake/arm-none-eabi.cmake": "arm-none-eabi.cmake.j2",
            "library.json": "library.json.j2",
            "arduino/lmsel/library.properties": "library.properties.j2",
            "arduino/lmsel/src/lmsel.h": "lmsel.h.j2",
            "arduino/lmsel/src/lmsel_config.h": "lmsel_config.h.j2",
            "arduino/lmsel/src/lmsel.c": "lmsel.c.j2",
            "arduino/lmsel/examples/robot/robot.ino": "robot.ino.j2",
            "zephyr/module.yml": "module.yml.j2",
            "zephyr/CMakeLists.txt": "zephyr_CMakeLists.txt.j2",
            "zephyr/Kconfig": "Kconfig.j2",
        }
    ),
    check_files=_frozen({"replay.c": "replay.c.j2", "golden_vectors.h": "golden_vectors.h.j2"}),
    literal=c_literal,
    scalar_types=_frozen({"float": "float", "double": "double"}),
    int_types=_frozen(
        {f"{sign}int{bits}": f"{sign}int{bits}_t" for sign in ("", "u") for bits in (8, 16, 32, 64)}
    ),
    unsigned_suffix=_frozen({"float": "u", "double": "ull"}),
    nan=_frozen({"float": "NAN", "double": "((double)NAN)"}),
)

BACKENDS: Mapping[str, Backend] = _frozen({"c": C_BACKEND})
DEFAULT_BACKEND = "c"  # what `lmsel export` writes without --target


def get_backend(name: str) -> Backend:
    """The backend of a target name; a UserError names the known ones otherwise."""
    try:
        return BACKENDS[name]
    except (KeyError, TypeError):
        known = ", ".join(BACKENDS)
        raise UserError(f"--target: unknown target {shown(name)} (known: {known})") from None
