"""The generated C: golden copy, reproducible bytes, exact literals, clean builds, no heap."""

import dataclasses
import os
import platform
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from lmsel.codegen.generate import c_literal, render_c, render_package, write_c

from lmsel.config import Config
from lmsel.native.request import spec_from_request
from lmsel.native.resources import measure

GOLDEN = Path(__file__).parent / "golden" / "c-float-reference"
ROOT = Path(__file__).parent.parent
OPT_LEVELS = ("-O1", "-O2", "-O3", "-Os")
WARNINGS = [
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Wpedantic",
    "-Wdouble-promotion",
    "-Wfloat-conversion",
    "-Wshadow",
    "-Werror",
    "-ffp-contract=off",
    "-fno-fast-math",
    "-O2",
]


def reference_spec(scalar="float", **overrides):
    return spec_from_request(Config().with_overrides(**overrides), None, scalar)


def test_generated_code_matches_the_golden_copy(request):
    """Every change to the generated C shows up in review: `pytest --update-golden`."""
    files = render_package(reference_spec())
    if request.config.getoption("--update-golden"):
        for name, text in files.items():
            (GOLDEN / name).parent.mkdir(parents=True, exist_ok=True)
            (GOLDEN / name).write_text(text)
    for name, text in files.items():
        golden = (GOLDEN / name).read_text()
        assert text == golden, f"{name} differs from tests/golden: run pytest --update-golden"


def test_generation_is_reproducible_and_bannered():
    first, second = render_c(reference_spec()), render_c(reference_spec())
    assert first == second
    for name, text in first.items():
        head = text[:600]
        assert "DO NOT EDIT" in head or "do not edit" in head, name
        assert "lmsel 0." in head and ".j2" in head, name
        assert not re.search(r"20\d\d-\d\d-\d\d|\d\d:\d\d:\d\d", text), f"timestamp in {name}"


def test_compiled_templates_kept_between_processes_change_no_byte(tmp_path):
    """The template cache (codegen/template_cache.py) holds Jinja's compiled code between
    processes: a render through it, cold or warm, equals one without it, and a damaged,
    foreign or unwritable cache only means compiling again, never an error. (The golden
    test renders the real templates through it.)"""
    import jinja2
    from lmsel.codegen.template_cache import CompiledTemplates

    loader = jinja2.DictLoader({"t.j2": "{% for i in range(n) %}{{ i * i }},{% endfor %}"})

    def rendered(folder: Path | None) -> str:
        cache = CompiledTemplates(folder) if folder is not None else None
        env = jinja2.Environment(loader=loader, bytecode_cache=cache)
        return env.get_template("t.j2").render(n=5)

    want = rendered(None)
    assert want == "0,1,4,9,16,"
    assert rendered(tmp_path) == want  # cold: compiles and writes
    (code,) = tmp_path.glob("jinja-*/*.code")
    whole = code.read_bytes()
    assert rendered(tmp_path) == want and code.read_bytes() == whole  # warm: loads
    for damage in (b"", b"garbage", whole[:40], whole[:-5], b"0" * 40 + whole[40:]):
        code.write_bytes(damage)
        assert rendered(tmp_path) == want
        assert code.read_bytes() == whole  # written again whole
    code.unlink()
    code.mkdir()  # a folder where the file goes
    assert rendered(tmp_path) == want
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert rendered(blocker) == want  # the cache cannot be made at all
    assert not list(tmp_path.glob("jinja-*/*.tmp"))


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_constants_are_exact_round_trip_literals(scalar):
    spec = reference_spec(scalar)
    header = render_c(spec)["lmsel_config.h"]
    dtype = spec.numerics.dtype
    for name, value in spec.constants().items():
        match = re.search(
            rf"#define LMSEL_{name} \(?(-?0x[0-9a-f.]+p[+-]\d+)f?\)?  /\* (\S+) \*/$", header, re.M
        )
        assert match, name
        assert dtype.type(float.fromhex(match.group(1))).tobytes() == value.tobytes(), name
        assert dtype.type(match.group(2)) == value, f"{name}: the decimal comment is the value"
    code = re.sub(r"/\*.*?\*/", "", header, flags=re.S)  # decimals live in comments only
    assert not re.search(r"\d\.\d{6}f?\b", code.replace("0x", "")), "a %f-style literal"
    assert c_literal(np.float32(0.1), "float") == "0x1.99999ap-4f"
    assert c_literal(-0.1, "double") == "(-0x1.999999999999ap-4)"


