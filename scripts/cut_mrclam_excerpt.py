"""Cut the test excerpt of the MRCLAM logs: a time window of one robot, lines copied verbatim.

The tests read real data, not invented data: this copies the header and every data line whose
time falls in [t0 + start, t0 + stop) from the robot's three files (t0: the first
ground-truth time of the run), plus Barcodes.dat and Landmark_Groundtruth.dat whole. The
default window of Robot3 holds duplicate odometry timestamps, robot sightings and the unknown
barcode 52.
Usage: python scripts/cut_mrclam_excerpt.py --data ../shared/data/mrclam/Dataset7
"""

from __future__ import annotations

import argparse
import gzip
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def lines(path: Path) -> list[str]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="ascii") as handle:
        return handle.read().splitlines(keepends=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, type=Path, help="the run folder (Dataset7)")
    parser.add_argument("--robot", type=int, default=3)
    parser.add_argument("--start", type=float, default=18.0, help="seconds after t0")
    parser.add_argument("--stop", type=float, default=52.0, help="seconds after t0")
    parser.add_argument("--out", type=Path, default=ROOT / "tests" / "data" / "mrclam-excerpt")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name in ("Barcodes.dat", "Landmark_Groundtruth.dat"):
        shutil.copyfile(args.data / name, args.out / name)
    truth = lines(args.data / f"Robot{args.robot}_Groundtruth.dat.gz")
    t0 = float(next(line for line in truth if not line.startswith("#")).split()[0])
    for kind in ("Odometry", "Measurement", "Groundtruth"):
        source = args.data / f"Robot{args.robot}_{kind}.dat.gz"
        kept = [
            line
            for line in lines(source)
            if line.startswith("#") or args.start <= float(line.split()[0]) - t0 < args.stop
        ]
        # mtime=0: the same excerpt gives the same bytes
        with gzip.GzipFile(args.out / source.name, "wb", mtime=0) as handle:
            handle.write("".join(kept).encode("ascii"))
        print(f"{source.name}: {sum(not line.startswith('#') for line in kept)} rows")


if __name__ == "__main__":
    main()
