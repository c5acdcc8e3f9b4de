"""The firmware on Cortex-M4F (float) and Cortex-M7 (double) under QEMU, bit for bit.

CI installs the toolchain (`make arm-toolchain`); there these tests must run, not skip.
"""

import os
import shutil
import subprocess
from pathlib import Path

import pytest
from lmsel.codegen.generate import write_c

from lmsel.config import Config
from lmsel.native.golden import GoldenRecorder
from lmsel.native.request import spec_from_request
from lmsel.native.verify import verify

ROOT = Path(__file__).parent.parent
RUN = ROOT / "firmware" / "arm" / "run.sh"
TARGETS = {
    "float": ("mps2-an386", ["-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16"]),
    "double": ("mps2-an500", ["-mcpu=cortex-m7", "-mfpu=fpv5-d16"]),
}
TOOLS = ("arm-none-eabi-gcc", "qemu-system-arm")


@pytest.fixture(scope="module", autouse=True)
def toolchain():
    missing = [tool for tool in TOOLS if not shutil.which(tool)]
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"CI must provide {missing} (make arm-toolchain)")
        pytest.skip(f"no {missing}: run make arm-toolchain")


def exported(tmp_path: Path, scalar: str, corrupt: bool = False) -> Path:
    spec = spec_from_request(Config().with_overrides(**{"filter.capacity": 3}), None, scalar)
    write_c(spec, tmp_path)
    recorder = GoldenRecorder(scalar)
    verify(spec, episodes=1, seed=4, recorder=recorder, forget_episodes=1)
    if corrupt:
        row = list(recorder.steps[30])
        row[7] ^= 1  # the last bit of x at step 30
        recorder.steps[30] = tuple(row)
    recorder.write(tmp_path / "golden_vectors.c")
    return tmp_path


def run(directory: Path, scalar: str, *extra: str, timeout: str = "120"):
    machine, flags = TARGETS[scalar]
    command = [str(RUN), str(directory), machine, *flags]
    if extra:
        command += ["--", *extra]
    env = dict(os.environ, QEMU_TIMEOUT=timeout)
    return subprocess.run(command, capture_output=True, text=True, env=env)


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_golden_vectors_replay_bit_for_bit_on_the_target(scalar, tmp_path):
    result = run(exported(tmp_path, scalar), scalar)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "bit-identical" in output and "stack high-water" in output


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_a_corrupted_golden_vector_fails_under_qemu(scalar, tmp_path):
    result = run(exported(tmp_path, scalar, corrupt=True), scalar)
    assert result.returncode == 1
    assert "FAIL episode 0 step 30: x expected" in result.stdout + result.stderr


def test_a_contracted_build_stays_bit_identical(tmp_path):
    """The M4F has VFMA, and -ffp-contract=fast is GCC's default in GNU C modes (what
    STM32CubeIDE, Arduino and PlatformIO use): lmsel.c switches contraction off itself."""
    result = run(exported(tmp_path, "float"), "float", "-std=gnu11", "-ffp-contract=fast")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "bit-identical" in result.stdout + result.stderr


def _bare_program(tmp_path: Path, body: str) -> Path:
    source = tmp_path / "program.c"
    source.write_text("#include <stdint.h>\nint main(void)\n{\n" + body + "\n}\n")
    elf = tmp_path / "program.elf"
    subprocess.run(
        [
            "arm-none-eabi-gcc",
            "-mcpu=cortex-m4",
            "-mthumb",
            "-mfloat-abi=hard",
            "-mfpu=fpv4-sp-d16",
            "-std=c99",
            "-Os",
            "-DLMSEL_ARM",
            f"-I{ROOT / 'firmware/arm'}",
            str(ROOT / "firmware/arm/startup.c"),
            str(source),
            "-nostartfiles",
            "-T",
            str(ROOT / "firmware/arm/mps2.ld"),
            "--specs=nano.specs",
            "-o",
            str(elf),
        ],
        check=True,
    )
    return elf


def _qemu(elf: Path, seconds: int):
    return subprocess.run(
        [
            "timeout",
            str(seconds),
            "qemu-system-arm",
            "-M",
            "mps2-an386",
            "-nographic",
            "-monitor",
            "none",
            "-semihosting-config",
            "enable=on,target=native",
            "-kernel",
            str(elf),
        ],
        capture_output=True,
        text=True,
    )


def test_a_hard_fault_exits_non_zero(tmp_path):
    elf = _bare_program(tmp_path, "((void (*)(void))(uintptr_t)0xFFFFFFF0u)();\nreturn 0;")
    result = _qemu(elf, 30)
    assert result.returncode == 3
    assert "FAULT: HardFault" in result.stdout + result.stderr


def test_the_exit_status_is_carried_and_a_hang_is_bounded(tmp_path):
    assert _qemu(_bare_program(tmp_path, "return 7;"), 30).returncode == 7
    assert _qemu(_bare_program(tmp_path, "for (;;) {\n}"), 3).returncode == 124