def _compilers():
    found = [cc for cc in ("gcc", "clang") if shutil.which(cc)]
    if os.environ.get("CI") and len(found) < 2:
        pytest.fail("CI must provide both gcc and clang (.ci/run installs clang)")
    return found


REPLACING_POLICY = ROOT / "lmsel" / "data" / "replacing_policy.json"


@pytest.mark.parametrize("scalar", ["float", "double"])
@pytest.mark.parametrize("policy", [None, REPLACING_POLICY], ids=["reference", "replacing"])
def test_compiles_warning_free_with_gcc_and_clang_and_allocates_nothing(scalar, policy, tmp_path):
    if policy is None:
        write_c(reference_spec(scalar, **{"learning.features": 4}), tmp_path)
    else:
        write_c(spec_from_request(Config(), str(policy), scalar), tmp_path)
    for cc in _compilers():
        obj = tmp_path / f"lmsel-{cc}.o"
        subprocess.run([cc, *WARNINGS, "-c", str(tmp_path / "lmsel.c"), "-o", str(obj)], check=True)
        symbols = subprocess.run(["nm", str(obj)], check=True, capture_output=True, text=True)
        undefined = {line.split()[-1] for line in symbols.stdout.splitlines() if " U " in line}
        allocators = undefined & {
            "malloc",
            "calloc",
            "realloc",
            "free",
            "alloca",
            "__builtin_alloca",
        }
        assert not allocators, f"{cc}: {allocators}"
        assert undefined <= {"memcpy", "memset", "sqrt", "sqrtf"}, f"{cc}: {undefined}"
        if scalar == "float":  # no double arithmetic hides in the float build
            assert "sqrt" not in undefined


@pytest.mark.parametrize("capacity", [1, 2])
def test_the_smallest_capacities_compile_warning_free_at_every_level(capacity, tmp_path):
    """At M = 1 lmsel_forget's copy loops never run; gcc 12 -Wall warned of them at -O2 and
    above (-Warray-bounds), through cffi on stderr too, until their bounds said so."""
    write_c(reference_spec("float", **{"filter.capacity": capacity}), tmp_path)
    for cc in _compilers():
        for level in OPT_LEVELS:
            obj = tmp_path / f"lmsel-{cc}{level}.o"
            subprocess.run(
                [cc, *WARNINGS, level, "-c", str(tmp_path / "lmsel.c"), "-o", str(obj)], check=True
            )


@pytest.fixture(scope="module")
def golden_build(tmp_path_factory):
    """A small export with one episode of golden vectors, for builds under other flags."""
    from lmsel.native.golden import GoldenRecorder
    from lmsel.native.verify import verify

    directory = tmp_path_factory.mktemp("flags")
    spec = reference_spec(**{"filter.capacity": 3})
    write_c(spec, directory)
    recorder = GoldenRecorder("float")
    verify(spec, episodes=1, seed=4, recorder=recorder)
    recorder.write(directory / "golden_vectors.c")
    return directory


