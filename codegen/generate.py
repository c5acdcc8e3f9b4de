"""Render a firmware configuration into a backend's files, byte-for-byte reproducibly.

Everything specific to the target language comes from a :class:`~lmsel.codegen.backends.Backend`
(default: C99, the only one today): its template folder, the files it renders, its literal
printer and its type names. :func:`render_c`, :func:`render_sim` and :func:`write_c` are the
C backend's entry points, kept for their callers.

The Environment is strict (StrictUndefined: a missing value is an error, never an empty
string), trims blocks, and keeps the trailing newline. Every real constant is emitted as an
exact literal of the scalar type (a hex float in C), so the C holds the very values the Python
model computes with (``lmsel.exact.spec``). Banners name the lmsel version, the template and the
configuration's fingerprint, and carry no timestamp: generating twice gives identical bytes.
"""

from __future__ import annotations

import math
import re
from functools import cache
from importlib import resources
from pathlib import Path

import jinja2
import numpy as np
from lmsel.codegen.backends import C_BACKEND, Backend, c_literal, get_backend
from lmsel.codegen.sim_codes import SimCode
from lmsel.codegen.template_cache import CompiledTemplates

from lmsel.config import NOISE_PERIOD
from lmsel.engines import LANDMARK_REJECTED, LANDMARK_UNSEEN
from lmsel.errors import UserError, shown
from lmsel.exact.selectors import SelectorKind
from lmsel.exact.spec import FirmwareSpec
from lmsel.exact.status import Status
from lmsel.io import cache_dir

# The C backend's files (output file -> template), kept for existing callers.
C_FILES = C_BACKEND.firmware_files
SIM_FILES = C_BACKEND.sim_files

__all__ = [
    "C_BACKEND",
    "C_FILES",
    "SIM_FILES",
    "Backend",
    "c_literal",
    "check_prefix",
    "context",
    "get_backend",
    "render",
    "render_c",
    "render_check",
    "render_package",
    "render_sim",
    "with_prefix",
    "write",
    "write_c",
]


def _backend(backend: Backend | str) -> Backend:
    return get_backend(backend) if isinstance(backend, str) else backend


def horner(coeffs: list[str], z: str) -> str:
    """c0 + z * (c1 + z * (...)), the evaluation order of Numerics.horner."""
    text = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        text = f"{c} + {z} * ({text})"
    return text


@cache
def environment(template_dir: str = C_BACKEND.template_dir) -> jinja2.Environment:
    """One Environment per process and template folder: it caches compiled templates, and
    compiling them is most of the cost of rendering (an evaluation piece renders its
    firmware to find its build); between processes they are kept in lmsel's cache."""
    templates = resources.files("lmsel.codegen") / "templates" / template_dir
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates)),
        bytecode_cache=CompiledTemplates(cache_dir()),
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


def math_constants(
    spec: FirmwareSpec, scalar: str | None = None, backend: Backend = C_BACKEND
) -> dict:
    """The Numerics constants of a scalar type, as the backend's literals, for math.c.j2."""
    from lmsel.exact.numerics import numerics

    scalar = scalar or spec.scalar
    nm = numerics(scalar)

    def lit(v):
        return backend.literal(v, scalar)

    return {
        **{name: lit(getattr(nm, name)) for name in MATH_REALS},
        **{name: [lit(v) for v in getattr(nm, name)] for name in MATH_SERIES},
        "exp_limit": lit(nm.T(nm.exp_limit)),
        "precision": nm.precision,
        "exponent_bias": nm.exponent_bias,
        "exponent_shift": nm.exponent_shift,
        "exponent_mask": hex(nm.exponent_mask),
        "mantissa_mask": backend.unsigned_literal((1 << nm.exponent_shift) - 1, scalar),
        "nan": backend.nan[scalar],
        "uint": backend.int_type(nm.uint_type),
        "int": backend.int_type(nm.int_type),
        "with_log": spec.uses_log,
    }


def _decimal(value) -> str:
    """A constant in decimal for a reader (the hex literal beside it is the exact value)."""
    return str(np.float32(value)) if np.dtype(type(value)) == np.float32 else repr(float(value))


def _status_rows() -> list[dict]:
    """The status enum for lmsel.h, each member with its description (lmsel.exact.status)."""
    return [{"name": s.name, "value": s.value, "comment": s.description} for s in Status]


