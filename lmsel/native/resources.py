"""Static RAM, code size and worst-case stack of a generated firmware, measured by the compiler.

The state is caller-owned, so the firmware's RAM is ``sizeof(lmsel_state)`` plus the
object's own .data and .bss (zero: no globals). The stack bound comes from GCC's
``-fstack-usage -fcallgraph-info=su``: each function's frame and its static callees, summed
along the deepest call chain (there is no recursion, and no call through a pointer except an
external selector, whose own stack is the caller's business).
"""

from __future__ import annotations

import re
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from lmsel.codegen.generate import write_c
from lmsel.exact.spec import FirmwareSpec

FLAGS = ["-std=c99", "-ffp-contract=off", "-fno-fast-math"]


@dataclass
class Resources:
    text: int
    rodata: int
    data: int
    bss: int
    state_bytes: int
    stack_bytes: int
    deepest: list[str]

    @property
    def flash(self) -> int:
        return self.text + self.rodata + self.data


def _sections(obj: Path, size_tool: str) -> dict[str, int]:
    out = subprocess.run([size_tool, "-A", str(obj)], check=True, capture_output=True, text=True)
    sizes: dict[str, int] = {}
    for line in out.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[1].isdigit():
            name = parts[0]
            key = next(
                (k for k in ("text", "rodata", "data", "bss") if name.startswith("." + k)), None
            )
            if key:
                sizes[key] = sizes.get(key, 0) + int(parts[1])
    return sizes


def _stack(ci: Path) -> tuple[int, list[str]]:
    text = ci.read_text()
    frames: dict[str, int] = {}
    for title, label in re.findall(r'node: \{ title: "([^"]+)" label: "([^"]*)"', text):
        match = re.search(r"(\d+) bytes", label)
        frames[title.rsplit(":", 1)[-1]] = int(match.group(1)) if match else 0
    calls: dict[str, list[str]] = {}
    for source, target in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
        calls.setdefault(source.rsplit(":", 1)[-1], []).append(target.rsplit(":", 1)[-1])

    def deepest(name: str, seen: tuple[str, ...]) -> tuple[int, list[str]]:
        if name in seen:
            raise RuntimeError(f"recursion through {name}")
        best, path = 0, []
        for callee in calls.get(name, []):
            depth, chain = deepest(callee, (*seen, name))
            if depth > best:
                best, path = depth, chain
        return frames.get(name, 0) + best, [name, *path]

    return max(deepest(name, ()) for name in frames if name.startswith("lmsel_"))


def measure(spec: FirmwareSpec, cc: str = "gcc", opt: str = "-O2", extra=(), size_tool="size"):
    """Compile the firmware alone and read its sizes and stack bound."""
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        write_c(spec, work)
        obj = work / "lmsel.o"
        subprocess.run(
            [
                cc,
                *FLAGS,
                opt,
                *extra,
                "-fstack-usage",
                "-fcallgraph-info=su",
                "-c",
                str(work / "lmsel.c"),
                "-o",
                str(obj),
            ],
            check=True,
            cwd=work,
        )
        sizes = _sections(obj, size_tool)
        stack, chain = _stack(work / "lmsel.ci")
        state = _read_probe(work, cc, extra)
        return Resources(
            sizes.get("text", 0),
            sizes.get("rodata", 0),
            sizes.get("data", 0),
            sizes.get("bss", 0),
            state,
            stack,
            chain,
        )


def _read_probe(work: Path, cc: str, extra) -> int:
    """sizeof(lmsel_state) for the target, from a compile-time assertion search."""
    # binary search with _Static_assert-free C99: a negative array size fails to compile
    low, high = 0, 1 << 20
    while low < high:
        mid = (low + high) // 2
        test = work / "bound.c"
        test.write_text(
            f'#include "lmsel.h"\ntypedef char bound[(sizeof(lmsel_state) <= {mid}) ? 1 : -1];\n'
        )
        ok = (
            subprocess.run(
                [cc, *FLAGS, *extra, "-c", str(test), "-o", str(work / "bound.o")],
                capture_output=True,
            ).returncode
            == 0
        )
        low, high = (low, mid) if ok else (mid + 1, high)
    return low
