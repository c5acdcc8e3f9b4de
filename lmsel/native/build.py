"""Compile a firmware configuration into a cffi extension module (API mode), cached.

The module is built from the very files ``lmsel export`` writes, with the flags the firmware
must use (:data:`FIRMWARE_FLAGS`). Builds are cached under ``$LMSEL_CACHE`` (default
``~/.cache/lmsel``), keyed by the generated sources, the flags and the compiler, and written
atomically so that parallel test workers can share them. Before a module is used, its
``lmsel_get_build_info`` must report the layout this lmsel expects (:func:`check_abi`).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import sys
import sysconfig
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmsel.codegen.generate import render_c, render_sim
from lmsel.errors import UserError
from lmsel.exact.spec import FORMAT_VERSION, FirmwareSpec

FIRMWARE_FLAGS = ("-std=c99", "-ffp-contract=off", "-fno-fast-math")
# For the shared object only: the optimisation level, and no ELF interposition, so that the
# library's public functions (lmsel_atan2, lmsel_sincos, ...) inline into their callers as they
# do in a statically linked firmware. Neither changes a result.
SHARED_OBJECT_FLAGS = ("-O3", "-fno-semantic-interposition")
SANITIZER_FLAGS = (
    "-fsanitize=address,undefined",
    "-fno-sanitize-recover=all",
    "-fno-omit-frame-pointer",
    "-g",
)


class BuildError(UserError):
    """The generated C could not be compiled here (no C compiler, or a broken one)."""


class AbiMismatch(RuntimeError):
    """A compiled library does not describe itself as the spec it was built from."""


@dataclass
class NativeModule:
    spec: FirmwareSpec
    ffi: object
    lib: object
    path: Path


def cache_dir() -> Path:
    return Path(os.environ.get("LMSEL_CACHE", Path.home() / ".cache" / "lmsel"))


def cdef(spec: FirmwareSpec) -> str:
    """The declarations cffi needs, with the sizes of this configuration spelled out."""
    s = spec
    return f"""
typedef {s.scalar} lmsel_scalar;
typedef int lmsel_status;
typedef struct {{ ...; }} lmsel_scratch;
typedef struct {{
    lmsel_scalar mean[{s.state_dim}];
    lmsel_scalar cov[{s.packed_size}];
    int32_t n_landmarks;
    int32_t slot_id[{s.capacity}];
    {s.slot_dtype.name}_t status[{s.n_ids}];
    lmsel_scalar v, w;
    lmsel_scalar travelled;
    int32_t leg;
    int32_t done;
    uint32_t n_gated;
    ...;
}} lmsel_state;
typedef struct {{
    lmsel_scalar v, w;
    lmsel_scalar x, y, theta;
    int32_t done;
    int32_t n_decisions;
    int16_t decision_id[{s.n_ids}];
    uint8_t accepted[{s.n_ids}];
}} lmsel_output;
typedef struct {{
    int32_t format_version;
    int32_t scalar_bytes;
    int32_t capacity;
    int32_t state_dim;
    int32_t n_ids;
    int32_t feature_count;
    int32_t has_network;
    uint32_t state_bytes;
    const char *fingerprint;
}} lmsel_build_info;
typedef int (*lmsel_decide_fn)(void *user, int32_t landmark, const lmsel_scalar *features);
void lmsel_get_build_info(lmsel_build_info *info);
lmsel_status lmsel_init(lmsel_state *state);
lmsel_status lmsel_init_at(lmsel_state *state, lmsel_scalar x, lmsel_scalar y, lmsel_scalar theta);
lmsel_status lmsel_step(lmsel_state *state, int32_t count, const int32_t *ids,
                        const lmsel_scalar *ranges, const lmsel_scalar *bearings,
                        lmsel_output *out);
lmsel_status lmsel_step_external(lmsel_state *state, int32_t count, const int32_t *ids,
                                 const lmsel_scalar *ranges, const lmsel_scalar *bearings,
                                 lmsel_decide_fn decide, void *user, lmsel_output *out);
lmsel_status lmsel_observe(lmsel_state *state, int32_t count, const int32_t *ids,
                           const lmsel_scalar *ranges, const lmsel_scalar *bearings,
                           const lmsel_scalar *goal, int32_t allow_selection,
                           lmsel_decide_fn decide, void *user, lmsel_output *out);
lmsel_status lmsel_predict(lmsel_state *state, lmsel_scalar v, lmsel_scalar w, lmsel_scalar dt);
lmsel_status lmsel_update(lmsel_state *state, int32_t count, const int32_t *ids,
                          const lmsel_scalar *ranges, const lmsel_scalar *bearings);
lmsel_status lmsel_add_landmark(lmsel_state *state, int32_t id, lmsel_scalar range,
                                lmsel_scalar bearing);
lmsel_status lmsel_features(lmsel_state *state, lmsel_scalar range, lmsel_scalar bearing,
                            lmsel_scalar *features);