def context(spec: FirmwareSpec, backend: Backend = C_BACKEND) -> dict:
    """The values every template of ``backend`` renders from, for one configuration."""

    def lit(v):
        return backend.literal(v, spec.scalar)

    def literals(network):
        if network is None:
            return None
        return {
            "w1": [[lit(v) for v in row] for row in network["w1"]],
            "b1": [lit(v) for v in network["b1"]],
            "w2": [lit(v) for v in network["w2"]],
            "b2": lit(network["b2"]),
        }

    replace = spec.replacement.features if spec.replaces else None
    names = [*spec.features.names, *(replace.names if replace else ())]
    return {
        "backend": backend,
        "spec": spec,
        "info": spec.describe(),
        "fingerprint": spec.fingerprint(),
        "constants": {name: lit(v) for name, v in spec.constants().items()},
        "decimals": {name: _decimal(v) for name, v in spec.constants().items()},
        "m": math_constants(spec, backend=backend),
        "statuses": _status_rows(),
        "unseen": LANDMARK_UNSEEN,
        "rejected": LANDMARK_REJECTED,
        "subgoals": [(lit(x), lit(y)) for x, y in spec.subgoals()],
        "feature_low": [lit(v) for v in spec.feature_low()],
        "feature_span": [lit(v) for v in spec.feature_span()],
        "feature_high": [lit(v) for v in spec.feature_high()],
        "network": literals(spec.network()),
        "replace_network": literals(spec.replace_network()),
        "replace_feature_low": [lit(v) for v in spec.feature_low(replace)] if replace else [],
        "replace_feature_span": [lit(v) for v in spec.feature_span(replace)] if replace else [],
        "replace_feature_high": [lit(v) for v in spec.feature_high(replace)] if replace else [],
        # farthest_behind: the replacement's proposer, and the feature b_max
        "needs_behind": spec.replaces or "b_max" in names,
        "selector_kinds": list(SelectorKind),
        "uniform_scale": lit(2.0**-spec.numerics.precision),
        "sub_dims": [5, *(3 + 2 * k for k in range(1, spec.update_batch + 1) if 3 + 2 * k != 5)],
        "max_sub": max(5, spec.max_sub_dim),
        "with_log": spec.uses_log,
        "scalar_type": backend.scalar_type(spec.scalar),
        "slot_type": backend.int_type(spec.slot_dtype),
    }


def _render(backend: Backend, files, ctx: dict) -> dict[str, str]:
    env = environment(backend.template_dir)
    return {
        name: env.get_template(template).render(file=name, template=template, **ctx)
        for name, template in files.items()
    }


def render(spec: FirmwareSpec, backend: Backend | str = C_BACKEND) -> dict[str, str]:
    """The firmware's files of one configuration in one backend: file name -> contents."""
    backend = _backend(backend)
    return _render(backend, backend.firmware_files, context(spec, backend))


def package_context(spec: FirmwareSpec, check_steps: int = 0) -> dict:
    """What the example and the build packages render from, beside :func:`context`."""
    c = spec.config
    (ax, ay), (bx, by) = c.world.start, c.world.goal
    theta = math.atan2(by - ay, bx - ax)
    v, w = 0.4, 0.15  # the example robot's slow left curve (robot.c.j2)
    radius = v / w
    cx, cy = ax - radius * math.sin(theta), ay + radius * math.cos(theta)
    count = min(spec.n_ids, 12)
    sensor_ids = spec.id_map if spec.id_map is not None else range(spec.n_ids)
    ring = min(radius + 0.5 * c.sensor.max_range, radius + 4.0)
    markers = [
        {
            "x": cx + ring * math.cos(2 * math.pi * k / count),
            "y": cy + ring * math.sin(2 * math.pi * k / count),
            "id": int(sensor_ids[k]),
        }
        for k in range(count)
    ]
    return {
        "markers": markers,
        "rate_hz": 20.0,
        "periods": 1200,
        "start": (ax, ay, theta),
        "max_range": c.sensor.max_range,
        "half_fov": min(0.5 * c.sensor.fov, math.pi),
        "noise_period": NOISE_PERIOD,
        "d_est_high": dict(zip(spec.features.names, spec.features.high, strict=True)).get("d_est"),
        "with_check": check_steps > 0,
        "check_steps": check_steps,
    }


