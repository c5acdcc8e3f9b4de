"""The on-target check of an export (``--with-check``), compiled and run on the host."""

import subprocess
from pathlib import Path


def run_replay(out: Path, binary: Path) -> subprocess.CompletedProcess:
    """Compile ``out``'s check/replay.c with its golden vectors and firmware into ``binary``
    and run it; the finished process (its stdout says "bit-identical" when every step is)."""
    check = out / "check"
    subprocess.run(
        ["gcc", "-std=gnu11", "-O2", f"-I{out}", f"-I{check}", str(check / "replay.c"),
         str(check / "golden_vectors.c"), str(out / "lmsel.c"), "-lm", "-o", str(binary)],
        check=True,
    )  # fmt: skip
    return subprocess.run([str(binary)], capture_output=True, text=True)