FMA = ["-mfma"] if platform.machine() in ("x86_64", "AMD64") else []
# (compiler, flags, expected): "exact" = builds and replays bit-identical, or the #error's word.
FLAG_CASES = [
    ("gcc", ["-std=gnu11", *FMA], "exact"),  # GCC's GNU-mode default is -ffp-contract=fast
    ("gcc", ["-std=gnu11", "-ffp-contract=fast", *FMA], "exact"),
    ("gcc", ["-fno-trapping-math", "-frounding-math", *FMA], "exact"),
    ("gcc", ["-fno-math-errno", *FMA], "exact"),  # sqrt inlined: correctly rounded either way
    ("gcc", ["-ffast-math"], "-ffast-math"),
    ("gcc", ["-Ofast"], "-ffast-math"),
    ("gcc", ["-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math"], "associative"),
    ("gcc", ["-funsafe-math-optimizations"], "associative"),
    ("gcc", ["-ffinite-math-only"], "finite-math"),
    ("gcc", ["-freciprocal-math"], "reciprocal"),
    ("gcc", ["-fno-signed-zeros"], "signed-zeros"),
    ("clang", [*FMA], "exact"),  # clang's default is -ffp-contract=on
    ("clang", ["-funsafe-math-optimizations", *FMA], "exact"),
    ("clang", ["-ffinite-math-only"], "finite-math"),
    ("clang", ["-ffast-math"], "-ffast-math"),
]


@pytest.mark.parametrize(
    ("cc", "flags", "expected"), FLAG_CASES, ids=lambda v: " ".join(v) if isinstance(v, list) else v
)
def test_lmsel_c_refuses_or_stays_bit_exact_under_every_math_flag(
    golden_build, tmp_path, cc, flags, expected
):
    """lmsel.c carries its own contraction pragmas and #errors: whatever the flags, the build
    either refuses with a line naming the flag, or replays the golden vectors bit for bit."""
    if not shutil.which(cc):
        pytest.skip(f"no {cc}")
    d = golden_build
    binary = tmp_path / "replay"
    build = subprocess.run(
        [cc, "-O2", *flags, f"-I{d}", str(d / "replay.c"),
         str(d / "lmsel.c"), str(d / "golden_vectors.c"), "-lm", "-o", str(binary)],
        capture_output=True, text=True,
    )  # fmt: skip
    if expected != "exact":
        assert build.returncode != 0 and expected in build.stderr, build.stderr
        return
    assert build.returncode == 0, build.stderr
    result = subprocess.run([str(binary)], capture_output=True, text=True)
    assert result.returncode == 0 and "bit-identical" in result.stdout, result.stdout


def test_a_user_file_with_fast_math_may_include_the_header(tmp_path):
    """Only lmsel.c needs strict flags: the public header refuses nothing."""
    write_c(reference_spec(), tmp_path)
    user = tmp_path / "user.c"
    user.write_text('#include "lmsel.h"\nint size(void) { return (int)sizeof(lmsel_state); }\n')
    subprocess.run(["gcc", "-std=c99", "-ffast-math", f"-I{tmp_path}", "-c", str(user), "-o",
                    str(tmp_path / "user.o")], check=True)  # fmt: skip


def test_the_heuristic_callback_without_its_selector_is_refused(tmp_path):
    """lmsel_decide_heuristic's user must be an lmsel_selector: given NULL, observe and
    step_external dereferenced it (a segfault); now ERR_NULL, the state untouched. In C, as
    a callback's address through cffi is its wrapper's, not the function's."""
    write_c(reference_spec(), tmp_path)
    driver = tmp_path / "driver.c"
    driver.write_text("""#include <string.h>
#include "lmsel.h"
int main(void)
{
    static lmsel_state st, copy;
    lmsel_output out;
    const lmsel_scalar goal[2] = {52.0f, 15.0f};
    int32_t ids[1] = {3};
    lmsel_scalar ranges[1] = {2.0f}, bearings[1] = {0.1f};
    if (lmsel_init(&st) != LMSEL_OK) return 3;
    copy = st;
    if (lmsel_observe(&st, 1, ids, ranges, bearings, goal, 1, lmsel_decide_heuristic, NULL,
                      &out) != LMSEL_ERR_NULL) return 4;
    if (lmsel_step_external(&st, 1, ids, ranges, bearings, lmsel_decide_heuristic, NULL,
                            &out) != LMSEL_ERR_NULL) return 5;
    return memcmp(&st, &copy, sizeof st) == 0 ? 0 : 6;
}
""")
    binary = tmp_path / "driver"
    subprocess.run(["gcc", *WARNINGS, f"-I{tmp_path}", str(driver), str(tmp_path / "lmsel.c"),
                    "-lm", "-o", str(binary)], check=True)  # fmt: skip
    assert subprocess.run([str(binary)]).returncode == 0


