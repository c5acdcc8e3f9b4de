"""Run a command with its stderr on a pseudo-terminal of 120 columns, as a user sees it."""

import fcntl
import os
import pty
import struct
import subprocess
import termios


def stderr_on_a_terminal(argv: list[str], timeout: float = 300) -> tuple[int, str]:
    """(exit status, everything the command wrote to its stderr), stdout discarded."""
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    process = subprocess.Popen(
        argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=follower
    )
    os.close(follower)
    seen = b""
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        seen += chunk
    process.wait(timeout=timeout)
    os.close(leader)
    return process.returncode, seen.decode(errors="replace")
