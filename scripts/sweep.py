"""Sweep config fields and tabulate the mean error of several policies in each cell.

    python scripts/sweep.py --set sensor.max_range=6,10,12,15 \
        --set sensor.fov=3.141592653589793,6.283185307179586 \
        --policies none,m-first,equidistant,random,all --episodes 200 --jobs 2

Every cell uses the same evaluation episodes (seed --seed), so the cells are paired too.
Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import itertools
import sys

from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.evaluation.evaluate import evaluate_policy


def parse_set(text: str) -> tuple[str, list]:
    key, _, values = text.partition("=")
    parsed = [int(v) if v.lstrip("-").isdigit() else float(v) for v in values.split(",")]
    return key, parsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--set", action="append", default=[], type=parse_set)
    parser.add_argument("--policies", default="none,m-first,equidistant,random,all")
    parser.add_argument("--task", default="single-goal")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    keys = [key for key, _ in args.set]
    policies = args.policies.split(",")
    print("| " + " | ".join(keys + [f"{p} [m]" for p in policies]) + " |")
    print("|" + "---|" * (len(keys) + len(policies)))
    for values in itertools.product(*(vals for _, vals in args.set)):
        config = Config().with_overrides(**dict(zip(keys, values, strict=True)))
        cells = []
        for policy in policies:
            e = evaluate_policy(config, args.task, policy, args.episodes, args.seed, args.jobs)
            s = e.summary
            cells.append(f"{s.mean:.2f} ± {(s.ci95[1] - s.ci95[0]) / 2:.2f}")
        print("| " + " | ".join([f"{v:g}" for v in values] + cells) + " |", flush=True)


if __name__ == "__main__":
    try:
        main()
    except UserError as exc:
        sys.exit(f"sweep: error: {exc}")