def render_package(
    spec: FirmwareSpec,
    backend: Backend | str = C_BACKEND,
    check_steps: int = 0,
    prefix: str = "lmsel",
) -> dict[str, str]:
    """Everything `lmsel export` writes: the firmware, its example and build packages
    (``check_steps``: the golden calls of --with-check, which the README names)."""
    backend = _backend(backend)
    ctx = {**context(spec, backend), **package_context(spec, check_steps), "prefix": prefix}
    return {
        **_render(backend, backend.firmware_files, ctx),
        **_render(backend, backend.package_files, ctx),
    }


PREFIX = re.compile(r"[a-z][a-z0-9]*(_[a-z0-9]+)*")
FILE_NAME = re.compile(r"^lmsel(\.[ch]|_config\.h)$")  # the firmware's files, under --prefix


# The headers of the C standard library (C11): an export's PREFIX.h must not be one of them
C_STANDARD_HEADERS = frozenset(
    "assert complex ctype errno fenv float inttypes iso646 limits locale math setjmp signal "
    "stdalign stdarg stdatomic stdbool stddef stdint stdio stdlib stdnoreturn string tgmath "
    "threads time uchar wchar wctype".split()
)


# Prefixes whose names (NAME_status, NAME_init, NAME_OK, ...) are already the C library's or
# POSIX's, or the on-target check's: the export would not compile beside them (found by trying
# each; a hostile-input hunt of 2026-12-24).
PREFIX_CLASHES = {
    **dict.fromkeys(("f", "r", "w", "x"), "<unistd.h>'s F_OK, R_OK, W_OK and X_OK"),
    **dict.fromkeys(("cnd", "mtx", "thrd", "tss"), "C11 <threads.h>'s cnd_init, mtx_init, ..."),
    "sem": "POSIX <semaphore.h>'s sem_init",
    "si": "<signal.h>'s si_status macro",
    **dict.fromkeys(("golden", "golden_vectors"), "the names of --with-check's golden vectors"),
}


# Beginnings of names the C library and POSIX reserve, where the export's PREFIX_init,
# PREFIX_status, ... meet theirs (pthread_mutex gives pthread_mutex_init, posix_spawnattr
# posix_spawnattr_init, inet6_opt inet6_opt_init, atomic atomic_init, C11's macro): every
# export name begins PREFIX_, so the prefix and its underscore are compared (pthreadless and
# posix2 are free).
RESERVED_BEGINNINGS = {
    "pthread_": "POSIX <pthread.h>",
    "posix_": "POSIX (posix_spawnattr_init, ...)",
    "inet6_": "POSIX <netinet/in.h> (inet6_opt_init, ...)",
    "atomic_": "C11 <stdatomic.h> (atomic_init, ...)",
}

# Target names CMake reserves (policy CMP0037; "test" once CTest is on), and the libraries
# the export's CMakeLists.txt links (m: libm): it names its library target PREFIX, and
# would not configure ("Target m links to itself")
CMAKE_RESERVED_TARGETS = frozenset(
    "all clean depend edit_cache help install list_install_components package "
    "package_source rebuild_cache test m".split()
)