lmsel_status lmsel_select(const lmsel_scalar *features, int32_t *accept);
lmsel_scalar lmsel_rint(lmsel_scalar x);
lmsel_scalar lmsel_floor(lmsel_scalar x);
lmsel_scalar lmsel_wrap(lmsel_scalar a);
lmsel_scalar lmsel_wrap_near(lmsel_scalar a);
void lmsel_sincos(lmsel_scalar x, lmsel_scalar *sin_out, lmsel_scalar *cos_out);
lmsel_scalar lmsel_atan2(lmsel_scalar y, lmsel_scalar x);
lmsel_scalar lmsel_exp(lmsel_scalar x);
lmsel_scalar lmsel_sigmoid(lmsel_scalar z);
{"lmsel_scalar lmsel_log(lmsel_scalar x);" if s.uses_log else ""}
typedef struct {{
    double x, y, theta;
    int32_t step;
    int32_t cap;
    int32_t rows_available;
    int32_t status;
    int32_t done;
    int32_t n_decisions;
}} lmsel_sim;
int32_t lmsel_sim_run(lmsel_state *st, lmsel_sim *sim, const double *landmarks,
                      const double *motion_noise, const double *sensor_noise,
                      lmsel_decide_fn decide, void *user, double *true_xy, double *est_xy,
                      int32_t *decision_step, int16_t *decision_id, uint8_t *accepted,
                      uint64_t *state_hash);
extern "Python" int lmsel_python_decide(void *user, int32_t landmark, const lmsel_scalar *features);
"""


def _key(spec: FirmwareSpec, files: dict[str, str], flags: tuple[str, ...]) -> str:
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    digest.update(cdef(spec).encode())
    digest.update(" ".join(flags).encode())
    digest.update(
        sysconfig.get_config_var("CC").encode() if sysconfig.get_config_var("CC") else b""
    )
    digest.update(sys.version.encode())
    return digest.hexdigest()[:20]


def build(spec: FirmwareSpec, sanitize: bool = False) -> NativeModule:
    """Generate, compile (or reuse from the cache) and load the extension for ``spec``."""
    import cffi

    files = {**render_c(spec), **render_sim(spec)}
    flags = FIRMWARE_FLAGS + SHARED_OBJECT_FLAGS + (SANITIZER_FLAGS if sanitize else ())
    key = _key(spec, files, flags)
    name = f"_lmsel_fw_{key}"
    root = cache_dir() / "ffi"
    target = root / key
    suffix = sysconfig.get_config_var("EXT_SUFFIX")
    library = target / f"{name}{suffix}"
    if not library.exists():
        root.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f"{key}-", dir=root))
        try:
            for file_name, text in files.items():
                (work / file_name).write_text(text)
            ffi = cffi.FFI()
            ffi.cdef(cdef(spec))
            ffi.set_source(
                name,
                '#include "lmsel_sim.h"\n',
                sources=[str(work / "lmsel.c"), str(work / "sim.c")],
                include_dirs=[str(work)],
                extra_compile_args=list(flags),
                extra_link_args=list(SANITIZER_FLAGS[:1]) if sanitize else [],
            )
            try:
                ffi.compile(tmpdir=str(work), verbose=False)
            except Exception as exc:  # no compiler, or one that refuses the flags
                detail = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc)
                raise BuildError(f"cannot compile the firmware with cffi: {detail}") from None
            try:
                os.rename(work, target)  # atomic: another worker may have won the race
            except OSError:
                pass
            else:
                work = None
        finally:
            if work is not None:
                shutil.rmtree(work, ignore_errors=True)
    module = _load(name, library)
    native = NativeModule(spec, module.ffi, module.lib, target)
    check_abi(native)
    return native


def _load(name: str, path: Path):
    if name in sys.modules:
        return sys.modules[name]
    module_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    sys.modules[name] = module
    return module


def check_abi(native: NativeModule) -> None:
    """Refuse a library whose self-description differs from the spec's."""
    ffi, lib, spec = native.ffi, native.lib, native.spec
    info = ffi.new("lmsel_build_info *")
    lib.lmsel_get_build_info(info)
    scalar_bytes = np.dtype(spec.numerics.dtype).itemsize
    expected = {
        "format_version": FORMAT_VERSION,
        "scalar_bytes": scalar_bytes,
        "capacity": spec.capacity,
        "state_dim": spec.state_dim,
        "n_ids": spec.n_ids,
        "feature_count": spec.feature_count,
        "has_network": int(spec.has_network),
        "state_bytes": ffi.sizeof("lmsel_state"),
    }
    got = {name: getattr(info, name) for name in expected}
    fingerprint = ffi.string(info.fingerprint).decode()
    if got != expected or fingerprint != spec.fingerprint():
        raise AbiMismatch(
            f"library at {native.path} reports {got} / {fingerprint}, expected {expected} / "
            f"{spec.fingerprint()}"
        )
