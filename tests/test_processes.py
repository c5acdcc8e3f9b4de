"""lmsel reproduce's worker processes never outlive it; SIGTERM is handled like Ctrl-C."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.skipif(sys.platform != "linux", reason="reads /proc"),
              pytest.mark.xdist_group("processes")]  # fmt: skip


def children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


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
