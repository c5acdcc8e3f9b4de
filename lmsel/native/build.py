"""Compile a firmware configuration into a cffi extension module (API mode), cached.

The module is built from the very files ``lmsel export`` writes, with the flags the firmware
must use (:data:`FIRMWARE_FLAGS`), and cffi's declarations are derived from those files' own
headers (:func:`cdef_from_headers`), so the two cannot disagree. Builds are cached under
``$LMSEL_CACHE`` (default ``~/.cache/lmsel``), keyed by the generated sources, the
declarations, the flags and the compiler, and written atomically so that parallel test
workers can share them. Before a module is used, its ``lmsel_get_build_info`` must report
the layout this lmsel expects (:func:`check_abi`).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import re
import select
import shutil
import sys
import sysconfig
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmsel.codegen.generate import render_c, render_sim
from lmsel.errors import UserError, clipped
from lmsel.exact.spec import FORMAT_VERSION, FirmwareSpec
from lmsel.io import cache_dir, read_input

FIRMWARE_FLAGS = ("-std=c99", "-ffp-contract=off", "-fno-fast-math")
# For the shared object only: the optimisation level, and no ELF interposition, so that the
# library's public functions (lmsel_atan2, lmsel_sincos, ...) inline into their callers as they
# do in a statically linked firmware. Neither changes a result. -O2, not -O3: a reproduction
# compiles a module per scenario and policy network (26 in `make run`), and -O3 doubled the
# compile (2.3 against 1.2 s of CPU per module) and gave no faster training: measured by hand
# on 2026-12-16, alternating the levels, bench_training's c run gave 808 and 678 episodes/s
# at -O3, 928 and 919 at -O2.
SHARED_OBJECT_FLAGS = ("-O2", "-fno-semantic-interposition")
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


# The generated headers cffi reads its declarations from, in include order, and the one that
# holds their sizes as integer #defines.
CDEF_HEADERS = ("lmsel.h", "lmsel_sim.h")
SIZES_HEADER = "lmsel_config.h"
# Structs whose layout Python never touches: declared opaque to cffi (the compiler knows them).
OPAQUE_STRUCTS = ("lmsel_scratch",)
# The one declaration that is cffi's, not the firmware's: the external selector's trampoline.
PYTHON_CALLBACK = (
    'extern "Python" int lmsel_python_decide(void *user, int32_t landmark, '
    "const lmsel_scalar *features);\n"
)
# Conditions in the headers, as they hold for cffi's C compiler (a C, not C++, compiler
# without -ffast-math); a condition not listed here is an error.
_PREPROCESSOR_TRUTH = {
    "#ifndef LMSEL_H": True,
    "#ifndef LMSEL_SIM_H": True,
    "#ifndef LMSEL_KNN_H": True,
    "#ifdef __cplusplus": False,
    "#if defined(__FAST_MATH__)": False,
}


def _strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def _preprocess(text: str, name: str) -> str:
    """The header's declarations: preprocessor lines dropped, and the lines of conditional
    blocks that do not hold (``#ifdef __cplusplus``, ...) with them."""
    kept, active = [], []
    for line in text.splitlines():
        directive = line.strip()
        if not directive.startswith("#"):
            if all(active):
                kept.append(line)
            continue
        if directive.startswith(("#if", "#ifdef", "#ifndef")):
            if directive not in _PREPROCESSOR_TRUTH:
                raise ValueError(f"{name}: cannot derive the cffi declarations past {directive!r}")
            active.append(_PREPROCESSOR_TRUTH[directive])
        elif directive.startswith("#else"):
            active[-1] = not active[-1]
        elif directive.startswith("#endif"):
            active.pop()
        elif directive.startswith("#error") and all(active):
            raise ValueError(f"{name}: {directive}")
        # #define and #include: the sizes are substituted below; the includes are these files
    return "\n".join(kept)


def integer_defines(header: str) -> dict[str, str]:
    """``LMSEL_*`` name -> digits, of the header's integer ``#define`` lines."""
    return dict(re.findall(r"^#define (LMSEL_\w+) (\d+)(?=\s|$)", header, re.M))


def header_declarations(header: str, name: str, sizes: dict[str, str]) -> str:
    """A generated header's declarations as cffi reads them: comments and preprocessor lines
    gone, the ``LMSEL_*`` integer sizes in ``sizes`` spelled out in the array bounds."""
    text = _preprocess(_strip_comments(header), name)
    text = re.sub(r"\bLMSEL_\w+\b", lambda m: sizes.get(m[0], m[0]), text)
    return "\n".join(line.rstrip() for line in text.splitlines() if line.strip())


def _make_opaque(text: str, struct: str) -> str:
    """``typedef struct { ... } struct;`` with its body replaced by cffi's ``...;``."""
    end = re.search(rf"\}}\s*{struct}\s*;", text)
    if end is None:
        raise ValueError(f"no typedef struct {struct} in the headers")
    depth, start = 0, end.start()
    while True:  # back to the brace that opens this body
        depth += {"}": 1, "{": -1}.get(text[start], 0)
        if depth == 0:
            break
        start -= 1
    return text[: start + 1] + " ...; " + text[end.start() :]


def cdef_from_headers(files: dict[str, str]) -> str:
    """The declarations cffi needs, derived from the generated headers themselves.

    ``files`` are the rendered firmware and sim files (:func:`lmsel.codegen.generate.render_c`,
    ``render_sim``). Comments and preprocessor lines go, the integer sizes of
    ``lmsel_config.h`` are substituted into the array bounds, the structs of
    :data:`OPAQUE_STRUCTS` become ``{ ...; }``, and the Python callback is appended. Every
    type and function cffi sees is thus the header's own, and cannot drift from it.
    """
    sizes = integer_defines(files[SIZES_HEADER])
    text = "\n".join(header_declarations(files[name], name, sizes) for name in CDEF_HEADERS)
    for struct in OPAQUE_STRUCTS:
        text = _make_opaque(text, struct)
    text = "\n".join(line.rstrip() for line in text.splitlines() if line.strip())
    return text + "\n" + PYTHON_CALLBACK


def cdef(spec: FirmwareSpec) -> str:
    """The declarations cffi needs for ``spec``, with its sizes spelled out."""
    return cdef_from_headers({**render_c(spec), **render_sim(spec)})


def _key(files: dict[str, str], declarations: str, flags: tuple[str, ...]) -> str:
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    digest.update(declarations.encode())
    digest.update(" ".join(flags).encode())
    digest.update(
        sysconfig.get_config_var("CC").encode() if sysconfig.get_config_var("CC") else b""
    )
    for name in _COMPILER_CHOICE:  # the compiler the environment names builds it
        digest.update(f"\0{name}={os.environ.get(name, '')}".encode())
    digest.update(sys.version.encode())
    return digest.hexdigest()[:20]


def build(spec: FirmwareSpec, sanitize: bool = False) -> NativeModule:
    """Generate, compile (or reuse from the cache) and load the extension for ``spec``."""
    files = {**render_c(spec), **render_sim(spec)}
    flags = FIRMWARE_FLAGS + SHARED_OBJECT_FLAGS + (SANITIZER_FLAGS if sanitize else ())
    module, target = compile_cached(
        "_lmsel_fw_", files, cdef_from_headers(files), "lmsel_sim.h", ("lmsel.c", "sim.c"),
        flags, sanitize, "the firmware",
    )  # fmt: skip
    native = NativeModule(spec, module.ffi, module.lib, target)
    check_abi(native)
    return native


def compile_cached(prefix: str, files: dict[str, str], declarations: str, header: str,
                   sources: tuple[str, ...], flags: tuple[str, ...], sanitize: bool,
                   what: str):  # fmt: skip
    """Compile ``files`` into a cffi extension in the cache, or reuse it; (module, folder).

    The folder is named by a hash of the files, declarations, flags, compiler and Python, so
    a changed input never meets a stale build; it is built in a temporary folder and renamed
    into place (atomic: a worker that loses the race uses the winner's). BuildError names
    ``what`` could not be compiled."""
    import cffi

    _check_compiler_choice(what)
    key = _key(files, declarations, flags)
    name = f"{prefix}{key}"
    root = cache_dir() / "ffi"
    target = root / key
    library = target / f"{name}{sysconfig.get_config_var('EXT_SUFFIX')}"

    def unusable(exc: OSError) -> BuildError:  # HOME a file, read-only, a name too long, ...
        return BuildError(
            f"cannot compile {what}: its cache {root} cannot be used ({exc.strerror}); "
            "set LMSEL_CACHE to a writable folder"
        )

    try:
        built = library.exists()
    except OSError as exc:
        raise unusable(exc) from None
    if built:
        if name in sys.modules or _intact(library):  # loaded here already, or whole
            try:
                return _load(name, library), target
            except (ImportError, OSError):  # damaged all the same: built again
                pass
        shutil.rmtree(target, ignore_errors=True)
    if not library.exists():
        try:
            root.mkdir(parents=True, exist_ok=True)
            work = Path(tempfile.mkdtemp(prefix=f"{key}-", dir=root))
        except OSError as exc:
            raise unusable(exc) from None
        try:
            try:
                for file_name, text in files.items():
                    (work / file_name).write_text(text)
            except OSError as exc:  # a full disk
                raise unusable(exc) from None
            ffi = cffi.FFI()
            ffi.cdef(declarations)
            ffi.set_source(
                name,
                f'#include "{header}"\n',
                sources=[str(work / source) for source in sources],
                include_dirs=[str(work)],
                extra_compile_args=list(flags),
                extra_link_args=list(SANITIZER_FLAGS[:1]) if sanitize else [],
            )
            output: list[bytes] = []  # what the compiler printed, if it ran
            try:
                with _compiler_output() as output, _own_flags():  # one build at a time
                    ffi.compile(tmpdir=str(work), verbose=False)
            except Exception as exc:  # no compiler, one that refuses the flags, a full TMPDIR
                printed = b"".join(output).decode(errors="replace")
                detail = _cause(printed) or _cause(str(exc)) or type(exc).__name__
                raise BuildError(f"cannot compile {what} with cffi: {detail}") from None
            if not (work / library.name).is_file():  # CC=/bin/true "succeeds"
                raise BuildError(
                    f"cannot compile {what}: the compiler (CC={os.environ.get('CC', 'default')!r}"
                    f", LDSHARED={os.environ.get('LDSHARED', 'default')!r}) wrote no library"
                )
            try:
                _drop_intermediates(work)
                digest = _digest(work / library.name)
                (work / (library.name + DIGEST_SUFFIX)).write_text(digest + "\n")
            except OSError as exc:  # a full disk
                raise unusable(exc) from None
            if target.exists() and not _intact(library):  # a damaged build's folder
                shutil.rmtree(target, ignore_errors=True)
            try:
                os.rename(work, target)
            except OSError:
                pass  # another process's build won the race: it is the same build
            else:
                work = None
        finally:
            if work is not None:
                shutil.rmtree(work, ignore_errors=True)
    return _load(name, library), target


# distutils adds these from the environment to every compile and link. The firmware's flags
# are its bit-exactness (-ffp-contract=off -fno-fast-math: CFLAGS=-ffast-math would undo
# them) and its ABI (CFLAGS=-m32, -Dfloat=double), and the cache key does not see them, so
# they are set aside while lmsel compiles. The compiler itself may be chosen (CC, LDSHARED):
# it is part of the key.
_FOREIGN_FLAGS = ("CFLAGS", "CPPFLAGS", "LDFLAGS", "ARFLAGS", "CCSHARED", "OPT", "BASECFLAGS")
_COMPILER_CHOICE = ("CC", "LDSHARED")


def _check_compiler_choice(what: str) -> None:
    """CC names the compiler (a wrapper before it, ccache gcc, is fine), not flags: CC='gcc
    -Dfloat=double' changed the C's types under cffi's declarations (a traceback), and flags
    there would undo the bit-exactness as CFLAGS would. An empty CC named no compiler."""
    if "CC" not in os.environ:
        return
    words = os.environ["CC"].split()
    flags = [word for word in words if word.startswith("-")]
    if not words or flags:
        shown_cc = clipped(repr(os.environ["CC"]), 80)
        why = "names no compiler" if not words else f"carries the flag {clipped(flags[0], 40)}"
        raise BuildError(
            f"cannot compile {what}: CC={shown_cc} {why}; CC names the compiler alone "
            "(lmsel compiles with its own flags, for the same bits everywhere)"
        )


@contextlib.contextmanager
def _own_flags():
    saved = {name: os.environ.pop(name) for name in _FOREIGN_FLAGS if name in os.environ}
    try:
        yield
    finally:
        os.environ.update(saved)


def _drop_intermediates(work: Path) -> None:
    """The object files of a finished build, and the folders they leave empty: distutils
    writes a source's object under a copy of its absolute path inside the build folder, and
    they were about 60% of the cache's bytes. The sources and the library stay."""
    for path in sorted(work.rglob("*.o")):
        path.unlink()
    for folder in sorted((p for p in work.rglob("*") if p.is_dir()), reverse=True):
        with contextlib.suppress(OSError):  # not empty: kept
            folder.rmdir()


DIGEST_SUFFIX = ".sha256"  # beside a cached library: the SHA-256 of its bytes when built


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class _Damaged(Exception):
    """A cache file that is no regular file of bounded size (lmsel.io.read_input's test)."""


def _intact(library: Path) -> bool:
    """Whether a cached library is whole: its bytes hash to the digest written beside it when
    it was built. One cut short (a copy, a full disk) may load, and then crash the process
    with SIGBUS when its missing pages are touched, which no exception would catch. A FIFO
    or a link to /dev/zero in place of either file is damage too (a read would block, or
    never end)."""
    digest_file = library.with_name(library.name + DIGEST_SUFFIX)
    try:
        recorded = read_input(digest_file, "digest", error=_Damaged).decode().strip()
        return recorded == hashlib.sha256(read_input(library, "library", _Damaged)).hexdigest()
    except (OSError, UnicodeDecodeError, _Damaged):
        return False


# lines of a compiler's output that say where, not what: a function's name, notes, the
# quoted source and its caret, gcc's closing words
_CONTEXT_LINE = re.compile(
    r"In function|In file included|note:|compilation terminated|^\s*\d*\s*\||^\s*\^"
)


def _cause(text: str) -> str:
    """The line of a compiler's (or cffi's) output that names the failure: the first one that
    is not context."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    causes = [line for line in lines if not _CONTEXT_LINE.search(line)]
    return clipped((causes or lines or [""])[0], 300)


# One capture of fd 2 at a time: it is the process's, and two builds in threads (a Dask
# worker with threads) would swap their outputs and restore it out of order.
_CAPTURE = threading.Lock()


@contextlib.contextmanager
def _compiler_output():
    """The chunks the compiler and linker write to file descriptor 2 while the block runs
    (cffi lets them print there), so that a failed build's one error line carries their
    cause instead. A pipe drained by a thread: no file is needed (TMPDIR may be the full
    disk that failed the build). Without an fd 2 (a command started with 2>&-), nothing is
    captured."""
    with _CAPTURE:
        chunks: list[bytes] = []
        try:
            os.fstat(2)
            read_end, write_end = os.pipe()
        except OSError:  # no fd 2, or no descriptors left: nothing to capture
            yield chunks
            return
        try:
            saved = os.dup(2)
        except OSError:
            os.close(read_end)
            os.close(write_end)
            yield chunks
            return
        done = threading.Event()

        def drain():  # until the block is over and the pipe empty, or its writers gone
            try:
                while True:
                    ready, _, _ = select.select([read_end], [], [], 0.05)
                    if ready:
                        chunk = os.read(read_end, 65536)
                        if not chunk:
                            return
                        chunks.append(chunk)
                    elif done.is_set():
                        return  # a compiler's helper may keep the pipe open: not waited for
            finally:
                os.close(read_end)

        reader = threading.Thread(target=drain, daemon=True)
        reader.start()
        if sys.stderr is not None:
            sys.stderr.flush()
        os.dup2(write_end, 2)
        os.close(write_end)
        try:
            yield chunks
        finally:
            if sys.stderr is not None:
                sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            done.set()
            reader.join()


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
