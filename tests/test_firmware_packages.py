"""The export's build packages, checked against their formats' required fields (PlatformIO,
Arduino and Zephyr cannot be installed here; CMake is built and run by
`make test-firmware-package`, which .ci/run calls)."""

import json
import re
import shutil
import subprocess

import pytest

from lmsel.cli import main

ARDUINO_CATEGORIES = {
    "Display", "Communication", "Signal Input/Output", "Sensors", "Device Control", "Timing",
    "Data Storage", "Data Processing", "Other",
}  # fmt: skip
ARDUINO_REQUIRED = ("name", "version", "author", "maintainer", "sentence", "paragraph",
                    "category", "url", "architectures")  # fmt: skip
SEMVER = re.compile(r"\d+\.\d+\.\d+")


@pytest.fixture(scope="module", params=["lmsel", "left_wheel"])
def export(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("pkg") / "fw"
    options = ["--prefix", request.param] if request.param != "lmsel" else []
    assert main(["export", "--out", str(out), *options]) == 0
    return out, request.param


def test_the_cmake_package_names_its_files_and_keeps_the_strict_flags_private(export):
    out, prefix = export
    text = (out / "CMakeLists.txt").read_text()
    assert f"add_library({prefix} {prefix}.c)" in text
    assert f"add_library({prefix}::{prefix} ALIAS {prefix})" in text
    assert re.search(rf"target_compile_options\({prefix} PRIVATE\s+\S*-ffp-contract=off", text)
    assert f"install(EXPORT {prefix}Targets NAMESPACE {prefix}::" in text
    assert "add_test(" in text and "examples/robot.cpp" in text
    for path in ("cmake/config.cmake.in", "cmake/arm-none-eabi.cmake", "examples/robot.c",
                 "examples/robot.cpp", f"{prefix}.h", f"{prefix}_config.h"):  # fmt: skip
        assert (out / path).exists(), path
    assert "cortex-m4" in (out / "cmake/arm-none-eabi.cmake").read_text()


def test_the_platformio_library_json_has_its_fields_and_builds_only_the_library(export):
    out, prefix = export
    record = json.loads((out / "library.json").read_text())
    assert record["name"] == prefix and SEMVER.fullmatch(record["version"])
    assert record["description"] and isinstance(record["keywords"], list)
    assert record["frameworks"] == "*" and record["platforms"] == "*"
    assert record["build"]["srcFilter"] == [f"+<{prefix}.c>"]
    assert "-ffp-contract=off" in record["build"]["flags"]
    assert record["headers"] == [f"{prefix}.h"]
    for example in record["examples"]:
        for name in example["files"]:
            assert (out / example["base"] / name).exists()
    for name in record["export"]["include"]:
        assert (out / name).exists(), name


def test_the_arduino_library_has_its_layout_and_required_fields(export):
    out, prefix = export
    root = out / "arduino" / prefix
    fields = dict(
        line.split("=", 1) for line in (root / "library.properties").read_text().splitlines()
    )
    assert all(fields.get(key) for key in ARDUINO_REQUIRED), fields
    assert fields["name"] == prefix and SEMVER.fullmatch(fields["version"])
    assert fields["category"] in ARDUINO_CATEGORIES
    assert fields["includes"] == f"{prefix}.h"
    for name in (f"{prefix}.h", f"{prefix}_config.h", f"{prefix}.c"):  # the same sources
        copy, original = (root / "src" / name).read_text(), (out / name).read_text()
        assert copy.split("\n", 2)[2] == original.split("\n", 2)[2]  # but the banner's name
    assert (root / "examples" / "robot" / "robot.ino").exists()  # examples/NAME/NAME.ino


def test_the_zephyr_module_has_its_fields_and_kconfig_symbol(export):
    yaml = pytest.importorskip("yaml")
    out, prefix = export
    module = yaml.safe_load((out / "zephyr" / "module.yml").read_text())
    assert module["name"] == prefix
    assert (out / module["build"]["cmake"] / "CMakeLists.txt").exists()
    assert (out / module["build"]["kconfig"]).exists()
    symbol = prefix.upper()
    assert re.search(rf"^config {symbol}\n\tbool ", (out / "zephyr/Kconfig").read_text(), re.M)
    cmake = (out / "zephyr" / "CMakeLists.txt").read_text()
    assert f"if(CONFIG_{symbol})" in cmake and f"/../{prefix}.c)" in cmake
    assert "zephyr_library_compile_options(-ffp-contract=off" in cmake


def test_the_arduino_sketch_compiles_as_cxx_and_runs_its_loop(export, tmp_path):
    """Against a stand-in for Arduino's Serial and delay (Arduino compiles sketches as C++)."""
    if not shutil.which("g++"):
        pytest.skip("no g++")
    out, prefix = export
    stub = tmp_path / "arduino_stub.h"
    stub.write_text(
        "#include <stdio.h>\nstruct SerialStub {\n"
        "    void begin(long) {}\n    void print(const char *s) { fputs(s, stdout); }\n"
        '    void print(double v, int d) { printf("%.*f", d, v); }\n'
        "    void println(const char *s) { puts(s); }\n"
        '    void println(double v, int d) { printf("%.*f\\n", d, v); }\n};\n'
        "static SerialStub Serial;\nstatic void delay(unsigned long) {}\n"
    )
    driver = tmp_path / "driver.cpp"
    driver.write_text(
        '#include "arduino_stub.h"\n#include "robot.ino"\n'
        "int main() { setup(); for (int i = 0; i < 100; ++i) loop(); return 0; }\n"
    )
    src, sketch = out / "arduino" / prefix / "src", out / "arduino" / prefix / "examples/robot"
    binary = tmp_path / "sketch"
    subprocess.run(["gcc", "-std=c99", "-O1", "-c", str(src / f"{prefix}.c"), "-o",
                    str(tmp_path / "lib.o")], check=True)  # fmt: skip
    subprocess.run(["g++", "-std=c++11", "-O1", "-Wall", "-Wextra", "-Werror", f"-I{src}",
                    f"-I{sketch}", f"-I{tmp_path}", str(driver), str(tmp_path / "lib.o"),
                    "-lm", "-o", str(binary)], check=True)  # fmt: skip
    result = subprocess.run([str(binary)], capture_output=True, text=True)
    assert result.returncode == 0 and result.stdout.count("pose ") == 5, result.stdout
    assert "failed" not in result.stdout