def check_prefix(prefix: str) -> str:
    """A symbol prefix for --prefix: a lower-case C identifier; UserError otherwise."""
    if not (isinstance(prefix, str) and PREFIX.fullmatch(prefix) and len(prefix) <= 24):
        raise UserError(
            f"--prefix: {shown(prefix)} is not a lower-case C identifier of at most 24 characters "
            "(letters, digits, single underscores; e.g. left_wheel)"
        )
    if prefix in C_STANDARD_HEADERS:
        raise UserError(
            f"--prefix: {shown(prefix)} would name the export's header {prefix}.h, which hides the "
            f"C standard library's <{prefix}.h> from every file built beside it"
        )
    if prefix in CMAKE_RESERVED_TARGETS:
        raise UserError(
            f"--prefix: {shown(prefix)} would name the export's CMake library target, a name CMake "
            "reserves or a library the export links (m); choose another (e.g. left_wheel)"
        )
    if prefix.endswith("_config"):
        other = prefix.removesuffix("_config")
        raise UserError(
            f"--prefix: {shown(prefix)} would name the export's header {prefix}.h, which is also "
            f"the configuration header of an export with --prefix {other}; the two could not "
            "be built together (choose another, e.g. left_wheel)"
        )
    if prefix.startswith("lmsel_"):  # its NAME_init is lmsel_..._init: a default export's
        raise UserError(
            f"--prefix: {shown(prefix)} begins with lmsel_, so its names ({prefix}_init, "
            f"{prefix.upper()}_...) may be those of an export without --prefix (e.g. "
            "lmsel_selector_init), which could not be linked beside it; choose another "
            "(e.g. left_wheel)"
        )
    for beginning, owner in RESERVED_BEGINNINGS.items():
        if f"{prefix}_".startswith(beginning):
            raise UserError(
                f"--prefix: {shown(prefix)} gives names beginning {beginning}, which {owner} "
                f"reserves ({prefix}_init would be one); choose another (e.g. left_wheel)"
            )
    if prefix in PREFIX_CLASHES:
        raise UserError(
            f"--prefix: {shown(prefix)} gives names that clash with {PREFIX_CLASHES[prefix]}; "
            "choose a longer prefix (e.g. left_wheel)"
        )
    return prefix


def with_prefix(files: dict[str, str], prefix: str = "lmsel") -> dict[str, str]:
    """The files with every public name's ``lmsel_`` / ``LMSEL_`` and the file names
    ``lmsel.h``, ``lmsel.c``, ``lmsel_config.h`` under ``prefix``, so that two exports link
    into one image (the harness's bare-metal support, ``lmsel_arm_``, keeps its name)."""
    prefix = check_prefix(prefix)
    if prefix == "lmsel":
        return dict(files)
    upper = prefix.upper()

    def rename(text: str) -> str:
        text = re.sub(r"\blmsel(?=[._][\w.]*\.j2\b)", "\0", text)  # template names keep theirs
        text = text.replace("arduino/lmsel/", f"arduino/{prefix}/")
        text = re.sub(r"\blmsel_(?!arm_)", f"{prefix}_", text)
        text = re.sub(r"\bLMSEL_(?!ARM\b)", f"{upper}_", text)
        text = re.sub(r"\blmsel\.([ch])\b", rf"{prefix}.\1", text)
        return text.replace("\0", "lmsel")

    def rename_path(name: str) -> str:  # lmsel/ and lmsel.h, lmsel.c, lmsel_config.h
        parts = name.split("/")
        parts = [prefix if p == "lmsel" else re.sub(FILE_NAME, rf"{prefix}\1", p) for p in parts]
        return "/".join(parts)

    return {rename_path(name): rename(text) for name, text in files.items()}


def render_check(backend: Backend | str = C_BACKEND) -> dict[str, str]:
    """The replay harness and the golden vectors' header, written beside golden vectors."""
    backend = _backend(backend)
    env = environment(backend.template_dir)
    return {name: env.get_template(t).render() for name, t in backend.check_files.items()}


def render_c(spec: FirmwareSpec) -> dict[str, str]:
    """File name -> contents, for one configuration, in C (:func:`render` with the C backend)."""
    return render(spec, C_BACKEND)


def world_constants(spec: FirmwareSpec, backend: Backend = C_BACKEND) -> dict:
    """The simulated world's parameters (true noise, not the filter's belief), as doubles."""
    from lmsel.config import noise_factor
    from lmsel.exact.world import TURN_EPSILON

    c = spec.config
    robot, sensor = c.robot, c.sensor

    def lit(v):
        return backend.literal(float(v), "double")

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
        "noise_factor": lit(noise_factor(robot.dt)),
        "dt": lit(robot.dt),
        "turn_epsilon": lit(TURN_EPSILON),
    }


def render_sim(spec: FirmwareSpec, backend: Backend | str = C_BACKEND) -> dict[str, str]:
    """The c engine's episode loop (world + firmware), compiled with the firmware by lmsel.

    The world computes in double whatever the firmware's scalar type is."""
    backend = _backend(backend)
    ctx = context(spec, backend)
    md = dict(math_constants(spec, "double", backend), with_log=False)
    ctx.update(md=md, world=world_constants(spec, backend), sim_codes=list(SimCode))
    return _render(backend, backend.sim_files, ctx)


