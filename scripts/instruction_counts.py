"""Instructions per firmware step and per decision, against M (callgrind, host build, -O2).

For M = 5, 10, 15, 40 (float): firmware/step_counts.c fills M - 1 slots, then counts one
typical step (a prediction plus the joint updates of 8 observed landmarks, two batches) and
one first-sighting decision (features, network, initialisation), as instructions retired
(valgrind's callgrind: exact and repeatable, unlike time). The local exponents between
successive M show the growth: the update is O(n^2) in the state size n = 3 + 2M.
Usage: python scripts/instruction_counts.py [--json results/instruction-counts.json]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FLAGS = ["-std=c99", "-ffp-contract=off", "-fno-fast-math", "-O2", "-g"]


def count(binary: Path, function: str, work: Path) -> int:
    out = work / f"callgrind-{function}.out"
    subprocess.run(
        [
            "valgrind",
            "--tool=callgrind",
            f"--toggle-collect={function}",
            f"--callgrind-out-file={out}",
            str(binary),
        ],
        check=True,
        capture_output=True,
    )
    return int(re.search(r"^summary: (\d+)", out.read_text(), re.M).group(1))


def measure(capacity: int, work: Path) -> dict:
    directory = work / f"M{capacity}"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "lmsel",
            "export",
            "--scalar",
            "float",
            "--capacity",
            str(capacity),
            "--landmarks",
            str(max(50, capacity + 1)),
            "--allow-mismatch",  # the reference policy stands in: the costs are the same
            "--out",
            str(directory),
        ],
        check=True,
        capture_output=True,
    )
    binary = directory / "step_counts"
    subprocess.run(
        [
            "gcc",
            *FLAGS,
            f"-I{directory}",
            str(ROOT / "firmware" / "step_counts.c"),
            str(directory / "lmsel.c"),
            "-lm",
            "-o",
            str(binary),
        ],
        check=True,
    )
    subprocess.run([str(binary)], check=True, capture_output=True)
    return {
        "capacity": capacity,
        "state_dim": 3 + 2 * capacity,
        "step": count(binary, "measured_step", directory),
        "decision": count(binary, "measured_decision", directory),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--capacities", type=int, nargs="+", default=[5, 10, 15, 40, 80, 160])
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [measure(m, Path(tmp)) for m in args.capacities]
    print("| M | n = 3 + 2M | instructions per step | per decision | step exponent vs n |")
    print("|---|---|---|---|---|")
    previous = None
    for r in rows:
        exponent = ""
        if previous:
            growth = math.log(r["step"] / previous["step"])
            r["step_exponent"] = growth / math.log(r["state_dim"] / previous["state_dim"])
            exponent = f"{r['step_exponent']:.2f}"
        print(
            f"| {r['capacity']} | {r['state_dim']} | {r['step']} | {r['decision']} | {exponent} |"
        )
        previous = r
    # fixed + linear + quadratic parts, from the rows with the same 8 observations (M > 8)
    same = [r for r in rows if r["capacity"] > 8]
    if len(same) >= 3:
        n = np.array([r["state_dim"] for r in same], dtype=float)
        y = np.array([r["step"] for r in same], dtype=float)
        coeffs, *_ = np.linalg.lstsq(np.stack([np.ones_like(n), n, n * n], 1), y, rcond=None)
        print(
            f"fit over M > 8: step = {coeffs[0]:.0f} + {coeffs[1]:.1f} n + {coeffs[2]:.2f} n^2 "
            f"instructions; the n^2 term is {100 * coeffs[2] * n[-1] ** 2 / y[-1]:.0f}% at "
            f"n = {int(n[-1])}"
        )
        rows.append({"fit": {"constant": coeffs[0], "linear": coeffs[1], "quadratic": coeffs[2]}})
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