def test_resources_are_reported_and_bounded():
    r = measure(reference_spec(**{"filter.capacity": 10}), opt="-Os")
    assert r.data == 0 and r.bss == 0  # all state is the caller's struct
    assert 0 < r.stack_bytes < 2048 and r.deepest[0].startswith("lmsel_")
    bigger = measure(reference_spec(**{"filter.capacity": 15}), opt="-Os")
    assert bigger.state_bytes > r.state_bytes


def test_harness_fails_on_a_corrupted_golden_vector(tmp_path):
    """make test-firmware's failure path: one flipped bit in an expected command fails."""
    from lmsel.native.golden import GoldenRecorder
    from lmsel.native.verify import verify

    spec = reference_spec(**{"filter.capacity": 3})
    write_c(spec, tmp_path)
    recorder = GoldenRecorder("float")
    verify(spec, episodes=1, seed=0, recorder=recorder)
    row = list(recorder.steps[20])
    row[6] ^= 1  # the lowest bit of w at step 20
    recorder.steps[20] = tuple(row)
    recorder.write(tmp_path / "golden_vectors.c")
    binary = tmp_path / "replay"
    subprocess.run(
        [
            "gcc",
            *WARNINGS,
            f"-I{tmp_path}",
            str(tmp_path / "replay.c"),
            str(tmp_path / "lmsel.c"),
            str(tmp_path / "golden_vectors.c"),
            "-lm",
            "-o",
            str(binary),
        ],
        check=True,
    )
    result = subprocess.run([str(binary)], capture_output=True, text=True)
    assert result.returncode == 1
    assert "FAIL episode 0 step 20: w expected" in result.stdout


@pytest.mark.parametrize("policy, calls", [(None, 100_000), (REPLACING_POLICY, 30_000)])
def test_fuzz_under_address_and_undefined_sanitizers(policy, calls):
    """Random and garbage calls (lmsel_forget among them) through cffi into the ASan+UBSan
    build, then verify episodes, with and without forget, on the same build: of the reference
    policy, and of a replacing one (the built-in replacement decision in every full step)."""
    libs = [
        subprocess.run(
            ["gcc", f"-print-file-name={lib}"], capture_output=True, text=True, check=True
        ).stdout.strip()
        for lib in ("libasan.so", "libubsan.so")
    ]
    env = dict(os.environ, LD_PRELOAD=":".join(libs), ASAN_OPTIONS="detect_leaks=0")
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "lmsel.native.fuzz",
            "--calls",
            str(calls),
            "--seed",
            "7",
            "--verify-episodes",
            "2",
            *(["--policy", str(policy)] if policy else []),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"fuzz: {calls} calls" in result.stdout
    replaced = int(result.stdout.split("replaced: ")[1].split()[0])
    assert (replaced > 0) == (policy is not None)
    assert "verify: 2 episodes" in result.stdout  # the verify episodes run clean too
    assert "then 2 with " in result.stdout
    forgets = result.stdout.split("forget: ")[1].splitlines()[0]
    for status in (0, 3, 9):  # forgets removed, and met an id out of range and one without slot
        assert f"{{{status}: " in forgets or f" {status}: " in forgets, forgets
    for status in (2, 3, 4, 6, 8, 9, 14, 15):  # garbage really reached the checks
        assert f" {status}: " in result.stdout or f"{{{status}: " in result.stdout


