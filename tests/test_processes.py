"""Worker processes never outlive lmsel; SIGTERM is handled like Ctrl-C; a terminal's Ctrl-C,
which reaches every process of the command, ends it in one line."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.skipif(sys.platform != "linux", reason="reads /proc"),
              pytest.mark.xdist_group("processes")]  # fmt: skip


def processes():
    """(pid, the fields of /proc/pid/stat after the command name) of every process."""
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                yield int(entry.name), (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:  # it ended meanwhile
                continue


def children(pid: int) -> list[int]:
    return [child for child, fields in processes() if int(fields[1]) == pid]


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


@pytest.mark.parametrize("signum, code", [(signal.SIGKILL, -signal.SIGKILL), (signal.SIGTERM, 143)])
def test_workers_exit_with_their_parent(tmp_path, signum, code):
    command = [sys.executable, "-m", "lmsel", "reproduce", "--quick", "--engine", "numpy",
               "--jobs", "2", "--quiet", "--out", str(tmp_path / "r")]  # fmt: skip
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and len(workers := children(process.pid)) < 2:
            time.sleep(0.05)
        assert len(workers) >= 2, "no worker processes started"
        time.sleep(0.5)
        os.kill(process.pid, signum)
        assert process.wait(timeout=60) == code
        stderr = process.stderr.read()
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and any(alive(w) for w in workers):
            time.sleep(0.1)
        assert not [w for w in workers if alive(w)], "a worker outlived lmsel reproduce"
        if signum == signal.SIGTERM:
            assert "terminated (SIGTERM)" in stderr and "run the same command to resume" in stderr
            assert "Traceback" not in stderr
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def in_group(group: int) -> list[int]:
    """The live (not zombie) processes of process group ``group``."""
    return [
        pid
        for pid, fields in processes()
        if int(fields[2]) == group and fields[0] not in ("Z", "X")
    ]


def workers_of(pid: int) -> list[int]:
    """The children of ``pid`` that are workers (its resource trackers start before them)."""
    found = []
    for child in children(pid):
        try:
            command = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"resource_tracker" not in command:
            found.append(child)
    return found


CTRL_C_COMMANDS = {
    "train": ["train", "--episodes", "400", "--runs", "4", "--jobs", "2", "--quiet", "--out"],
    "evaluate": ["evaluate", "--policy", "m-first", "--episodes", "200", "--jobs", "2", "--out"],
    "reproduce": ["reproduce", "--quick", "--engine", "numpy", "--jobs", "2", "--quiet", "--out"],
    "reproduce on dask": ["reproduce", "--quick", "--engine", "numpy", "--jobs", "2",
                          "--backend", "dask", "--quiet", "--out"],
}  # fmt: skip


@pytest.mark.parametrize("delay", [0.0, 1.5], ids=["as the workers start", "1.5 s later"])
@pytest.mark.parametrize("name", CTRL_C_COMMANDS)
def test_a_terminals_ctrl_c_ends_a_command_in_one_line(tmp_path, name, delay):
    """A terminal sends Ctrl-C's SIGINT to the whole process group, workers included. Workers
    still importing printed their tracebacks beneath lmsel's own line (here, as they start:
    every command, every time); workers now ignore SIGINT and the parent kills them."""
    out = str(tmp_path / ("out.json" if name == "evaluate" else "out"))
    process = subprocess.Popen([sys.executable, "-m", "lmsel", *CTRL_C_COMMANDS[name], out],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and len(workers_of(process.pid)) < 2:
            time.sleep(0.01)
        assert len(workers_of(process.pid)) >= 2, "no worker processes started"
        time.sleep(delay)
        os.killpg(process.pid, signal.SIGINT)
        assert process.wait(timeout=60) == 130
        stderr = process.stderr.read()
        assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
        if name.startswith("reproduce") and "lmsel: interrupted" not in stderr:
            # interrupted once it runs pieces, it says what it keeps and how to resume
            assert len(stderr.splitlines()) == 1 and "run the same command to resume" in stderr
        else:
            assert stderr.strip() == "lmsel: interrupted"
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and in_group(process.pid):
            time.sleep(0.1)
        assert not in_group(process.pid), "a worker outlived the interrupted command"
    finally:
        if in_group(process.pid):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()


def test_two_trainings_into_one_folder_at_once_leave_one_whole_training(tmp_path):
    """Both passed the check for an earlier training before either wrote one, and both
    succeeded over each other's runs (a hunt found training.json of seed 2 beside a run of
    seed 1). Whatever their timing, one training wins whole and the other is refused in one
    line: the folder is held (io.folder_held) and checked again once held."""
    config = tmp_path / "t.toml"
    config.write_text("[learning]\nepisodes = 40\ncalibration_episodes = 2\ncheckpoint_every = 5\n")
    out = tmp_path / "out"
    commands = [
        [sys.executable, "-m", "lmsel", "train", "--landmarks", "12", "--capacity", "3", "--runs",
         "2", "--seed", str(seed), "--quiet", "--config", str(config), "--out", str(out)]
        for seed in (1, 2)
    ]  # fmt: skip
    for _ in range(3):
        started = [subprocess.Popen(c, stderr=subprocess.PIPE, text=True) for c in commands]
        results = [(p.wait(timeout=300), p.stderr.read()) for p in started]
        assert sorted(code for code, _ in results) == [0, 2], results
        (refusal,) = [err for code, err in results if code == 2]
        assert len(refusal.splitlines()) == 1 and refusal.startswith("lmsel: error: "), refusal
        winner = next(seed for (code, _), seed in zip(results, (1, 2), strict=True) if code == 0)
        evaluated = subprocess.run(
            [sys.executable, "-m", "lmsel", "evaluate", "--policy", str(out), "--episodes", "2",
             "--landmarks", "12", "--capacity", "3", "--config", str(config)],
            capture_output=True, text=True,
        )  # fmt: skip
        assert evaluated.returncode == 0, (winner, evaluated.stderr)
        subprocess.run(["rm", "-rf", str(out)], check=True)
