"""The README's horizon table from `lmsel realdata --horizon ... --out M.json` files.

    python scripts/horizon_table.py results/realdata-horizons/M3.json [M5.json ...]

One row per (horizon, M): the windows, blocks, and each policy's mean error with its 95%
block CI; then the block t-tests as mean difference and p.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def short(label: str) -> str:
    return Path(label).name if label.endswith(".json") else label


def main(paths: list[str]) -> None:
    reports = []
    for path in paths:
        payload = json.loads(Path(path).read_text())
        reports += payload["horizons"]
    reports.sort(key=lambda r: (r["horizon_seconds"], r["capacity"]))
    labels = list(dict.fromkeys(short(x["policy"]) for r in reports for x in r["results"]))
    print("| horizon, stride, M | windows (blocks) | " + " | ".join(labels) + " |")
    print("|---" * (len(labels) + 2) + "|")
    for r in reports:
        cells = {short(x["policy"]): x for x in r["results"]}
        row = [
            f"{r['horizon_seconds']:g} s, {r['stride_seconds']:g} s, M={r['capacity']}",
            f"{r['windows']} ({r['blocks']})",
        ]
        for label in labels:
            x = cells.get(label)
            row.append(f"{x['mean']:.3f} [{x['ci95'][0]:.3f}, {x['ci95'][1]:.3f}]" if x else "-")
        print("| " + " | ".join(row) + " |")
    print()
    pairs = list(
        dict.fromkeys((short(t["first"]), t["second"]) for r in reports for t in r["tests"])
    )
    print("| block t-test | " + " | ".join(
        f"{r['horizon_seconds']:g} s, M={r['capacity']}" for r in reports) + " |")  # fmt: skip
    print("|---" * (len(reports) + 1) + "|")
    for first, second in pairs:
        row = [f"{first} - {second}"]
        for r in reports:
            t = next(
                (t for t in r["tests"] if short(t["first"]) == first and t["second"] == second),
                None,
            )
            row.append(f"{t['mean_difference']:+.3f} m, p = {t['p_value']:.2g}" if t else "-")
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
