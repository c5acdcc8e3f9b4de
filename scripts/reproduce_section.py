"""Compute one section of the reproduction, at full or quick size, into the store a whole run
uses, and print that section's claims.

    python scripts/reproduce_section.py --section fig7 --out DIR [--quick] [--jobs 2]

Only the pieces the section needs are computed (for Fig. 7: the N = 50, M = 5 trainings,
their compressions and the test episodes of both); a later ``lmsel reproduce --out DIR``
with the same code and sizes finds them in DIR/cache and computes the rest. Sections:
fig7, baselines (issue 15's comparison).
"""

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from lmsel.reproduce import analysis
from lmsel.reproduce.backends import make_backend
from lmsel.reproduce.plan import FULL, QUICK, build_plan
from lmsel.reproduce.scheduler import execute
from lmsel.reproduce.store import Store

SECTIONS = {
    "fig7": lambda plan: [plan.fig7, plan.compressions],
    "baselines": lambda plan: [plan.baselines],
}


def _roots(value):
    """Every piece in a nest of dicts and lists of pieces."""
    if isinstance(value, dict):
        for item in value.values():
            yield from _roots(item)
    elif isinstance(value, list):
        for item in value:
            yield from _roots(item)
    else:
        yield value


def _closure(piece, keep: set) -> None:
    if piece.key in keep:
        return
    keep.add(piece.key)
    for child in piece.inputs.values():
        _closure(child, keep)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--section", choices=tuple(SECTIONS), required=True)
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    plan = build_plan(QUICK if args.quick else FULL)
    keep: set = set()
    for root in _roots(SECTIONS[args.section](plan)):
        _closure(root, keep)
    section = dataclasses.replace(plan, pieces={k: p for k, p in plan.pieces.items() if k in keep})
    print(f"{args.section}: {len(section.pieces)} of {len(plan.pieces)} pieces", file=sys.stderr)
    store, backend = Store(args.out), make_backend("loky", args.jobs, None)
    started = time.perf_counter()
    try:
        log = execute(section, store, backend)
    finally:
        backend.close()
    results, claims = analysis.SECTIONS[args.section](plan, store)
    record = {
        "section": args.section,
        "sizes": dataclasses.asdict(plan.sizes),
        "wall_seconds": time.perf_counter() - started,
        "timing": log.to_dict(),
        "results": results,
        "claims": claims,
    }
    (args.out / f"{args.section}.json").write_text(json.dumps(record, indent=2) + "\n")
    for claim in claims:
        verdict, test, p = claim["verdict"], claim["test"], claim["p_value"]
        print(f"{verdict:>15}  {claim['claim']}  ({test}, p = {p:.2g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
