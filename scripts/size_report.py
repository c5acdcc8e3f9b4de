"""Flash, RAM and stack of the firmware on the Cortex-M4 (float, -Os), for M = 5, 10, 15.

For each capacity: export the firmware, record golden vectors (2 verified episodes), then
  * flash = .text + .rodata + .data and RAM = .data + .bss of lmsel.o alone (no harness, no
    libc start-up), from arm-none-eabi-size;
  * sizeof(lmsel_state), the caller-owned state (all of the firmware's RAM);
  * the stack high-water mark of the replay under QEMU (mps2-an386), measured by painting
    the stack before main and scanning it after: an upper bound for lmsel_step, as it
    includes the harness's own small frames.
With --selector NAME the firmware builds in that heuristic instead of the reference network
(export --selector), for the size of a heuristic-only build; with --config FILE the firmware
of that configuration (e.g. the real-data filter with its robust update compiled in); with
--policy FILE the networks of that compressed policy (a replacing one's two, issue 17).
Usage: python scripts/size_report.py [--capacities 5 10 15] [--selector NAME]
                                     [--config FILE --policy lmsel/data/mrclam_policy.json]
                                     [--policy lmsel/data/replacing_policy.json]
                                     [--json results/size-report.json]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

from lmsel.config import Config, load
from lmsel.native import resources
from lmsel.native.request import spec_from_request, spec_from_selector

ROOT = Path(__file__).resolve().parent.parent
M4 = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]
BUDGET_FLASH, BUDGET_RAM = 16 * 1024, 4 * 1024


def measure(
    capacity: int, work: Path, selector: str | None = None, config_file=None, policy=None
) -> dict:
    directory = work / f"m4-float-M{capacity}{'-' + selector if selector else ''}"
    lmsel = [sys.executable, "-m", "lmsel"]
    common = ["--scalar", "float", "--capacity", str(capacity)]
    if config_file is not None:
        common += ["--config", str(config_file)]
    # the reference policy stands in for one trained at this M: the sizes are the same
    choice = ["--selector", selector] if selector else ["--allow-mismatch"]
    if policy is not None and not selector:
        choice = ["--policy", str(policy), *choice]
    subprocess.run(
        [*lmsel, "export", *common, *choice, "--out", str(directory)],
        check=True,
        capture_output=True,
    )
    subprocess.run(
        [
            *lmsel,
            "verify",
            *common,
            *[option for option in choice if option != "--allow-mismatch"],
            "--episodes",
            "2",
            "--golden",
            str(directory / "golden_vectors.c"),
        ],
        check=True,
        capture_output=True,
    )
    run = subprocess.run(
        [
            str(ROOT / "firmware/arm/run.sh"),
            str(directory),
            "mps2-an386",
            "-mcpu=cortex-m4",
            "-mfpu=fpv4-sp-d16",
        ],
        capture_output=True,
        text=True,
    )
    if run.returncode != 0:
        raise SystemExit(f"M={capacity}: the replay failed under QEMU:\n{run.stdout}{run.stderr}")
    stack = int(re.search(r"stack high-water: (\d+) bytes", run.stdout + run.stderr).group(1))
    base = load(config_file) if config_file is not None else Config()
    config = base.with_overrides(**{"filter.capacity": capacity})
    if selector:
        spec = spec_from_selector(config, selector, "float", seed=0)
    else:
        spec = spec_from_request(config, policy, "float")
    r = resources.measure(
        spec, cc="arm-none-eabi-gcc", opt="-Os", extra=M4, size_tool="arm-none-eabi-size"
    )
    return {
        "capacity": capacity,
        "flash": r.flash,
        "text": r.text,
        "rodata": r.rodata,
        "library_ram": r.data + r.bss,
        "state": r.state_bytes,
        "stack_high_water": stack,
        "ram_plus_stack": r.data + r.bss + r.state_bytes + stack,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--capacities", type=int, nargs="+", default=[5, 10, 15])
    parser.add_argument("--selector", default=None, help="a built-in heuristic, not the network")
    parser.add_argument("--config", default=None, help="a config TOML (default: built-in)")
    parser.add_argument("--policy", default=None, help="a compressed policy (default: reference)")
    parser.add_argument("--work", default=str(ROOT / "build" / "size-report"))
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    rows = [
        measure(m, Path(args.work), args.selector, args.config, args.policy)
        for m in args.capacities
    ]
    chosen = args.selector or (f"the network(s) of {args.policy}" if args.policy else None)
    print(f"Cortex-M4F, float, -Os (bytes), selector {chosen or 'the reference network'}")
    print(
        "| M | flash (.text+.rodata+.data) | library .data+.bss | sizeof(lmsel_state) "
        "| stack high-water (QEMU) | RAM + stack |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['capacity']} | {r['flash']} | {r['library_ram']} | {r['state']} "
            f"| {r['stack_high_water']} | {r['ram_plus_stack']} |"
        )
    ten = next((r for r in rows if r["capacity"] == 10), None)
    if ten:
        verdict = ten["flash"] <= BUDGET_FLASH and ten["ram_plus_stack"] <= BUDGET_RAM
        print(
            f"budget at M=10: flash {ten['flash']} <= {BUDGET_FLASH}, RAM + stack "
            f"{ten['ram_plus_stack']} <= {BUDGET_RAM}: {'within' if verdict else 'OVER'}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
