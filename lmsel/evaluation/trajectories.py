"""Replayed windows as TUM trajectory files, for evo (``evo_ape``, ``evo_rpe``, ``evo_traj``).

The TUM format is one pose per line, ``timestamp x y z qx qy qz qw``: here the log time of
each control period's end, the planar position (z = 0) and the heading as a rotation about
z (qz = sin(theta / 2), qw = cos(theta / 2)). Only the periods over which lmsel takes a
window's error are written (those after the selection part), so that evo's APE without
alignment, ``evo_ape tum truth.tum POLICY.tum``, has lmsel's error as its mean. Numbers are
written with ``repr``, which reads back to the same double.

Layout of DIR: ``h<H>s/robot<R>-window<III>/truth.tum`` (Vicon) and ``<policy>.tum`` (each
policy's estimate; the label with every character other than letters, digits, ``.``, ``-``
and ``_`` replaced by ``_``), and ``index.json``: per window its horizon, robot, index,
start, files and each policy's lmsel error. A second run into the same DIR removes the
trajectories its ``index.json`` listed and this run did not write (another horizon, robot
or policy), so that DIR holds one run's windows, as its index says; nothing else in DIR is
touched.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from lmsel.io import json_writer, make_dir, output_tree, text_writer

HEADER = "# timestamp x y z qx qy qz qw\n"
# What an index.json of ours lists: only such paths are ever removed from DIR.
OUR_FOLDER = re.compile(r"h[0-9.e+-]+s/robot[0-9]+-window[0-9]{3,}")
OUR_FILE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\.tum")


def tum_text(times, xy, heading) -> str:
    """Poses as TUM lines (planar: z = 0, rotation about z)."""
    lines = [HEADER]
    for t, (x, y), theta in zip(times, xy, heading, strict=True):
        qz, qw = np.sin(0.5 * theta), np.cos(0.5 * theta)
        values = (float(t), float(x), float(y), 0.0, 0.0, 0.0, float(qz), float(qw))
        lines.append(" ".join(repr(v) for v in values) + "\n")
    return "".join(lines)


def file_name(label: str) -> str:
    """A policy's trajectory file: its label made safe for any file system."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", label).strip("._") + ".tum"


def stage_trajectories(directory, horizons) -> tuple[list, list[dict], StaleFiles]:
    """Every window's truth and each policy's estimate under ``directory``, ``horizons``:
    [(Windows, [PolicyOnRealData, ...]), ...], not yet written, for a command that writes
    them together with its other outputs (all or none): (path, write) items for
    ``io.atomic_write_all``, index.json's entries, and the earlier run's files to remove
    (``stale.remove()``) once the new ones are in place. Every path is checked against what
    is in the way (``io.output_tree``) before anything is made; the texts are made one at a
    time, as they are written."""
    root = Path(directory)
    names: dict[str, str] = {}
    files: dict[str, tuple] = {}  # name -> (times, xy, heading), made into text when written
    entries = []
    for windows, results in horizons:
        for label in (r.label for r in results):
            if label in names:
                continue
            name = file_name(label)
            if name in {*names.values(), "truth.tum"}:
                name = f"{name[:-4]}-{len(names)}.tum"  # two labels, one safe name
            names[label] = name
        for position, segment in enumerate(windows.windows):
            folder = f"h{windows.horizon:g}s/robot{segment.robot}-window{segment.index:03d}"
            after = slice(segment.selection_periods, None)
            times = segment.period_ends[after]
            files[f"{folder}/truth.tum"] = (
                times,
                segment.true_xy[after],
                segment.true_heading[after],
            )
            errors = {}
            for result in results:
                replay = result.replays[position]
                estimate = (times, replay.est_xy[after], replay.est_heading[after])
                files[f"{folder}/{names[result.label]}"] = estimate
                errors[result.label] = replay.error
            entries.append(
                {
                    "horizon_seconds": windows.horizon,
                    "robot": segment.robot,
                    "window": segment.index,
                    "start": segment.start,
                    "folder": folder,
                    "truth": "truth.tum",
                    "estimates": {r.label: names[r.label] for r in results},
                    "error": errors,
                }
            )
    output_tree(root, [*files, "index.json"], "--trajectories")
    earlier = _listed(root / "index.json")
    make_dir(root, "--trajectories")
    items = []
    for name, poses in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        items.append((root / name, lambda tmp, poses=poses: text_writer(tum_text(*poses))(tmp)))
    items.append((root / "index.json", json_writer({"windows": entries})))
    return items, entries, StaleFiles(root, earlier - set(files))


def _listed(index: Path) -> set[str]:
    """The trajectory files an earlier run's index.json lists, of our own layout only (an
    index that is not ours, or not readable, lists nothing)."""
    import json

    try:
        windows = json.loads(index.read_text(encoding="utf-8"))["windows"]
        listed = set()
        for entry in windows:
            folder = entry["folder"]
            names = [entry["truth"], *entry["estimates"].values()]
            if isinstance(folder, str) and OUR_FOLDER.fullmatch(folder):
                listed |= {f"{folder}/{n}" for n in names
                           if isinstance(n, str) and OUR_FILE.fullmatch(n)}  # fmt: skip
        return listed
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return set()


class StaleFiles:
    """An earlier run's trajectory files that this run did not write: removed (with the
    window and horizon folders they leave empty) once the new ones are in place."""

    def __init__(self, root: Path, names: set[str]):
        self.root, self.names = root, names

    def remove(self) -> None:
        _remove_stale(self.root, self.names)


def _remove_stale(root: Path, names: set[str]) -> None:
    for name in sorted(names):
        path = root / name
        if path.is_file() and not path.is_symlink():
            path.unlink()
        for folder in (path.parent, path.parent.parent):
            try:
                folder.rmdir()  # only if empty
            except OSError:
                break