def write(
    spec: FirmwareSpec,
    out: Path,
    backend: Backend | str = C_BACKEND,
    package: bool = False,
    check_steps: int = 0,
    prefix: str = "lmsel",
    extra: dict[str, str] | None = None,
    inputs=(),
) -> list[Path]:
    """Write the firmware files of ``backend`` into ``out`` (created if needed), with the
    example and build packages when ``package`` and the files ``extra`` (name -> text, e.g.
    the on-target check); the paths. See :func:`write_export`."""
    if package:
        files = render_package(spec, backend, check_steps, prefix)
    else:
        files = render(spec, backend)
    return write_export(Path(out), with_prefix(files, prefix) | (extra or {}), inputs)


# An export folder's record of the files the export wrote (JSON), so that the next export
# into it can remove those it no longer writes.
EXPORT_MANIFEST = ".lmsel-export.json"


def write_export(out: Path, files: dict[str, str], inputs=()) -> list[Path]:
    """Write ``files`` (relative name -> text) into ``out``, every path checked before the
    first is written (``io.output_tree``: a folder in the way, an input of the command). The
    files an earlier export into ``out`` wrote (its manifest) and this one does not are
    removed, with the folders that leaves empty: a second export with another prefix, or
    without --with-check, would otherwise leave the first one's sources, which the new
    CMakeLists.txt builds against the new ones. Nothing else in ``out`` is touched."""
    import json

    from lmsel.io import (
        atomic_write_all,
        folder_held,
        make_dir,
        output_tree,
        read_json,
        signals_deferred,
        text_writer,
    )  # fmt: skip

    output_tree(out, [*files, EXPORT_MANIFEST], "--out", inputs)
    manifest = out / EXPORT_MANIFEST
    try:
        earlier = read_json(manifest, "export manifest") if manifest.is_file() else {}
    except UserError:  # damaged: the earlier files stay, as before manifests
        earlier = {}
    listed = [
        name
        for name in (earlier.get("files", []) if isinstance(earlier, dict) else [])
        if isinstance(name, str) and _inside(out, name)
    ]
    stale = [name for name in listed if name not in files]
    for name in files:  # a file of the user's own where an export's goes: never replaced
        if name not in listed and not ours_or_absent(out / name):
            raise UserError(
                f"--out {out}: {name} is there already and no lmsel export wrote it (it is "
                f"not in {EXPORT_MANIFEST} and has no lmsel banner); move it, or choose "
                "another --out"
            )
    make_dir(out)
    # held: two exports at once would interleave their renames into one mixed tree; signals
    # deferred: a SIGTERM mid-way left half the old firmware, half the new
    with folder_held(out):
        for name in files:
            make_dir((out / name).parent)
        with signals_deferred():
            # every file written whole before any replaces its old one: a full disk fails first
            written = atomic_write_all(
                [(out / name, text_writer(text)) for name, text in files.items()]
                + [(manifest, text_writer(json.dumps({"files": sorted(files)}, indent=1) + "\n"))]
            )[:-1]
            for name in stale:
                path = out / name
                if path.is_file() and not path.is_symlink():
                    path.unlink()
                for folder in path.parents[: len(Path(name).parts) - 1]:
                    if folder.is_dir() and not any(folder.iterdir()):
                        folder.rmdir()
    return written


def ours_or_absent(path: Path) -> bool:
    """Whether ``path`` is no file yet, or one that lmsel wrote (an export from before the
    manifest, a replay harness): its banner says so near the top. A file of the user's own
    where lmsel would write one of its own is never replaced."""
    try:
        with open(path, "rb") as file:
            head = file.read(600).lower()
    except FileNotFoundError:
        return True
    except OSError:
        return False  # a folder in the way, unreadable: the output checks name it
    return b"generated by lmsel" in head or b"written by lmsel" in head


def _inside(out: Path, name: str) -> bool:
    """A manifest's name that stays inside ``out`` (an edited manifest may say ../x)."""
    path = Path(name)
    return not path.is_absolute() and ".." not in path.parts


def write_c(spec: FirmwareSpec, out: Path) -> list[Path]:
    """Write the C firmware files into ``out`` (created if needed); returns the paths."""
    return write(spec, out, C_BACKEND)