def test_export_works_from_a_non_editable_install(tmp_path):
    """The templates and the reference policy ship as package data."""
    target = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--target",
            str(target),
            str(ROOT),
        ],
        check=True,
    )
    env = dict(os.environ, PYTHONPATH=str(target))
    out = tmp_path / "fw"
    result = subprocess.run(
        [
            sys.executable,
            "-c",
            "import lmsel, sys; from lmsel.cli import main; "
            "assert str(lmsel.__file__).startswith(sys.argv[1]), lmsel.__file__; "
            "sys.exit(main(['export', '--target', 'c', '--out', sys.argv[2]]))",
            str(target),
            str(out),
        ],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    assert (out / "lmsel.c").read_text() == render_c(reference_spec())["lmsel.c"]


def test_export_refuses_an_inconsistent_request_in_one_line(tmp_path, capsys):
    from lmsel.cli import main

    config = tmp_path / "two.toml"
    config.write_text("[learning]\nfeatures = 2\n")
    out = tmp_path / "fw"
    assert main(["export", "--target", "c", "--config", str(config), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "policy uses 4 features" in err and "features = 2" in err
    assert "(its set: learning.features = 4, by --config)" in err
    assert not out.exists()  # nothing half-written
    reach = tmp_path / "reach.toml"
    reach.write_text("[sensor]\nmax_range = 6.0\n")
    assert main(["export", "--config", str(reach), "--out", str(out)]) == 2
    assert "d_l" in capsys.readouterr().err


def test_backends_are_looked_up_by_target_name_and_refused_in_one_line():
    from lmsel.codegen.backends import BACKENDS, C_BACKEND, get_backend

    from lmsel.errors import UserError

    assert BACKENDS == {"c": C_BACKEND} and get_backend("c") is C_BACKEND
    with pytest.raises(UserError) as info:
        get_backend("rust")
    assert str(info.value) == "--target: unknown target 'rust' (known: c)"
    with pytest.raises(dataclasses.FrozenInstanceError):
        C_BACKEND.name = "rust"


def test_the_generator_takes_everything_language_specific_from_its_backend():
    """render() with the default backend is render_c(); a modified backend's literal printer,
    name and type names are the ones that reach the files."""
    from lmsel.codegen.backends import C_BACKEND
    from lmsel.codegen.generate import render, render_sim

    spec = reference_spec()
    assert render(spec) == render(spec, "c") == render_c(spec)
    assert set(render_c(spec)) == set(C_BACKEND.firmware_files)
    assert set(render_sim(spec)) == set(C_BACKEND.sim_files)
    printed = []

    def literal(value, scalar):
        printed.append(scalar)
        return c_literal(value, scalar)

    other = dataclasses.replace(
        C_BACKEND,
        name="c-test",
        literal=literal,
        int_types={**C_BACKEND.int_types, "int8": "signed_char_t"},
    )
    files = render(spec, other)
    assert printed and set(printed) == {"float"}
    assert "--target c-test" in files["lmsel.c"]
    assert "typedef signed_char_t lmsel_slot;" in files["lmsel.h"]
    assert files["lmsel.c"].replace("c-test", "c") == render_c(spec)["lmsel.c"]


def test_the_status_enum_and_its_comments_come_from_lmsel_exact_status():
    from lmsel.exact.status import Status

    header = render_c(reference_spec())["lmsel.h"]
    rows = re.findall(r"^    LMSEL_(\w+) = (\d+),?  /\* (.*) \*/$", header, re.M)
    assert [(name, int(value), text) for name, value, text in rows] == [
        (s.name, s.value, s.description) for s in Status
    ]
    assert all(s.description and s.description in Status.__doc__ for s in Status)


def test_the_sim_return_codes_come_from_lmsel_codegen_sim_codes():
    from lmsel.codegen.generate import render_sim
    from lmsel.codegen.sim_codes import SimCode

    header = render_sim(reference_spec())["lmsel_sim.h"]
    rows = re.findall(r"^#define LMSEL_SIM_(\w+) (\d+)  /\* (.*) \*/$", header, re.M)
    assert rows == [(c.name, str(c.value), c.description) for c in SimCode]
