"""Hostile inputs: every bad value, file or path a user may hand lmsel, one line each.

Each case of CASES builds its inputs under its own tmp_path and runs the CLI in-process
(``lmsel.cli.main``). Every case must exit 2 with exactly one stderr line, starting
``lmsel: error:`` and naming the offending flag, field, file or row (the case's ``expect``),
with no traceback and no warning line; every file that existed before must be byte-identical
afterwards, and no temporary file may be left behind. The README's reliability section
counts this table by category (``python -m pytest tests/test_hostile.py -q`` prints them
with ``-s`` via test_the_suite_is_large_enough).
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
import stat
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from lmsel.cli import main
from lmsel.errors import UserError

ROOT = Path(__file__).parent
EXCERPT = ROOT / "data" / "mrclam-excerpt"
REFERENCE = ROOT.parent / "lmsel" / "data" / "reference_policy.json"
TINY_TOML = """
[learning]
episodes = 3
calibration_episodes = 2
checkpoint_every = 1
"""
TRAIN_ARGS = ["--landmarks", "12", "--capacity", "3", "--runs", "1", "--seed", "0", "--quiet"]


@dataclass
class Case:
    category: str
    name: str
    build: object  # (Ctx) -> argv
    expect: str  # a substring the error line must hold (the flag, field, file or row)


CASES: list[Case] = []


def case(category: str, name: str, expect: str):
    def register(build):
        CASES.append(Case(category, name, build, expect))
        return build

    return register


def add(category: str, name: str, argv, expect: str) -> None:
    """A case whose argv needs no files (a list, or a callable of the Ctx)."""
    CASES.append(Case(category, name, argv if callable(argv) else (lambda ctx: argv), expect))


class Ctx:
    """A case's folder, with helpers that build fixtures inside it."""

    def __init__(self, tmp: Path, trained: Path):
        self.tmp = tmp
        self._trained = trained

    def path(self, name: str) -> str:
        return str(self.tmp / name)

    def write(self, name: str, content: str | bytes) -> str:
        path = self.tmp / name
        path.parent.mkdir(parents=True, exist_ok=True)
        (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
        return str(path)

    def toml(self, text: str, name: str = "c.toml") -> str:
        return self.write(name, text)

    def dir(self, name: str) -> str:
        (self.tmp / name).mkdir(parents=True, exist_ok=True)
        return str(self.tmp / name)

    # --- policies -------------------------------------------------------------------------
    def training(self) -> Path:
        """A copy of the tiny finished training (1 run of 3 episodes, N=12, M=3)."""
        target = self.tmp / "training"
        shutil.copytree(self._trained, target)
        return target

    def manifest(self, edit, version: int = 2) -> str:
        """The tiny run with its policy.json edited by ``edit(manifest)`` (a version 1 file
        without the digest if ``version == 1``); the run's path."""
        run = self.training() / "run-00"
        path = run / "policy.json"
        manifest = json.loads(path.read_text())
        if version == 1:
            manifest.pop("manifest_sha256")
            manifest["format_version"] = 1
        edit(manifest)
        path.write_text(json.dumps(manifest, indent=2))
        return str(run)

    def arrays(self, **changes) -> str:
        """The tiny run with arrays replaced and both checksums fixed: only content is wrong."""
        from test_policy_files import resave_arrays

        run = self.training() / "run-00"
        resave_arrays(run, **changes)
        return str(run)

    def compressed(self, edit=None, text: str | bytes | None = None) -> str:
        record = json.loads(REFERENCE.read_text())
        if edit is not None:
            edit(record)
        content = text if text is not None else json.dumps(record, indent=2)
        return self.write("run-00.json", content)

    # --- MRCLAM ---------------------------------------------------------------------------
    def mrclam(self, **files) -> str:
        """The excerpt as plain files; ``name=text`` replaces a file, ``name=None`` deletes it,
        ``name=callable`` edits its lines (data rows only, headers kept)."""
        folder = self.tmp / "run"
        folder.mkdir()
        for source in EXCERPT.iterdir():
            raw = source.read_bytes()
            name = source.name
            if name.endswith(".gz"):
                raw, name = gzip.decompress(raw), name[:-3]
            (folder / name).write_bytes(raw)
        for key, change in files.items():
            name = key.replace("__", "_") + ".dat"
            target = folder / name
            if change is None:
                target.unlink()
            elif callable(change):
                lines = target.read_text().splitlines()
                header = [line for line in lines if line.startswith("#")]
                data = [line.split() for line in lines if line and not line.startswith("#")]
                target.write_text("\n".join(header + [" ".join(r) for r in change(data)]) + "\n")
            else:
                target.write_bytes(change if isinstance(change, bytes) else change.encode())
        return str(folder)


def realdata(data: str, *extra: str) -> list[str]:
    return [
        "realdata",
        "--data",
        data,
        "--capacity",
        "3",
        "--policy",
        "m-first",
        "--segment-seconds",
        "10",
        *extra,
    ]


def set_row(index: int, column: int, value: str):
    def change(rows):
        rows[index][column] = value
        return rows

    return change


# ============================================================================================
# CLI values
CLI = "CLI values"
for value in ("0", "-1", "abc", "", "1.5", "1e12", "1000001"):
    add(
        CLI,
        f"evaluate --episodes {value!r}",
        ["evaluate", "--policy", "none", "--episodes", value],
        "--episodes",
    )
for value in ("100000000000", "-1", "abc", "1.5", "1001"):
    add(
        CLI,
        f"evaluate --landmarks {value!r}",
        ["evaluate", "--policy", "none", "--landmarks", value],
        "landmarks",
    )
for value in ("0", "100000", "nan", "51"):
    add(
        CLI,
        f"evaluate --capacity {value!r}",
        ["evaluate", "--policy", "none", "--capacity", value],
        "capacity",
    )
for value in ("-1", "abc", str(2**64)):
    add(
        CLI,
        f"evaluate --seed {value!r}",
        ["evaluate", "--policy", "none", "--seed", value],
        "--seed",
    )
for value in ("0", "1000", "x"):
    add(
        CLI,
        f"evaluate --jobs {value!r}",
        ["evaluate", "--policy", "none", "--jobs", value],
        "--jobs",
    )
add(CLI, "evaluate --policy ''", ["evaluate", "--policy", ""], "--policy")
add(CLI, "evaluate --policy ','", ["evaluate", "--policy", ","], "--policy")
add(CLI, "evaluate --policy telepathy", ["evaluate", "--policy", "telepathy"], "telepathy")
add(
    CLI,
    "evaluate two policies, one episode",
    ["evaluate", "--policy", "none,m-first", "--episodes", "1"],
    "--episodes",
)
add(CLI, "evaluate --engine gpu", ["evaluate", "--policy", "none", "--engine", "gpu"], "--engine")
add(CLI, "evaluate --scalar half", ["evaluate", "--policy", "none", "--scalar", "half"], "--scalar")
add(
    CLI,
    "evaluate --task moonwalk",
    ["evaluate", "--policy", "none", "--task", "moonwalk"],
    "--task",
)
add(
    CLI,
    "evaluate information gain on the c engine",
    ["evaluate", "--policy", "information-gain", "--engine", "c"],
    "information-gain",
)
add(  # refused before the first policy's episodes (it ran them, then refused the second)
    CLI,
    "evaluate equidistant, then information gain, on the c engine",
    ["evaluate", "--policy", "equidistant,information-gain", "--engine", "c"],
    "information-gain",
)
add(
    CLI,
    "export --selector information-gain",
    lambda c: ["export", "--selector", "information-gain", "--out", c.path("fw")],
    "--selector",
)
add(
    CLI,
    "export --selector and --policy",
    lambda c: [
        "export",
        "--selector",
        "m-first",
        "--policy",
        c.path("p.json"),
        "--out",
        c.path("fw"),
    ],
    "--selector",
)
add(
    CLI,
    "export --random-seed without random",
    lambda c: ["export", "--selector", "m-first", "--random-seed", "3", "--out", c.path("fw")],
    "--random-seed",
)
add(
    CLI,
    "verify --selector unknown",
    ["verify", "--selector", "telepathy", "--episodes", "1"],
    "--selector",
)
add(CLI, "evaluate without --policy", ["evaluate"], "--policy")
for spec in ("planner:samples=0", "planner:samples=1e3", "planner:seed=-1", "planner:k=3",
             "planner:base=anticipatory", "planner:base=", "planner:base=telepathy"):  # fmt: skip
    add(CLI, f"evaluate --policy {spec}", ["evaluate", "--policy", spec], "planner")
add(
    CLI,
    "evaluate the planner on the c engine",
    ["evaluate", "--policy", "planner", "--engine", "c"],
    "planner",
)
add(
    CLI,
    "realdata --policy planner",
    [*realdata(str(EXCERPT))[:6], "planner", "--segment-seconds", "10"],
    "planner",
)
add(
    CLI,
    "evaluate --policy missing path",
    ["evaluate", "--policy", "/nonexistent/run"],
    "/nonexistent/run",
)
add(CLI, "evaluate --policy empty dir", lambda c: ["evaluate", "--policy", c.dir("empty")], "empty")
add(CLI, "evaluate unknown flag", ["evaluate", "--policy", "none", "--frobnicate"], "--frobnicate")
add(CLI, "no command", [], "command")
add(CLI, "unknown command", ["dance"], "dance")
add(
    CLI,
    "train --features 3",
    lambda c: ["train", "--features", "3", "--out", c.path("o")],
    "--features",
)
add(
    CLI,
    "train --features 4g on the c engine",
    lambda c: [
        "train",
        "--features",
        "4g",
        "--engine",
        "c",
        "--episodes",
        "2",
        "--out",
        c.path("o"),
    ],
    "--features 4g: feature 'g_ant' is computed on the numpy engine only, not by the firmware "
    "of --engine c",
)
for flag, value in (
    ("--runs", "0"),
    ("--runs", "1001"),
    ("--episodes", "0"),
    ("--episodes", "2000000"),
    ("--checkpoint-every", "0"),
    ("--jobs", "0"),
):
    add(
        CLI,
        f"train {flag} {value}",
        lambda c, f=flag, v=value: ["train", f, v, "--out", c.path("o")],
        flag,
    )
# int() also reads 1_0 and Arabic-Indic digits: both trained 10 episodes
for value in ("1_0", "\u0661\u0660", "0x10"):
    add(CLI, f"train --episodes {value!a}",
        lambda c, v=value: ["train", "--episodes", v, "--out", c.path("o")],
        f"--episodes: must be a positive integer, got {value!r}")  # fmt: skip
add(CLI, "train --robots 1_0", ["train", "--robots", "1_0", "--out", "o"], "--robots")
# float() and the policy parameters' int() read them too
for argv, expect in (
    (["verify", "--data", str(EXCERPT), "--segment-seconds", "1_0"], "--segment-seconds"),
    (["verify", "--data", str(EXCERPT), "--segment-seconds", "\uff11\uff10"], "--segment-seconds"),
    (["evaluate", "--policy", "track-length:k=\u0663"], "k must be an integer"),
    (["evaluate", "--policy", "spread:delta=1_0"], "delta must be a number"),
    (["train", "--features", "\u0664", "--out", "o"], "--features"),
):  # fmt: skip
    add(CLI, " ".join(argv[:2] + argv[-2:]).encode("ascii", "backslashreplace").decode(),
        argv, expect)  # fmt: skip
add(CLI, "train without --out", ["train"], "--out")
# it ran the tuning, as if nothing had been written
add(CLI, "evaluate --policy spread:", ["evaluate", "--policy", "spread:"], "nothing follows")
# it named no option
add(CLI, "verify --data a folder that is missing", lambda c: ["verify", "--data", c.path("none")],
    "--data")  # fmt: skip
# it wrote run-00.json into the training's own run folder, beside its policy.json
add(CLI, "compress --out a run of the training",
    lambda c: ["compress", str(c.training()), "--out", str(c.tmp / "training" / "run-00")],
    "is inside the run")  # fmt: skip
add(
    CLI,
    "train capacity > landmarks",
    lambda c: ["train", "--landmarks", "5", "--capacity", "10", "--out", c.path("o")],
    "filter.capacity",
)
add(CLI, "compress without POLICY_DIR", ["compress", "--out", "/tmp/x"], "POLICY_DIR")
add(
    CLI,
    "compress missing POLICY_DIR",
    lambda c: ["compress", c.path("nope"), "--out", c.path("o")],
    "nope",
)
add(
    CLI, "compress empty POLICY_DIR", lambda c: ["compress", "", "--out", c.path("o")], "POLICY_DIR"
)
add(
    CLI,
    "compress POLICY_DIR is a file",
    lambda c: ["compress", c.write("f", "x"), "--out", c.path("o")],
    "POLICY_DIR",
)
add(
    CLI,
    "compress POLICY_DIR without runs",
    lambda c: ["compress", c.dir("e"), "--out", c.path("o")],
    "no trained runs",
)
for value in ("0", "1e12", "2000000"):
    add(
        CLI,
        f"compress --rollouts {value}",
        lambda c, v=value: ["compress", c.dir("e"), "--rollouts", v, "--out", c.path("o")],
        "--rollouts",
    )
for flag, value in (
    ("--search-generations", "-1"),
    ("--search-generations", "20000"),
    ("--search-episodes", "x"),
    ("--search-episodes", "0"),  # with a search: it needs episodes
    ("--guard-episodes", "-3"),
    ("--weighting", "loudest"),
):
    add(
        CLI,
        f"compress {flag} {value}",
        lambda c, f=flag, v=value: ["compress", c.dir("e"), f, v, "--out", c.path("o")],
        flag,
    )
add(CLI, "simulate two policies", ["simulate", "--policy", "m-first,random"], "--policy")
add(CLI, "simulate --policy ''", ["simulate", "--policy", ""], "--policy")
add(CLI, "simulate --seed -3", ["simulate", "--seed", "-3"], "--seed")
add(CLI, "simulate --landmarks 0", ["simulate", "--landmarks", "0"], "filter.capacity")
add(CLI, "simulate --task x", ["simulate", "--task", "x"], "--task")
add(
    CLI,
    "export --target rust",
    lambda c: ["export", "--target", "rust", "--out", c.path("o")],
    "rust",
)
add(
    CLI,
    "export --scalar long",
    lambda c: ["export", "--scalar", "long", "--out", c.path("o")],
    "--scalar",
)
add(
    CLI,
    "export --capacity 0",
    lambda c: ["export", "--capacity", "0", "--out", c.path("o")],
    "filter.capacity",
)
add(
    CLI,
    "export --policy missing",
    lambda c: ["export", "--policy", c.path("no.json"), "--out", c.path("o")],
    "no.json",
)
add(
    CLI,
    "export --policy ''",
    lambda c: ["export", "--policy", "", "--out", c.path("o")],
    "--policy",
)
add(
    CLI,
    "export --policy dir",
    lambda c: ["export", "--policy", c.dir("d"), "--out", c.path("o")],
    "--policy",
)
add(
    CLI,
    "export --config ''",
    lambda c: ["export", "--config", "", "--out", c.path("o")],
    "--config",
)
add(CLI, "verify --episodes 0", ["verify", "--episodes", "0"], "--episodes")
add(
    CLI,
    "verify --segment-seconds without --data",
    ["verify", "--segment-seconds", "10"],
    "--segment-seconds",
)
add(CLI, "verify --data ''", ["verify", "--data", ""], "--data")
add(CLI, "evaluate --policy named twice", ["evaluate", "--policy", "m-first, m-first"], "twice")
# tm and ./tm compared a policy with itself; two run-00 of different trainings gave two rows
# of one name
add(CLI, "evaluate --policy one training by two paths",
    lambda c: ["evaluate", "--policy", f"{c.training()},{c.tmp}/./training"],
    "are one policy, named twice")  # fmt: skip
# it was read as a compressed policy's JSON: "not UTF-8"
add(CLI, "train --start-from run-00/policy.npz",  # it said "not valid JSON"
    lambda c: ["train", "--start-from", f"{c.training()}/run-00/policy.npz", "--out", c.path("o")],
    "arrays of a k-NN run, not a policy file")  # fmt: skip
add(CLI, "evaluate --policy run-00/policy.npz",
    lambda c: ["evaluate", "--policy", f"{c.training()}/run-00/policy.npz"],
    "arrays of a k-NN run, not a policy file")  # fmt: skip
add(CLI, "evaluate --policy two runs of one label",
    lambda c: ["evaluate", "--policy", f"{c.training()}/run-00,{_copy_of_run(c)}"],
    "would both be labelled 'run-00'")  # fmt: skip


def _training_with_a_stray_run(c) -> str:
    """The tiny training with its run-00 copied in as run-05 (a training of 1 run)."""
    training = c.training()
    shutil.copytree(training / "run-00", training / "run-05")
    return str(training)


# evaluated as "(2 runs; CI across runs)": a duplicate, or another training's run, was one more
add(CLI, "evaluate a training with a run copied in under another name",
    lambda c: ["evaluate", "--policy", _training_with_a_stray_run(c)],
    "run-05: holds run 0")  # fmt: skip


def _copy_of_run(c) -> str:
    """run-00 of another training (a copy of the tiny one's)."""
    other = c.tmp / "other" / "run-00"
    shutil.copytree(c._trained / "run-00", other)
    return str(other)


add(CLI, "an unknown option before the command", ["--verison"], "--verison")
for base in ("planner", "oracle"):  # the planner finishes its futures on the c engine
    add(CLI, f"a planner over the {base}", ["simulate", "--policy", f"planner:base={base}"],
        "planner's base")  # fmt: skip
add(
    CLI,
    "simulate --plot a .pdf (lmsel writes PNG)",
    lambda c: ["simulate", "--plot", c.path("a.pdf")],
    "PNG",
)
# ".png" is a hidden file's name with no suffix; the message said "name the file .png"
add(CLI, "simulate --plot .png", lambda c: ["simulate", "--plot", c.path(".png")],
    "give the file a name that ends in .png")  # fmt: skip


def _link_loop(c) -> str:
    """Two links that lead to each other."""
    (c.tmp / "loop-a").symlink_to("loop-b")
    (c.tmp / "loop-b").symlink_to("loop-a")
    return c.path("loop-a")


add(
    CLI,
    "evaluate --policy a loop of links",
    lambda c: ["evaluate", "--policy", _link_loop(c)],
    "--policy",
)
add(
    CLI,
    "evaluate --policy a broken link",
    lambda c: ["evaluate", "--policy", (c.tmp / "gone").symlink_to("nothing") or c.path("gone")],
    "broken link",
)
for flag in ("--episodes", "--forget-episodes"):  # a replay has no simulated episodes
    add(
        CLI,
        f"verify --data with {flag}",
        lambda c, f=flag: ["verify", "--data", str(EXCERPT), f, "3"],
        flag,
    )
add(CLI, "verify --data missing", lambda c: ["verify", "--data", c.path("none")], "none")
for value in ("0", "-1", "nan", "inf", "0.001", "x"):
    add(
        CLI,
        f"verify --segment-seconds {value}",
        lambda c, v=value: ["verify", "--data", str(EXCERPT), "--segment-seconds", v],
        "--segment-seconds",
    )
    add(
        CLI,
        f"realdata --segment-seconds {value}",
        lambda c, v=value: [
            "realdata",
            "--data",
            str(EXCERPT),
            "--capacity",
            "3",
            "--segment-seconds",
            v,
        ],
        "--segment-seconds",
    )
add(
    CLI,
    "realdata --segment-seconds 1e9",
    [*realdata(str(EXCERPT))[:-1], "1e9"],
    "--segment-seconds",
)
add(
    CLI,
    "verify --segment-seconds 1e9",
    ["verify", "--data", str(EXCERPT), "--segment-seconds", "1e9"],
    "--segment-seconds",
)
add(
    CLI,
    "realdata --capacity 0",
    ["realdata", "--data", str(EXCERPT), "--capacity", "0"],
    "--capacity",
)
add(
    CLI,
    "realdata --capacity 16",
    ["realdata", "--data", str(EXCERPT), "--capacity", "16"],
    "filter.capacity",
)


def windows(data: str, *extra: str) -> list[str]:
    """realdata's windows protocol on ``data``: --horizon 10 --stride 5 unless ``extra`` says."""
    argv = ["realdata", "--data", data, "--capacity", "3", "--policy", "m-first"]
    return argv + (list(extra) if extra else ["--horizon", "10", "--stride", "5"])


for value in ("0", "-1", "nan", "inf", "x", "10,", "10,0"):
    add(CLI, f"realdata --horizon {value}", windows(str(EXCERPT), "--horizon", value), "--horizon")
    add(
        CLI,
        f"realdata --stride {value}",
        windows(str(EXCERPT), "--horizon", "10", "--stride", value),
        "--stride",
    )
add(CLI, "realdata --horizon longer than the log", windows(str(EXCERPT), "--horizon", "1e9"),
    "--horizon")  # fmt: skip
add(CLI, "realdata --horizon of 1 s", windows(str(EXCERPT), "--horizon", "1"), "--horizon")
# 2.8 periods ran as 3 (1.5 s), reported as 1.4 s
add(CLI, "realdata --horizon 1.4 (no whole number of periods)",
    windows(str(EXCERPT), "--horizon", "1.4"), "no whole number of control periods")  # fmt: skip
add(CLI, "realdata --horizon 33 values", windows(str(EXCERPT), "--horizon", ",".join(["10"] * 33)),
    "--horizon")  # fmt: skip
add(CLI, "realdata --stride below a period",
    windows(str(EXCERPT), "--horizon", "10", "--stride", "0.1"), "--stride")  # fmt: skip
add(CLI, "realdata --horizon twice with one stride",
    windows(str(EXCERPT), "--horizon", "10,20,10", "--stride", "5"), "--horizon")  # fmt: skip
add(CLI, "realdata --stride without --horizon", windows(str(EXCERPT), "--stride", "5"), "--stride")
add(CLI, "realdata --stride 3 values for 2 horizons",
    windows(str(EXCERPT), "--horizon", "10,20", "--stride", "5,5,5"), "--stride")  # fmt: skip
add(CLI, "realdata --horizon with --segment-seconds",
    windows(str(EXCERPT), "--horizon", "10", "--segment-seconds", "10"),
    "--segment-seconds")  # fmt: skip
for value, why in (("1", "not in the folder"), ("6", "no such robot"), ("x", "not a number"),
                   ("3,3", "twice"), ("", "empty")):  # fmt: skip
    add(CLI, f"realdata --robots {why}", windows(str(EXCERPT), "--robots", value, "--horizon",
        "10"), "--robots")  # fmt: skip
LOG_TRAIN = ["train", "--data", str(EXCERPT), "--capacity", "3", "--episodes", "2", "--runs", "1"]
add(CLI, "train --robots without --data", ["train", "--out", "x", "--robots", "3"], "--robots")
add(CLI, "train --horizon without --data", ["train", "--out", "x", "--horizon", "10"], "--horizon")
add(CLI, "train --data with --task", lambda c: [*LOG_TRAIN, "--out", c.path("t"), "--task",
    "single-goal"], "--task")  # fmt: skip
add(CLI, "train --data on the c engine", lambda c: [*LOG_TRAIN, "--out", c.path("t"), "--engine",
    "c"], "--data")  # fmt: skip


def _log_training(c) -> str:
    """A tiny training on the excerpt's logs (2 episodes of its windows)."""
    argv = [*LOG_TRAIN, "--horizon", "10", "--stride", "5", "--out", c.path("logs"), "--quiet"]
    assert run_main(argv) == 0
    return c.path("logs")


for flag, value in (("--rollouts", "3"), ("--search-generations", "3"),
                    ("--search-episodes", "3"), ("--guard-episodes", "3"), ("--engine", "c"),
                    ("--scalar", "double")):  # fmt: skip
    add(  # a log-trained policy is distilled on its windows: these were silently ignored
        CLI,
        f"compress a log-trained policy with {flag}",
        lambda c, f=flag, v=value: ["compress", _log_training(c), "--out", c.path("o"), f, v],
        flag,
    )
NUMPY_SCALAR_SMALL = {  # small runs, should the refusal ever go
    "evaluate": lambda c: ["--policy", "m-first", "--episodes", "2"],
    "train": lambda c: ["--episodes", "2", "--runs", "1"],
    "compress": lambda c: [str(c.training()), "--rollouts", "2", "--search-generations", "0",
                           "--guard-episodes", "0"],
}  # fmt: skip
for command in NUMPY_SCALAR_SMALL:
    add(  # numpy has no scalar type: the flag was silently ignored
        CLI,
        f"{command} --engine numpy --scalar double",
        lambda c, m=command: [m, *NUMPY_SCALAR_SMALL[m](c), "--engine", "numpy", "--scalar",
                              "double", "--out", c.path("o")],
        "--scalar",
    )  # fmt: skip
add(CLI, "train --data --robots not in the folder", lambda c: [*LOG_TRAIN, "--out", c.path("t"),
    "--robots", "4"], "--robots")  # fmt: skip
add(CLI, "train --data --horizon longer than the log", lambda c: [*LOG_TRAIN, "--out",
    c.path("t"), "--horizon", "1e9"], "--horizon")  # fmt: skip

add(CLI, "train --data ''", lambda c: ["train", "--data", "", "--capacity", "3", "--out",
    c.path("t")], "--data")  # fmt: skip
SHIPPED_NETWORK = str(Path(__file__).parent.parent / "lmsel" / "data" / "reference_policy.json")
for start, why in (("", "empty"), (SHIPPED_NETWORK, "a compressed network"),
                   (str(EXCERPT), "a folder without policy.json")):  # fmt: skip
    add(CLI, f"train --start-from {why}", lambda c, s=start: ["train", "--episodes", "2",
        "--runs", "1", "--start-from", s, "--out", c.path("t")], "--start-from")  # fmt: skip
    add(CLI, f"train --data --start-from {why}", lambda c, s=start: [*LOG_TRAIN, "--start-from",
        s, "--out", c.path("t")], "--start-from")  # fmt: skip
# it said "--start-from: DIR/policy.json: no such file"
add(CLI, "train --start-from a training folder", lambda c: ["train", "--episodes", "2", "--runs",
    "1", "--start-from", str(c.training()), "--out", c.path("t")],
    "a training folder, not a run; name the run to start from (e.g.")  # fmt: skip
add(CLI, "realdata without --data", ["realdata", "--capacity", "3"], "--data")
add(CLI, "realdata --data ''", ["realdata", "--data", "", "--capacity", "3"], "--data")
add(CLI, "realdata --seed -1", realdata(str(EXCERPT), "--seed", "-1"), "--seed")
add(
    CLI,
    "realdata --policy telepathy",
    [
        "realdata",
        "--data",
        str(EXCERPT),
        "--capacity",
        "3",
        "--policy",
        "telepathy",
        "--segment-seconds",
        "10",
    ],
    "telepathy",
)
# Path("") is the working folder: it ran there, with the caches of the run in ./cache
add(CLI, "reproduce --out ''", ["reproduce", "--out", "", "--quick"], "--out: the path is empty")
for flag, value in (("--jobs", "0"), ("--jobs", "1000"), ("--backend", "mpi"), ("--seed", "-1")):
    add(
        CLI,
        f"reproduce {flag} {value}",
        lambda c, f=flag, v=value: ["reproduce", "--out", c.path("r"), f, v],
        flag,
    )
add(
    CLI,
    "reproduce --scheduler without dask",
    lambda c: [
        "reproduce",
        "--out",
        c.path("r"),
        "--scheduler",
        "tcp://127.0.0.1:1",
        "--engine",
        "numpy",
    ],
    "--scheduler",
)
add(CLI, "reproduce without --out", ["reproduce"], "--out")

# ============================================================================================
# Output paths: a file where a directory goes, a directory where a file goes, devices, ''
OUT = "output paths"
FILE_OUTPUTS = {
    "evaluate --out": lambda p: ["evaluate", "--policy", "none", "--episodes", "2", "--out", p],
    "config --out": lambda p: ["config", "--out", p],
    "simulate --plot": lambda p: ["simulate", "--plot", p],
    "verify --golden": lambda p: ["verify", "--episodes", "1", "--golden", p],
    "realdata --out": lambda p: realdata(str(EXCERPT), "--out", p),
}
DIR_OUTPUTS = {
    "train --out": lambda p: ["train", "--out", p],
    "compress --out": lambda p: ["compress", str(EXCERPT), "--out", p],
    "export --out": lambda p: ["export", "--out", p],
    "realdata --plot": lambda p: realdata(str(EXCERPT), "--plot", p),
    "realdata --trajectories": lambda p: realdata(str(EXCERPT), "--trajectories", p),
    "reproduce --out": lambda p: ["reproduce", "--out", p],
}
for label, argv in FILE_OUTPUTS.items():
    flag = label.split()[1]
    add(OUT, f"{label} ends with a slash", lambda c, a=argv: a(c.path("new.png") + "/"), flag)
    add(OUT, f"{label} is a directory", lambda c, a=argv: a(c.dir("existing")), flag)
    add(OUT, f"{label} is /dev/full", lambda c, a=argv: a("/dev/full"), "/dev/full")
    add(OUT, f"{label} is ''", lambda c, a=argv: a(""), flag)
    add(OUT, f"{label} in a missing folder", lambda c, a=argv: a(c.path("no/such/x")), flag)
    add(OUT, f"{label} under a file", lambda c, a=argv: a(c.write("f", "keep") + "/x"), flag)
LONG_NAME = "a" * 300  # a path component beyond the 255 bytes of most file systems
for label, argv in {**FILE_OUTPUTS, **DIR_OUTPUTS}.items():
    # a traceback (OSError: File name too long), and the folders on its way left behind
    add(OUT, f"{label} with a name over 255 bytes",
        lambda c, a=argv: a(c.path(LONG_NAME)), "name too long")  # fmt: skip
    if label in DIR_OUTPUTS and label != "compress --out":  # its input is checked first
        add(OUT, f"{label} in new folders, with a name over 255 bytes",
            lambda c, a=argv: a(c.path(f"new/er/{LONG_NAME}")), "name too long")  # fmt: skip
add(OUT, "compress --out of a training, with a name over 255 bytes",
    lambda c: ["compress", str(c.training()), "--out", c.path(f"new/{LONG_NAME}")],
    "name too long")  # fmt: skip
for label, argv in DIR_OUTPUTS.items():
    flag = label.split()[1]
    add(OUT, f"{label} is a file", lambda c, a=argv: a(c.write("existing", "keep")), flag)
    add(OUT, f"{label} is /dev/full", lambda c, a=argv: a("/dev/full"), "/dev/full")
    add(OUT, f"{label} is ''", lambda c, a=argv: a(""), flag)
    add(OUT, f"{label} under a file", lambda c, a=argv: a(c.write("f", "keep") + "/sub"), flag)
add(
    OUT,
    "compress --out already holds run-00.json",
    lambda c: [
        "compress",
        str(c.training()),
        "--out",
        c.dir("o") and str(Path(c.write("o/run-00.json", "{}")).parent),
    ],
    "run-00.json",
)
add(
    OUT,
    "reproduce --out a folder of other files",
    lambda c: [
        "reproduce",
        "--quick",
        "--out",
        str(Path(c.write("mine/report.md", "notes")).parent),
    ],
    "no reproduction",
)


def _reproduction_with(c, files: list[str]) -> str:
    """A reproduction folder (it has cache/) that also holds ``files``."""
    c.dir("rep/cache")
    for name in files:
        c.write(f"rep/{name}", "x")
    return c.path("rep")


# a reproduction folder where one of the run's outputs is in the way: refused before the
# computing, not at the writing after it
for label, files, expected in [
    ("report.md a folder", ["report.md/x"], "report.md"),
    ("results.json a folder", ["results.json/x"], "results.json"),
    ("figures a file", ["figures"], "figures"),
    ("policies a file", ["policies"], "policies"),
    ("a figure a folder", ["figures/fig3.png/x"], "fig3.png"),
]:
    add(
        OUT,
        f"reproduce --out a reproduction whose {label}",
        lambda c, files=files: ["reproduce", "--quick", "--out", _reproduction_with(c, files)],
        expected,
    )
add(
    OUT,
    "verify --golden replay.c",
    lambda c: ["verify", "--golden", c.path("replay.c")],
    "harness",
)
# a replay.c of the user's beside the vectors was replaced, exit 0
add(
    OUT,
    "verify --golden beside a replay.c of the user's",
    lambda c: ["verify", "--episodes", "1", "--golden",
               c.write("g/replay.c", "int main(void) { return 0; }\n") and c.path("g/golden.c")],
    "replay.c is there already and lmsel did not write it",
)  # fmt: skip
add(
    OUT,
    "verify --golden beside a folder golden_vectors.h",
    lambda c: ["verify", "--golden", c.dir("g/golden_vectors.h") and c.path("g/golden.c")],
    "golden_vectors.h",
)
# an export into a folder of the user's own replaced their lmsel.c and CMakeLists.txt
add(
    OUT,
    "export --out a folder with a lmsel.c of the user's",
    lambda c: ["export", "--out", c.write("mine/lmsel.c", "int mine;\n") and c.path("mine")],
    "lmsel.c is there already and no lmsel export wrote it",
)
# it trained into the run's folder, beside its policy.json
add(
    OUT,
    "train --out a trained run",
    lambda c: ["train", "--config", c.toml(TINY_TOML), *TRAIN_ARGS, "--out",
               str(c.training() / "run-00")],
    "a trained run (it holds policy.json)",
)  # fmt: skip
# the message said "not an lmsel compressed policy"
add(
    CLI,
    "evaluate --policy a training.json",
    lambda c: ["evaluate", "--policy", str(c.training() / "training.json")],
    "the record of a training, not a policy file",
)
# Python's json keeps the second of two equal keys, silently
add(
    CLI,
    "evaluate --policy a compressed file with a key twice",
    lambda c: ["evaluate", "--policy", c.compressed(text='{"format": 1, "format": 2}')],
    "key 'format' appears twice in one object",
)
LONG_VALUE = "s" * 100_000  # a value quoted whole made a line of 100 KB
for label, argv in {
    "export --prefix": ["export", "--prefix", LONG_VALUE],
    "export --target": ["export", "--target", LONG_VALUE],
    "verify --selector": ["verify", "--selector", LONG_VALUE],
    "evaluate --policy": ["evaluate", "--policy", LONG_VALUE],
    "simulate --policy": ["simulate", "--policy", LONG_VALUE],
    "evaluate --policy NAME:": ["evaluate", "--policy", f"random:{LONG_VALUE}=1"],
    "reproduce --scheduler": ["reproduce", "--backend", "dask", "--scheduler", LONG_VALUE],
}.items():
    add(CLI, f"{label} of 100,000 characters", lambda c, a=argv: [*a, "--out", c.path("o")]
        if a[0] in ("export", "reproduce") else a, label.split()[1])  # fmt: skip
# a traceback: dask's TypeError for an address whose transport needs its own setup
add(CLI, "reproduce --scheduler tls://", lambda c: ["reproduce", "--quick", "--out", c.path("o"),
    "--backend", "dask", "--scheduler", "tls://127.0.0.1:1"], "--scheduler")  # fmt: skip
add(CLI, "export --id-map with a word of 100,000 letters", lambda c: ["export", "--id-map",
    c.write("ids.txt", "a" * 100_000), "--out", c.path("o")], "--id-map")  # fmt: skip
# it said "is not an integer (ASCII digits)" of 5,000 ASCII digits (int()'s digit limit)
add(CLI, "export --id-map with an id of 5,000 digits", lambda c: ["export", "--id-map",
    c.write("ids.txt", "9" * 5000), "--out", c.path("o")], "an id of 5,000 digits")  # fmt: skip
for label, argv in {
    "evaluate --policy": lambda c, p: ["evaluate", "--policy", p],
    "compress RUNS": lambda c, p: ["compress", p, "--out", c.path("o")],
    "train --start-from": lambda c, p: ["train", "--start-from", p, "--out", c.path("o")],
    "evaluate --config": lambda c, p: ["evaluate", "--config", p, "--policy", "none"],
    "realdata --data": lambda c, p: ["realdata", "--data", p, "--capacity", "3"],
    "export --id-map": lambda c, p: ["export", "--id-map", p, "--out", c.path("o")],
}.items():
    add(CLI, f"{label} with a name over 255 bytes",
        lambda c, a=argv: a(c, c.path(LONG_NAME)), "name too long")  # fmt: skip
add(
    OUT,
    "train --out already holds a training",
    lambda c: ["train", "--config", c.toml(TINY_TOML), *TRAIN_ARGS, "--out", str(c.training())],
    "already holds",
)

# ============================================================================================
# TOML configs (through lmsel config, and a few other commands)
TOML = "TOML configs"
BAD_FIELDS = [
    ("world", "width", '"wide"', "world.width"),
    ("world", "width", "0", "world.width"),
    ("world", "width", "1e7", "world.width"),
    ("world", "height", "-1", "world.height"),
    ("world", "height", "nan", "world.height"),
    ("world", "n_landmarks", "1.5", "world.n_landmarks"),
    ("world", "n_landmarks", "true", "world.n_landmarks"),
    ("world", "n_landmarks", "100000", "world.n_landmarks"),
    ("world", "n_landmarks", "-1", "world.n_landmarks"),
    ("world", "start", "[1.0]", "world.start"),
    ("world", "start", '[1.0, "a"]', "world.start"),
    ("world", "start", "[-5.0, 1.0]", "world.start"),
    ("world", "goal", "[8.0, 15.0]", "world.goal"),
    ("world", "goal", "[inf, 1.0]", "world.goal"),
    ("robot", "dt", "0", "robot.dt"),
    ("robot", "dt", "-0.5", "robot.dt"),
    ("robot", "dt", "inf", "robot.dt"),
    ("robot", "dt", "1e-6", "task.step_cap_factor"),
    # a pace (max_speed x dt) so small that the step cap is no finite number, or is 0
    ("robot", "dt", "5e-324", "task.step_cap_factor"),
    ("robot", "max_speed", "1e-310", "task.step_cap_factor"),
    ("robot", "max_speed", "5e-324", "task.step_cap_factor"),
    ("robot", "max_speed", "1e308", "robot.max_speed"),
    ("robot", "drift", "1e308", "robot.drift"),
    ("robot", "drift", "5.0", "robot.drift"),
    ("robot", "speed_noise", "-1", "robot.speed_noise"),
    ("sensor", "min_range", "20.0", "sensor.min_range"),
    ("sensor", "fov", "7.0", "sensor.fov"),
    ("sensor", "range_noise", "0", "sensor.range_noise"),
    ("sensor", "bearing_noise", "nan", "sensor.bearing_noise"),
    ("filter", "capacity", "0", "filter.capacity"),
    ("filter", "capacity", "60", "filter.capacity"),
    ("filter", "update_batch", "0", "filter.update_batch"),
    ("filter", "update_batch", "100", "filter.update_batch"),
    ("filter", "gate_probability", "1.0", "filter.gate_probability"),
    ("filter", "gate_probability", "-0.1", "filter.gate_probability"),
    ("filter", "robust_probability", "1.0", "filter.robust_probability"),
    ("filter", "robust_probability", "nan", "filter.robust_probability"),
    ("filter", "init_noise_scale", "0", "filter.init_noise_scale"),
    ("filter", "init_noise_scale", "-inf", "filter.init_noise_scale"),
    ("controller", "goal_tolerance", "0", "controller.goal_tolerance"),
    # every policy "reached" the goal at step 0
    ("controller", "goal_tolerance", "1e6", "controller.goal_tolerance"),
    ("task", "name", '"moonwalk"', "task.name"),
    ("task", "name", "3", "task.name"),
    ("task", "step_cap_factor", "0.5", "task.step_cap_factor"),
    ("learning", "features", "3", "learning.features"),
    ("learning", "k", "0", "learning.k"),
    ("learning", "k_min", "60", "learning.k_min"),
    ("learning", "epsilon", "2.0", "learning.epsilon"),
    ("learning", "episodes", "0", "learning.episodes"),
    ("learning", "episodes", "10000000", "learning.episodes"),
    ("learning", "checkpoint_every", "0", "learning.checkpoint_every"),
    ("learning", "calibration_episodes", "0", "learning.calibration_episodes"),
    ("learning", "radius", "-1.0", "learning.radius"),
    # validated, then a traceback in train (KnnQ's own check); 5 is half the action gap
    ("learning", "radius", "6.0", "learning.radius: must be below 5.0"),
    ("learning", "replacement", '"ahead"', "learning.replacement"),
    ("learning", "replacement", "5", "learning.replacement"),
    ("world", "colour", '"red"', "world.colour"),
]
for section, key, value, expect in BAD_FIELDS:
    add(
        TOML,
        f"[{section}] {key} = {value}",
        lambda c, s=section, k=key, v=value: ["config", "--config", c.toml(f"[{s}]\n{k} = {v}\n")],
        expect,
    )
add(
    TOML,
    "noise pre-draw above the limit",
    lambda c: [
        "config",
        "--config",
        c.toml("[world]\nn_landmarks = 1000\n[task]\nstep_cap_factor = 300.0\n"),
    ],
    "world.n_landmarks",
)
add(TOML, "unknown section", lambda c: ["config", "--config", c.toml("[gui]\nx = 1\n")], "gui")
# the key was echoed whole: a 100 KB line; a key with a line break in it, two lines
for section, key, value in (
    ("task", "name", '"' + "x" * 100_000 + '"'),
    ("world", "start", "[" + ", ".join(["1.0"] * 50_000) + "]"),
    ("learning", "replacement", '"' + "x" * 100_000 + '"'),
    ("world", "width", '"' + "x" * 100_000 + '"'),
):
    add(TOML, f"{section}.{key} a value of {len(value):,} characters",
        lambda c, s=section, k=key, v=value: ["config", "--config", c.toml(f"[{s}]\n{k} = {v}\n")],
        f"{section}.{key}")  # fmt: skip
# it named no field of the config that made it
add(TOML, "train with a field of view of 1e-300 rad", lambda c: ["train", "--config",
    c.toml("[sensor]\nfov = 1e-300\n"), *TRAIN_ARGS, "--out", c.path("t")],
    "sensor.fov = 1e-300")  # fmt: skip
# it named neither learning.features nor the config
add(TOML, "export --selector with learning.features = '4g'", lambda c: ["export", "--config",
    c.toml('[learning]\nfeatures = "4g"\n'), "--selector", "equidistant", "--out",
    c.path("fw")], "learning.features = '4g'")  # fmt: skip
# a scale that makes the product tiny: it named sensor.range_noise alone, after the policy's path
add(TOML, "export: an observation noise scale whose float variance is subnormal",
    lambda c: ["export", "--config", c.toml("[filter]\nobservation_noise_scale = 1e-19\n"),
               "--allow-mismatch", "--out", c.path("fw")],
    "sensor.range_noise = 0.1 x filter.observation_noise_scale = 1e-19")  # fmt: skip
# export wrote LMSEL_RANGE_VAR 0x0p+0f, and the example's every call failed
for command in ("export", "verify"):
    add(TOML, f"{command}: a range noise whose float variance is 0",
        lambda c, command=command: [command, "--config", c.toml("[sensor]\nrange_noise = 1e-30\n"),
            "--selector", "m-first", *(["--out", c.path("fw")] if command == "export" else
            ["--episodes", "1"])], "sensor.range_noise = 1e-30")  # fmt: skip
add(TOML, "an unknown key of 100,000 characters",
    lambda c: ["config", "--config", c.toml("[world]\n" + "k" * 100_000 + " = 1\n")],
    "world.kkkkkkkkkk")  # fmt: skip
add(TOML, "an unknown quoted key with a line break",
    lambda c: ["config", "--config", c.toml('[world]\n"a\\nb" = 1\n')],
    "world.a b: unknown field")  # fmt: skip
add(
    TOML,
    "section that is a value",
    lambda c: ["config", "--config", c.toml("world = 3\n")],
    "world",
)
add(TOML, "not TOML", lambda c: ["config", "--config", c.toml("[world\n")], "c.toml")
add(
    TOML,
    "not UTF-8",
    lambda c: ["config", "--config", c.write("c.toml", b"\xff\xfe[world]\n")],
    "c.toml",
)
add(
    TOML,
    "a NUL byte",
    lambda c: ["config", "--config", c.write("c.toml", b"[world]\x00\n")],
    "c.toml",
)
add(TOML, "a directory", lambda c: ["config", "--config", c.dir("c.toml")], "c.toml")
# a byte-order mark (as some editors save) was tomllib's "Invalid statement (at line 1...)"
add(TOML, "a byte-order mark",
    lambda c: ["config", "--config", c.write("c.toml", b"\xef\xbb\xbf[world]\nn_landmarks = 30\n")],
    "c.toml: begins with a byte-order mark")  # fmt: skip
# "4g" is quoted, so a quoted "2" looked right; the message said "one of 2, 4, 5, 4g, got '2'"
add(TOML, "features as the string 2",
    lambda c: ["config", "--config", c.toml('[learning]\nfeatures = "2"\n')],
    "without quotes")  # fmt: skip
add(TOML, "missing", lambda c: ["config", "--config", c.path("none.toml")], "none.toml")
add(TOML, "empty path", ["config", "--config", ""], "--config")
add(
    TOML,
    "evaluate --config bad",
    lambda c: ["evaluate", "--policy", "none", "--config", c.toml("[robot]\ndt = 0\n")],
    "robot.dt",
)
add(
    TOML,
    "train --config bad",
    lambda c: ["train", "--config", c.toml("[learning]\nk = 0\n"), "--out", c.path("o")],
    "learning.k",
)
add(
    TOML,
    "realdata --config bad",
    lambda c: [
        "realdata",
        "--data",
        str(EXCERPT),
        "--capacity",
        "3",
        "--config",
        c.toml("[sensor]\nfov = 9.0\n"),
    ],
    "sensor.fov",
)
add(
    TOML,
    "realdata --config fewer landmarks than the data",
    lambda c: realdata(str(EXCERPT), "--config", c.toml("[world]\nn_landmarks = 10\n")),
    "world.n_landmarks",
)
add(
    TOML,
    "reproduce --config bad",
    lambda c: ["reproduce", "--out", c.path("r"), "--config", c.toml("[robot]\ndrift = 1e308\n")],
    "robot.drift",
)
add(
    TOML,
    "reproduce --config a directory",
    lambda c: ["reproduce", "--out", c.path("r"), "--config", c.dir("cfg")],
    "--config",
)
add(
    TOML,
    "export --config bad",
    lambda c: ["export", "--config", c.toml("[filter]\nut_beta = -1.0\n"), "--out", c.path("o")],
    "filter.ut_beta",
)

# ============================================================================================
# k-NN policy files (policy.json + policy.npz)
KNN = "k-NN policy files"


def _npz_fifo(training: Path) -> str:
    _delete(training / "run-00" / "policy.npz")
    os.mkfifo(training / "run-00" / "policy.npz")
    return str(training / "run-00")


def evaluate_run(build):
    return lambda c: ["evaluate", "--policy", build(c), "--episodes", "2"]


def set_key(key, value):
    def edit(m):
        m[key] = value

    return edit


def drop_key(key):
    return lambda m: m.pop(key)


for label, edit in [
    ("k 50 -> 7", set_key("k", 7)),
    ("k_min > k", set_key("k_min", 99)),
    ("task moonwalk", set_key("task", "moonwalk")),
    ("bounds edited", lambda m: m["features"]["high"].__setitem__(0, 99.0)),
    ("extra key", set_key("comment", "hi")),
    ("radius -1", set_key("radius", -1)),
    ("radius 6 (beyond half the action gap)", set_key("radius", 6.0)),
    ("r_prior edited", set_key("r_prior", 0.0)),
    ("digest removed", drop_key("manifest_sha256")),
    ("digest garbage", set_key("manifest_sha256", "00")),
]:
    add(KNN, f"v2 manifest: {label}", evaluate_run(lambda c, e=edit: c.manifest(e)), "policy.json")
for label, edit, expect in [
    ("k 50 -> 20", set_key("k", 20), "'k' is 20 but its training_config says 50"),
    ("k_min > k", set_key("k_min", 99), "'k_min'"),
    ("k 1.5", set_key("k", 1.5), "'k'"),
    ("k true", set_key("k", True), "'k'"),
    ("task moonwalk", set_key("task", "moonwalk"), "'task'"),
    (
        "inverted bounds",
        lambda m: m["features"].update(low=m["features"]["high"], high=m["features"]["low"]),
        "bounds",
    ),
    ("extra key", set_key("comment", "hi"), "comment"),
    ("engine gpu", set_key("engine", "gpu"), "'engine'"),
    ("epsilon 2", set_key("epsilon", 2.0), "'epsilon'"),
    ("seed -1", set_key("seed", -1), "'seed'"),
    ("episodes 0", set_key("episodes", 0), "'episodes'"),
    ("n_visible -3", set_key("n_visible", -3.0), "'n_visible'"),
    ("points count wrong", set_key("points", {"reject": 1, "accept": 1}), "'points'"),
    (
        "training_config invalid",
        lambda m: m["training_config"]["filter"].update(capacity=0),
        "filter.capacity",
    ),
    (
        "training_config features differ",
        lambda m: m["training_config"]["learning"].update(features=2),
        "'features'",
    ),
    ("training_config not a table", set_key("training_config", [1]), "training_config"),
    ("lmsel_version a number", set_key("lmsel_version", 5), "lmsel_version"),
    ("arrays names another file", lambda m: m["arrays"].update(file="../x.npz"), "'arrays'"),
    ("a v1 file with a digest", set_key("manifest_sha256", "ab"), "manifest_sha256"),
    ("format_version 4", set_key("format_version", 4), "format version 4"),
    ("format_version '1'", set_key("format_version", "1"), "format version"),
    ("format_version true", set_key("format_version", True), "format version"),
    ("format other", set_key("format", "pickle"), "not an lmsel k-NN policy"),
    ("features count wrong", lambda m: m["features"].update(count=3), "features.count"),
    ("radius NaN", set_key("radius", float("nan")), "'radius'"),
]:
    add(
        KNN,
        f"v1 manifest: {label}",
        evaluate_run(lambda c, e=edit: c.manifest(e, version=1)),
        expect,
    )


def _poisoned(c, name, value=np.nan, every=False):
    run = Path(c.training()) / "run-00"
    with np.load(run / "policy.npz") as data:
        array = np.array(data[name], dtype=float)
    shutil.rmtree(c.tmp / "training")
    if every:
        array[...] = value
    else:
        array.flat[0] = value
    return array


for label, build, expect in [
    ("npz truncated", lambda c: _truncate(c.training() / "run-00" / "policy.npz"), "policy.npz"),
    (
        "npz garbage",
        lambda c: _replace(c.training() / "run-00" / "policy.npz", b"PK\x03\x04junk"),
        "policy.npz",
    ),
    ("npz deleted", lambda c: _delete(c.training() / "run-00" / "policy.npz"), "policy.npz"),
    (
        "npz is a directory",
        lambda c: _to_dir(c.training() / "run-00" / "policy.npz"),
        "policy.npz: array file named by the manifest is a directory",  # it said "missing"
    ),
    (
        "npz is a FIFO",
        lambda c: _npz_fifo(c.training()),
        "policy.npz: array file named by the manifest is a FIFO",
    ),
    (
        "manifest garbage",
        lambda c: _replace(c.training() / "run-00" / "policy.json", b"{ no"),
        "policy.json",
    ),
    (
        "manifest not UTF-8",
        lambda c: _replace(c.training() / "run-00" / "policy.json", b"\xff\xfe{}"),
        "policy.json",
    ),
    (
        "manifest a JSON list",
        lambda c: _replace(c.training() / "run-00" / "policy.json", b"[]"),
        "policy.json",
    ),
    (
        "manifest empty",
        lambda c: _replace(c.training() / "run-00" / "policy.json", b""),
        "policy.json",
    ),
    (
        "manifest is a directory",
        lambda c: _to_dir(c.training() / "run-00" / "policy.json"),
        "policy.json",
    ),
    ("points NaN", lambda c: c.arrays(points=_poisoned(c, "points")), "NaN"),
    # passed every check, then overflowed in the query (warnings on a success, values inf)
    (
        "returns all 1e308",
        lambda c: c.arrays(returns=_poisoned(c, "returns", 1e308, True)),
        "returns hold values beyond",
    ),
    (
        "a point at -1e200",
        lambda c: c.arrays(points=_poisoned(c, "points", -1e200)),
        "points hold values beyond",
    ),
    ("returns wrong shape", lambda c: c.arrays(returns=np.zeros(3)), "returns"),
    ("actions of another length", lambda c: c.arrays(actions=np.full(1, 7)), "actions"),
    (
        "pickled object array",
        lambda c: c.arrays(points=np.array([{"x": 1}], dtype=object)),
        "policy.npz",
    ),
]:
    add(KNN, label, evaluate_run(build), expect)


def _crafted_npz(run: Path, how: str, npz: str = "policy.npz") -> None:
    """Rewrite ``run/npz`` member by member (a header that claims 4e9 rows, a zip method
    zipfile does not read, or the encryption flag), its content otherwise the same."""
    import io
    import zipfile

    from numpy.lib import format as npy

    path = run / npz
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: np.array(data[name]) for name in data.files}
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, array in arrays.items():
            member = io.BytesIO()
            if how == "huge header" and array.ndim == 2:
                header = {"descr": array.dtype.str, "fortran_order": False,
                          "shape": (4_000_000_000, array.shape[1])}  # fmt: skip
                npy.write_array_header_1_0(member, header)
                member.write(array.tobytes())
            else:
                npy.write_array(member, array)
            archive.writestr(f"{name}.npy", member.getvalue())
    raw = bytearray(buffer.getvalue())
    if how != "huge header":  # every local (PK\3\4) and central (PK\1\2) header
        for signature, method_at, flags_at in ((b"PK\x03\x04", 8, 6), (b"PK\x01\x02", 10, 8)):
            at = raw.find(signature)
            while at >= 0:
                if how == "deflate64":
                    raw[at + method_at] = 9
                else:
                    raw[at + flags_at] |= 1
                at = raw.find(signature, at + 4)
    path.write_bytes(bytes(raw))


def _crafted_policy(c, how: str) -> str:
    from test_policy_files import rewrite_manifest

    from lmsel.learning.policy_file import sha256_of

    run = c.training() / "run-00"
    _crafted_npz(run, how)
    manifest = json.loads((run / "policy.json").read_text())
    rewrite_manifest(run, arrays={**manifest["arrays"], "sha256": sha256_of(run / "policy.npz")})
    return str(run)


for how, expect in (
    ("huge header", "claims 128,000,000,000 bytes"),  # numpy's MemoryError, a traceback
    ("deflate64", "not a readable .npz"),  # zipfile's NotImplementedError
    ("encrypted", "not a readable .npz"),  # zipfile's RuntimeError (password required)
):
    build = evaluate_run(lambda c, h=how: _crafted_policy(c, h))
    add(KNN, f"npz with checksums fixed: {how}", build, expect)


def _truncate(path: Path) -> str:
    path.write_bytes(path.read_bytes()[:100])
    return str(path.parent)


def _replace(path: Path, data: bytes) -> str:
    path.write_bytes(data)
    return str(path.parent)


def _delete(path: Path) -> str:
    path.unlink()
    return str(path.parent)


def _to_dir(path: Path) -> str:
    path.unlink()
    path.mkdir()
    return str(path.parent)


# ============================================================================================
# Compressed policy files (run-XX.json)
MLP = "compressed policy files"


def w1(value):
    return lambda r: r["parameters"]["w1"][0].__setitem__(0, value)


for label, edit, expect in [
    ("weight '0.5'", w1("0.5"), "w1"),
    ("weight '0x1p+99999'", w1("0x1p+99999"), "w1"),
    ("weight 'nan'", w1("nan"), "w1"),
    ("weight 'inf'", w1("inf"), "w1"),
    ("weight a number", w1(0.5), "w1"),
    ("weight ' 0x1p-1'", w1(" 0x1p-1"), "w1"),
    ("weight uppercase hex", w1("0X1.0000000000000P-1"), "w1"),
    ("weight '+0x1.0000000000000p-1'", w1("+0x1.0000000000000p-1"), "w1"),
    ("w1 two rows", lambda r: r["parameters"]["w1"].pop(), "w1"),
    ("b1 two values", lambda r: r["parameters"]["b1"].pop(), "b1"),
    ("b2 missing", lambda r: r["parameters"].pop("b2"), "parameters"),
    ("extra parameter", lambda r: r["parameters"].update(w3=["0x0.0p+0"]), "parameters"),
    ("parameters a list", lambda r: r.update(parameters=[]), "parameters"),
    ("architecture inputs 5", lambda r: r["architecture"].update(inputs=5), "architecture"),
    ("architecture hidden 4", lambda r: r["architecture"].update(hidden=4), "architecture"),
    ("architecture relu", lambda r: r["architecture"].update(activation="relu"), "architecture"),
    (
        "architecture parameters 20",
        lambda r: r["architecture"].update(parameters=20),
        "architecture",
    ),
    ("architecture missing", lambda r: r.pop("architecture"), "architecture"),
    ("threshold 0.6", lambda r: r.update(threshold=0.6), "threshold"),
    ("threshold true", lambda r: r.update(threshold=True), "threshold"),
    ("format_version 3", lambda r: r.update(format_version=3), "format version"),
    (
        "format_version 2 without a replacement network",
        lambda r: r.update(format_version=2),
        "'replacement' must be a table",
    ),
    ("format_version '1'", lambda r: r.update(format_version="1"), "format version"),
    ("format_version true", lambda r: r.update(format_version=True), "format version"),
    ("format other", lambda r: r.update(format="onnx"), "not an lmsel compressed policy"),
    ("extra key", lambda r: r.update(comment="hi"), "comment"),
    (
        "inverted bounds",
        lambda r: r["features"].update(low=r["features"]["high"], high=r["features"]["low"]),
        "bounds",
    ),
    (
        "unknown feature name",
        lambda r: r["features"]["names"].__setitem__(0, "mood"),
        "features.names",
    ),
    ("features count 3", lambda r: r["features"].update(count=3), "features.count"),
    # == took 4.0 and true for 4 and 1
    ("features count 4.0", lambda r: r["features"].update(count=4.0), "features.count"),
    ("format_version 1.0", lambda r: r.update(format_version=1.0), "format version 1.0"),
    ("architecture inputs 4.0", lambda r: r["architecture"].update(inputs=4.0), "architecture"),
    ("architecture outputs true", lambda r: r["architecture"].update(outputs=True), "architecture"),
    ("lmsel_version 1", lambda r: r.update(lmsel_version=1), "lmsel_version"),
    ("training a list", lambda r: r.update(training=[]), "training"),
]:
    add(
        MLP,
        label,
        lambda c, e=edit: ["evaluate", "--policy", c.compressed(e), "--episodes", "2"],
        f"{expect}",
    )
for label, text in [
    ("not JSON", "{ nope"),
    ("not UTF-8", b"\xff\xfe{}"),
    ("empty", ""),
    ("a JSON array", "[1, 2]"),
    ("deeply nested", "[" * 100000 + "]" * 100000),
]:
    add(
        MLP,
        label,
        lambda c, t=text: ["evaluate", "--policy", c.compressed(text=t), "--episodes", "2"],
        "run-00.json",
    )
add(
    MLP,
    "export of weight '0.5'",
    lambda c: ["export", "--policy", c.compressed(w1("0.5")), "--out", c.path("fw")],
    "w1",
)
add(
    MLP,
    "export of architecture hidden 4",
    lambda c: [
        "export",
        "--policy",
        c.compressed(lambda r: r["architecture"].update(hidden=4)),
        "--out",
        c.path("fw"),
    ],
    "architecture",
)
add(
    MLP,
    "verify of a NaN weight",
    lambda c: ["verify", "--episodes", "1", "--policy", c.compressed(w1("nan"))],
    "w1",
)
add(
    MLP,
    "realdata of an extra key",
    lambda c: (
        [
            *realdata(str(EXCERPT))[:5],
            "--policy",
            c.compressed(lambda r: r.update(x=1)),
            "--segment-seconds",
            "10",
        ]
    ),
    "run-00.json",
)


def _anticipatory_network(record: dict) -> None:
    """The reference network as one over the 4g set (its g_ant runs on numpy only), as a log
    training of --features 4g compresses to."""
    from lmsel.compression.mlp_policy import architecture, parameters_to_json
    from lmsel.config import Config
    from lmsel.features import FEATURE_SETS, FeatureSpec
    from lmsel.tasks import make_task

    config = Config()
    features = FeatureSpec.for_scenario(FEATURE_SETS["4g"], config, make_task(config))
    record["features"] = record["source"]["manifest"]["features"] = features.to_dict()
    record["architecture"] = architecture(features.count)
    record["parameters"] = parameters_to_json(np.full(22, 0.125), features.count)


add(
    MLP,
    "export of a 4g network, without --config",
    lambda c: ["export", "--policy", c.compressed(_anticipatory_network), "--out", c.path("fw")],
    "'g_ant' is computed on the numpy engine only",
)


def _swap_first_two_features(record: dict) -> None:
    for features in (record["features"], record["source"]["manifest"]["features"]):
        for key in ("names", "low", "high"):
            features[key][0], features[key][1] = features[key][1], features[key][0]


# it said "policy uses 4 features ... but the configuration provides learning.features = 4"
add(
    MLP,
    "export of a network whose features are in another order",
    lambda c: ["export", "--policy", c.compressed(_swap_first_two_features), "--out", c.path("fw")],
    "in another order (m, d_est, phi, d_l)",
)


def _edited_bound(record: dict) -> None:
    record["features"]["high"][0] = 45.0  # d_est's, 44 in its run: plausible, and read by none


def _edited_names(record: dict) -> None:
    record["features"]["names"][0], record["features"]["names"][1] = "m", "d_est"


for command, rest in (
    ("evaluate", ["--episodes", "1"]),
    ("export", ["--out", "fw"]),
    ("verify", []),
):
    add(
        MLP,
        f"{command} of a network whose bounds were edited (not its source run's)",
        lambda c, command=command, rest=rest: [
            command,
            "--policy",
            c.compressed(_edited_bound),
            *[c.path(v) if v == "fw" else v for v in rest],
        ],
        "feature 'd_est': bounds [0.0, 45.0] differ from its source run's [0.0, 44.0]",
    )
add(
    MLP,
    "evaluate of a network whose feature names were edited",
    lambda c: ["evaluate", "--policy", c.compressed(_edited_names), "--episodes", "1"],
    "its source run's (source.manifest) d_est, m, phi, d_l",
)


# ============================================================================================
# Training directories, checkpoints and --resume
TRAIN = "training dirs and checkpoints"


def _run_copied(c, name: str = "run-05", **manifest) -> Path:
    """The tiny training with run-00 copied to ``name`` (its manifest changed, digest fixed)."""
    from test_policy_files import rewrite_manifest

    training = c.training()
    shutil.copytree(training / "run-00", training / name)
    if manifest:
        rewrite_manifest(training / name, **manifest)
    return training


def _record(training: Path, text: str | None) -> Path:
    """The training with its training.json deleted (None) or replaced by ``text``."""
    if text is None:
        (training / "training.json").unlink()
    else:
        (training / "training.json").write_text(text)
    return training


def _another_seed_no_record(c) -> Path:
    return _record(_run_copied(c, "run-01", run=1, seed=7), None)


def _runs_as_text(c) -> Path:
    training = c.training()
    record = (training / "training.json").read_text().replace('"runs": 1', '"runs": "1"')
    return _record(training, record)


def _reading(command: str, build):
    """evaluate or compress of the training ``build`` makes."""
    if command == "evaluate":
        return lambda c: ["evaluate", "--policy", str(build(c)), "--episodes", "1"]
    return lambda c: ["compress", str(build(c)), "--out", c.path("o"), *COMPRESS_TINY]


COMPRESS_TINY = ["--rollouts", "2", "--search-generations", "0", "--guard-episodes", "0"]
# compress took what evaluate refused (it wrote one network per copied run), and both took
# a training.json that is no record
for label, build, expect in (
    ("a run copied to a second name", _run_copied, "holds run 0, not run 05"),
    ("a run of another seed, no training.json", _another_seed_no_record,
     "its seed differs from run-00's"),
    ("a training.json that is a list", lambda c: _record(c.training(), "[]"), "not the record of"),
    ("a training.json of runs '1'", _runs_as_text, "'runs' must be an integer"),
):  # fmt: skip
    for command in ("evaluate", "compress"):
        add(TRAIN, f"{command} of a training with {label}", _reading(command, build), expect)


def _networks(c, *names: str) -> str:
    """A folder of copies of the reference network under ``names``."""
    for name in names:
        shutil.copyfile(REFERENCE, Path(c.dir("nets")) / name)
    return c.path("nets")


def _training_and_network(c) -> str:
    training = c.training()
    shutil.copyfile(REFERENCE, training / "run-00.json")
    return str(training)


def _another_training(c) -> str:
    c.write("other/run-00/policy.json", "{}")
    return c.path("other")


# a network of run 0 named run-01.json was one more run
add(MLP, "a folder of networks, one a copy under another run's name",
    lambda c: ["evaluate", "--policy", _networks(c, "run-00.json", "run-01.json")],
    "holds a network of run-00, not of run-01")  # fmt: skip
# evaluate read the networks, compress the k-NN runs
add(
    MLP,
    "a folder of a training and its networks",
    lambda c: ["evaluate", "--policy", _training_and_network(c)],
    "holds both a k-NN training",
)
add(OUT, "train --out a folder of networks", lambda c: ["train", "--config", c.toml(TINY_TOML),
    *TRAIN_ARGS, "--out", _networks(c, "run-00.json")], "holds compressed networks")  # fmt: skip
add(OUT, "compress --out another training",
    lambda c: ["compress", str(c.training()), "--out", _another_training(c), *COMPRESS_TINY],
    "holds a k-NN training")  # fmt: skip


def resume(c, prepare):
    out = c.training()
    prepare(out)
    return ["train", "--config", c.toml(TINY_TOML), *TRAIN_ARGS, "--out", str(out), "--resume"]


def _checkpoint(out: Path, data: bytes):
    (out / "run-00" / "policy.json").unlink()
    (out / "run-00" / "checkpoint.npz").write_bytes(data)


def _checkpoint_of(out: Path, meta: dict | str, **arrays):
    (out / "run-00" / "policy.json").unlink()
    buffer = {
        "points": np.zeros((2, 4)),
        "actions": np.array([0, 1]),
        "returns": np.zeros(2),
        "static_count": np.array(2),
        "errors": np.array([1.0]),
    }
    buffer.update(arrays)
    text = meta if isinstance(meta, str) else json.dumps(meta)
    buffer["meta"] = np.frombuffer(text.encode(), dtype=np.uint8)
    with open(out / "run-00" / "checkpoint.npz", "wb") as handle:
        np.savez(handle, **buffer)


def _identity(out: Path) -> dict:
    record = json.loads((out / "training.json").read_text())
    return {k: record[k] for k in ("task", "seed", "config")}


for label, prepare, expect in [
    (
        "training.json garbage",
        lambda o: (o / "training.json").write_text("{ nope"),
        "training.json",
    ),
    (
        "training.json not UTF-8",
        lambda o: (o / "training.json").write_bytes(b"\xff"),
        "training.json",
    ),
    ("training.json a list", lambda o: (o / "training.json").write_text("[]"), "training.json"),
    (
        "training.json other format",
        lambda o: (o / "training.json").write_text('{"format": 1}'),
        "training.json",
    ),
    ("training.json a directory", lambda o: _to_dir(o / "training.json"), "training.json"),
    (
        "training of another seed",
        lambda o: (o / "training.json").write_text(
            json.dumps({**json.loads((o / "training.json").read_text()), "seed": 9})
        ),
        "holds another training (seed: 9 there, 0 here)",
    ),
    (
        "policy.json garbage",
        lambda o: (o / "run-00" / "policy.json").write_text("{"),
        "policy.json",
    ),
    (
        "policy.json edited k",
        lambda o: _edit_json(o / "run-00" / "policy.json", k=7),
        "policy.json",
    ),
    ("policy.npz truncated", lambda o: _truncate(o / "run-00" / "policy.npz"), "policy.npz"),
    ("checkpoint garbage", lambda o: _checkpoint(o, b"garbage"), "checkpoint.npz"),
    ("checkpoint empty", lambda o: _checkpoint(o, b""), "checkpoint.npz"),
    (
        "checkpoint of another training",
        lambda o: _checkpoint_of(o, {"identity": {}, "run": 0}),
        "checkpoint.npz",
    ),
    ("checkpoint meta a list", lambda o: _checkpoint_of(o, "[]"), "checkpoint.npz"),
    ("checkpoint meta not JSON", lambda o: _checkpoint_of(o, "{"), "checkpoint.npz"),
    (
        "checkpoint with NaN r_prior",
        lambda o: _checkpoint_of(
            o, {"identity": _identity(o), "run": 0, "n_visible": 1.0, "r_prior": float("nan")}
        ),
        "r_prior",
    ),
    (
        "checkpoint arrays misfit",
        lambda o: _checkpoint_of(
            o,
            {"identity": _identity(o), "run": 0, "n_visible": 1.0, "r_prior": 0.0},
            points=np.zeros((3, 2)),
        ),
        "checkpoint.npz",
    ),
    (
        "checkpoint is a directory",
        lambda o: (
            _delete(o / "run-00" / "policy.json"),
            (o / "run-00" / "checkpoint.npz").mkdir(),
        ),
        "checkpoint.npz",
    ),
]:
    add(TRAIN, f"--resume with {label}", lambda c, p=prepare: resume(c, p), expect)
add(
    TRAIN,
    "evaluate a training with a damaged run",
    lambda c: [
        "evaluate",
        "--policy",
        str(Path(_replace(c.training() / "run-00" / "policy.json", b"{")).parent),
        "--episodes",
        "2",
    ],
    "policy.json",
)


def _second_run_damaged(c) -> str:
    """The tiny training with a second run whose arrays are cut short."""
    training = c.training()
    shutil.copytree(training / "run-00", training / "run-01")
    npz = training / "run-01" / "policy.npz"
    npz.write_bytes(npz.read_bytes()[:100])
    return str(training)


# compress wrote run-00.json, then failed on run-01, and the corrected rerun was refused
add(TRAIN, "compress of two runs, the second damaged",
    lambda c: ["compress", _second_run_damaged(c), "--out", c.path("o"), "--rollouts", "2",
               "--search-generations", "0", "--guard-episodes", "0"],
    "run-01/policy.npz")  # fmt: skip
add(TRAIN, "compress into its own training",
    lambda c: ["compress", str(c.training()), "--out", str(c.tmp / "training"), "--rollouts",
               "2", "--search-generations", "0", "--guard-episodes", "0"],
    "is the training")  # fmt: skip
add(
    TRAIN,
    "compress a damaged run",
    lambda c: [
        "compress",
        str(Path(_replace(c.training() / "run-00" / "policy.npz", b"x")).parent),
        "--out",
        c.path("o"),
    ],
    "policy.npz",
)


def _edit_json(path: Path, **changes) -> None:
    record = json.loads(path.read_text())
    record.update(changes)
    path.write_text(json.dumps(record))


# ============================================================================================
# MRCLAM run folders
DATA = "MRCLAM folders"


def _ranges(value: str):
    def edit(rows):
        return [[*row[:2], value, *row[3:]] for row in rows]

    return edit


def _logs_cut_after_training(c) -> list[str]:
    """A log training on a copy of the excerpt, whose odometry is then cut short."""
    data = c.tmp / "logs"
    shutil.copytree(EXCERPT, data)
    out = c.path("t")
    assert main([*LOG_TRAIN[:2], str(data), *LOG_TRAIN[3:], "--horizon", "10", "--quiet",
                 "--out", out]) == 0  # fmt: skip
    odometry = data / "Robot3_Odometry.dat.gz"
    lines = gzip.decompress(odometry.read_bytes()).splitlines(keepends=True)
    odometry.write_bytes(gzip.compress(b"".join(lines[:1100])))
    return ["compress", out, "--out", c.path("net")]


def _shifted_rows(rows):
    return [[f"{float(row[0]) - 100000:.3f}", *row[1:]] for row in rows]


# segments replayed odometry alone and reported every policy tied (windows refused it)
for command in ("realdata", "verify"):
    add(DATA, f"{command} --segment-seconds on measurements 1e5 s before the odometry",
        lambda c, command=command: (realdata(c.mrclam(Robot3_Measurement=_shifted_rows))
            if command == "realdata" else ["verify", "--data", c.mrclam(
                Robot3_Measurement=_shifted_rows), "--segment-seconds", "10"]),
        "robot 3's log in")  # fmt: skip

# the compression distilled the windows the folder held now, 1 of the training's 2
add(DATA, "compress of a log training whose logs were cut since", _logs_cut_after_training,
    "its training drew from 2 windows of 10 s")  # fmt: skip


def _beside_its_gzip(c) -> list[str]:
    """Robot3_Odometry.dat and a .gz of another log (half of it) in one folder."""
    folder = Path(c.mrclam())
    plain = (folder / "Robot3_Odometry.dat").read_bytes()
    (folder / "Robot3_Odometry.dat.gz").write_bytes(gzip.compress(plain[: len(plain) // 2]))
    return realdata(str(folder))


# the plain file was read in silence, and the error then blamed --segment-seconds
add(DATA, "a .dat beside a .dat.gz of another log", _beside_its_gzip,
    "Robot3_Odometry.dat and Robot3_Odometry.dat.gz are both there and differ")  # fmt: skip


def _diverging(c, command: str) -> list[str]:
    data = c.mrclam(Robot3_Measurement=_ranges("1e-300"))
    if command == "realdata":
        return realdata(data)
    return [*LOG_TRAIN[:2], data, *LOG_TRAIN[3:], "--horizon", "10", "--out", c.path("t")]


# the message said "the filter diverged (... the filter diverged (...) ...) ...", and
# training.json and run-00/ stayed, so the rerun on fixed logs was refused
for command in ("train", "realdata"):
    add(
        DATA,
        f"{command} on a log whose ranges of 1e-300 m make the filter diverge",
        lambda c, command=command: _diverging(c, command),
        "segment 1 (from log time 1248446214.649 s): observed sub-state covariance",
    )

HEADER = "# header\n# header\n# header\n# header\n"
for label, files, expect in [
    ("no Barcodes.dat", {"Barcodes": None}, "Barcodes.dat"),
    ("no Landmark_Groundtruth.dat", {"Landmark__Groundtruth": None}, "Landmark_Groundtruth"),
    ("no measurement file", {"Robot3__Measurement": None}, "Robot3_Measurement"),
    ("no ground truth file", {"Robot3__Groundtruth": None}, "Robot3_Groundtruth"),
    ("no odometry at all", {"Robot3__Odometry": None}, "RobotN_Odometry"),
    ("empty odometry", {"Robot3__Odometry": ""}, "Robot3_Odometry.dat"),
    ("header-only odometry", {"Robot3__Odometry": HEADER}, "Robot3_Odometry.dat"),
    ("one odometry row", {"Robot3__Odometry": lambda r: r[:1]}, "Robot3_Odometry.dat"),
    (
        "odometry of 2 columns",
        {"Robot3__Odometry": lambda r: [x[:2] for x in r]},
        "Robot3_Odometry.dat",
    ),
    ("odometry not numeric", {"Robot3__Odometry": set_row(3, 1, "fast")}, "Robot3_Odometry"),
    ("odometry NaN", {"Robot3__Odometry": set_row(3, 1, "nan")}, "data row 4"),
    ("odometry speed 1e300", {"Robot3__Odometry": set_row(5, 1, "1e300")}, "data row 6"),
    ("odometry turn rate 1e3", {"Robot3__Odometry": set_row(5, 2, "1e3")}, "data row 6"),
    ("odometry time backwards", {"Robot3__Odometry": set_row(5, 0, "0")}, "Robot3_Odometry"),
    ("odometry not ASCII", {"Robot3__Odometry": HEADER.encode() + b"\xe9\n"}, "Robot3_Odometry"),
    ("empty Barcodes.dat", {"Barcodes": ""}, "Barcodes.dat"),
    ("header-only Barcodes.dat", {"Barcodes": HEADER}, "Barcodes.dat"),
    ("barcode subject 61.7", {"Barcodes": set_row(7, 0, "61.7")}, "data row 8"),
    ("barcode 5.5", {"Barcodes": set_row(2, 1, "5.5")}, "data row 3"),
    ("barcode listed twice", {"Barcodes": lambda r: [*r, r[-1]]}, "Barcodes.dat"),
    ("barcode subject 0", {"Barcodes": set_row(0, 0, "0")}, "Barcodes.dat"),
    ("Barcodes.dat of 3 columns", {"Barcodes": lambda r: [[*x, "1"] for x in r]}, "Barcodes"),
    ("empty Landmark_Groundtruth", {"Landmark__Groundtruth": ""}, "Landmark_Groundtruth"),
    (
        "landmark subjects not consecutive",
        {"Landmark__Groundtruth": set_row(3, 0, "40")},
        "Landmark_Groundtruth",
    ),
    ("landmark subject 5", {"Landmark__Groundtruth": set_row(0, 0, "5")}, "Landmark_Groundtruth"),
    # Python's "'ascii' codec can't decode byte 0xc3 in position 57", no line or row
    (
        "a non-ASCII digit in a data row",
        {"Robot3__Measurement": set_row(4, 2, "\u0661.5")},
        "Robot3_Measurement.dat: line ",
    ),
    # it blamed the measurement file for a ground truth cut short
    (
        "Landmark_Groundtruth.dat cut to 3 landmarks",
        {"Landmark__Groundtruth": lambda rows: rows[:3]},
        "Landmark_Groundtruth.dat: lists landmarks 6 to 8, but Robot",
    ),
    ("landmark subject 6.5", {"Landmark__Groundtruth": set_row(0, 0, "6.5")}, "data row 1"),
    ("landmark x 1e300", {"Landmark__Groundtruth": set_row(2, 1, "1e300")}, "data row 3"),
    ("empty measurements", {"Robot3__Measurement": ""}, "Robot3_Measurement.dat"),
    ("header-only measurements", {"Robot3__Measurement": HEADER}, "Robot3_Measurement.dat"),
    (
        "only unknown barcodes",
        {"Robot3__Measurement": lambda r: [[x[0], "999", *x[2:]] for x in r]},
        "Robot3_Measurement.dat",
    ),
    ("range 0", {"Robot3__Measurement": set_row(4, 2, "0")}, "data row 5"),
    ("range -1.682", {"Robot3__Measurement": set_row(4, 2, "-1.682")}, "data row 5"),
    ("range 1e10", {"Robot3__Measurement": set_row(4, 2, "1e10")}, "data row 5"),
    ("bearing 1e10", {"Robot3__Measurement": set_row(4, 3, "1e10")}, "data row 5"),
    ("bearing inf", {"Robot3__Measurement": set_row(4, 3, "inf")}, "data row 5"),
    ("measured barcode 14.5", {"Robot3__Measurement": set_row(4, 1, "14.5")}, "data row 5"),
    (
        "measurement time backwards",
        {"Robot3__Measurement": set_row(9, 0, "1")},
        "Robot3_Measurement",
    ),
    ("empty ground truth", {"Robot3__Groundtruth": ""}, "Robot3_Groundtruth.dat"),
    ("one ground-truth row", {"Robot3__Groundtruth": lambda r: r[:1]}, "Robot3_Groundtruth"),
    ("ground-truth heading 1e10", {"Robot3__Groundtruth": set_row(2, 3, "1e10")}, "data row 3"),
    ("ground-truth x 1e300", {"Robot3__Groundtruth": set_row(2, 1, "1e300")}, "data row 3"),
    (
        "ground-truth time backwards",
        {"Robot3__Groundtruth": set_row(5, 0, "0")},
        "Robot3_Groundtruth",
    ),
    (
        "a log shorter than one segment",
        {"Robot3__Odometry": lambda r: r[:300]},
        "--segment-seconds",
    ),
]:
    add(DATA, label, lambda c, f=files: realdata(c.mrclam(**f)), expect)
add(
    DATA,
    "--horizon on a log with no landmark observation",
    lambda c: windows(c.mrclam(Robot3__Measurement=lambda r: [[x[0], "5", *x[2:]] for x in r])),
    "Robot3_Measurement.dat",
)
add(
    DATA,
    "--horizon longer than a shortened log",
    lambda c: windows(c.mrclam(Robot3__Odometry=lambda r: r[:300])),
    "--horizon",
)
add(DATA, "garbage .gz", lambda c: realdata(_gz_garbage(c)), "Robot3_Odometry.dat.gz")


def _nanoseconds(rows):
    return [[f"{round(float(x[0]) * 1e9):d}", *x[1:]] for x in rows]


def _gap(rows, seconds=1e5):
    half = len(rows) // 2
    return rows[:half] + [[f"{float(x[0]) + seconds:.3f}", *x[1:]] for x in rows[half:]]


# Times in ns made every command cutting segments loop for ever (at 1e18 a 20 s step does not
# move a double); a gap of 1e5 s gave 5001 segments, nearly all of them inside the gap.
def _train_on(c, data: str) -> list[str]:
    return ["train", "--data", data, "--capacity", "3", "--horizon", "20", "--out", c.path("t")]


for label, command, edit, blamed in [
    ("realdata of odometry times in ns", lambda c, d: realdata(d),
     {"Robot3__Odometry": _nanoseconds}, "Robot3_Odometry.dat"),
    ("verify --data of measurement times in ns", lambda c, d: ["verify", "--data", d],
     {"Robot3__Measurement": _nanoseconds}, "Robot3_Measurement.dat"),
    ("train --data of ground-truth times in ns", _train_on,
     {"Robot3__Groundtruth": _nanoseconds}, "Robot3_Groundtruth.dat"),
    ("realdata of a 1e5 s gap in the odometry", lambda c, d: realdata(d),
     {"Robot3__Odometry": _gap}, "Robot3_Odometry.dat"),
    ("windows of a 1e5 s gap in the ground truth", lambda c, d: windows(d),
     {"Robot3__Groundtruth": _gap}, "Robot3_Groundtruth.dat"),
]:  # fmt: skip
    add(DATA, label, lambda c, m=command, e=edit: m(c, c.mrclam(**e)), blamed)

add(DATA, "data folder is a file", lambda c: realdata(c.write("run", "x")), "run")
add(DATA, "empty data folder", lambda c: realdata(c.dir("run")), "run")
add(
    DATA,
    "verify --data with empty measurements",
    lambda c: ["verify", "--data", c.mrclam(Robot3__Measurement="")],
    "Robot3_Measurement.dat",
)
add(
    DATA,
    "verify --data of a 20 s log",
    lambda c: [
        "verify",
        "--data",
        c.mrclam(Robot3__Odometry=lambda r: r[:300]),
        "--segment-seconds",
        "60",
    ],
    "--segment-seconds",
)


def _gz_garbage(c) -> str:
    folder = c.mrclam(Robot3__Odometry=None)
    (Path(folder) / "Robot3_Odometry.dat.gz").write_bytes(b"\x1f\x8b garbage")
    return folder


# ============================================================================================
# Found by a hostile-input hunt (2026-12-24): numbers beyond a float, dtypes that are not
# numbers, diverging filters on the firmware's engines, inputs that are not regular files,
# an output that is one of the command's inputs
HUGE = "9" * 400  # an integer no float holds: JSON and TOML read it as a Python int
LINE_LIMIT = 1000  # characters of an error line, a temporary folder's path included


def _manifest_fields(c, **changes) -> str:
    """The tiny run with manifest fields changed and its digest fixed."""
    from test_policy_files import rewrite_manifest

    run = c.training() / "run-00"
    rewrite_manifest(run, **changes)
    return str(run)


def _manifest_bounds(c, low0) -> str:
    from test_policy_files import rewrite_manifest

    run = c.training() / "run-00"
    features = json.loads((run / "policy.json").read_text())["features"]
    features["low"][0] = low0
    rewrite_manifest(run, features=features)
    return str(run)


def _fifo(c, name: str) -> str:
    path = c.tmp / name
    os.mkfifo(path)
    return str(path)


for name in ("anticipatory:horizon", "track-length:k", "evict-oldest:stale", "planner:samples"):
    add(
        CLI,
        f"evaluate --policy {name}=<400 digits>",
        ["evaluate", "--policy", f"{name}={HUGE}", "--episodes", "2"],
        name.split(":")[1],
    )
add(
    CLI,
    "evaluate --engine c --landmarks 0",
    ["evaluate", "--policy", "m-first", "--landmarks", "0", "--capacity", "1", "--engine", "c"],
    "n_landmarks",
)
add(
    CLI,
    "verify --landmarks 0",
    ["verify", "--landmarks", "0", "--capacity", "1", "--episodes", "1"],
    "n_landmarks",
)
add(CLI, "evaluate --policy a FIFO", lambda c: ["evaluate", "--policy", _fifo(c, "p.json")], "FIFO")
add(CLI, "evaluate --policy /dev/zero", ["evaluate", "--policy", "/dev/zero"], "device")
# int() read these: 1_00 as 100, U+0661 U+0660 as 10
for label, ids in (("underscores", "1_00"), ("Arabic-Indic digits", "\u0661\u0660")):
    add(CLI, f"export --id-map with {label}",
        lambda c, i=ids: ["export", "--id-map", c.write("ids.txt", ",".join([i] * 50)), "--out",
                          c.path("fw")],
        "is not an integer")  # fmt: skip
# it said "sensor ids must be distinct integers", naming neither the id nor where it is
add(CLI, "export --id-map with an id twice",
    lambda c: ["export", "--id-map", c.write("ids.txt", " ".join(map(str, [*range(49), 7]))),
               "--out", c.path("fw")],
    "--id-map: sensor id 7 is given twice (landmarks 7 and 49)")  # fmt: skip
add(
    CLI,
    "export --id-map a FIFO",
    lambda c: ["export", "--id-map", _fifo(c, "ids.txt"), "--out", c.path("fw")],
    "--id-map",
)
add(
    OUT,
    "evaluate --out is its --policy",
    lambda c: [
        "evaluate",
        "--policy",
        c.compressed(),
        "--episodes",
        "2",
        "--out",
        c.path("run-00.json"),
    ],
    "input",
)
add(
    OUT,
    "evaluate --out is its --policy, after a comma and a space",
    lambda c: [
        "evaluate",
        "--policy",
        f"m-first, {c.compressed()}",
        "--episodes",
        "2",
        "--out",
        c.path("run-00.json"),
    ],
    "input",
)
add(
    OUT,
    "evaluate --out inside its --policy's training",
    lambda c: [
        "evaluate",
        "--policy",
        str(c.training()),
        "--episodes",
        "2",
        "--out",
        str(c.tmp / "training" / "run-00" / "policy.json"),
    ],
    "input",
)
add(
    OUT,
    "config --out is its --config",
    lambda c: ["config", "--config", c.toml("[world]\nheight = 40.0\n"), "--out", c.path("c.toml")],
    "input",
)
add(TOML, "world.width <400 digits>", lambda c: ["config", "--config", c.toml(
    f"[world]\nwidth = {HUGE}\n")], "world.width")  # fmt: skip
add(TOML, "world.start [<400 digits>, 1.0]", lambda c: ["config", "--config", c.toml(
    f"[world]\nstart = [{HUGE}, 1.0]\n")], "world.start")  # fmt: skip
# tomllib's cost grows with the square of a dotted key's parts: 10^4 parts in 20 KB took 7 s
# and 423 MB, 10^5 were killed; refused before tomllib reads them, as is a config over 1 MiB
add(TOML, "a dotted key of 10^4 parts", lambda c: ["config", "--config", c.toml(
    "a" + ".a" * 10_000 + " = 1\n")], "dotted key")  # fmt: skip
add(TOML, "a dotted key of quoted parts", lambda c: ["config", "--config", c.toml(
    '"a" . ' * 100 + "b = 1\n")], "dotted key")  # fmt: skip
add(TOML, "a config of 2 MB", lambda c: ["config", "--config", c.toml(
    "# padding\n" * 200_000)], "more than a config")  # fmt: skip
DIVERGING = "[filter]\nprocess_noise_scale = 1e6\n"  # noise no filter's arithmetic holds
for label, engine, extra in [
    ("on the exact engine", "exact", ["--episodes", "2"]),
    ("on the c engine", "c", ["--episodes", "2"]),
    ("in a worker process (numpy engine, --jobs 2)", "numpy", ["--episodes", "4", "--jobs", "2"]),
    ("in a worker process (c engine, --jobs 2)", "c", ["--episodes", "4", "--jobs", "2"]),
]:
    add(
        TOML,
        f"filter diverging {label}",
        lambda c, e=engine, x=extra: [
            "evaluate",
            "--config",
            c.toml(DIVERGING),
            "--policy",
            "m-first",
            "--engine",
            e,
            *x,
        ],
        "diverged",
    )
add(
    TOML,
    "filter diverging in verify",
    lambda c: [
        "verify",
        "--config",
        c.toml(DIVERGING),
        "--episodes",
        "1",
    ],
    "diverged",
)
for key in ("r_prior", "epsilon", "n_visible"):
    add(
        KNN,
        f"manifest {key} <400 digits>",
        evaluate_run(lambda c, k=key: _manifest_fields(c, **{k: int(HUGE)})),
        key,
    )
add(KNN, "bound <400 digits>", evaluate_run(lambda c: _manifest_bounds(c, -int(HUGE))), "bounds")
add(KNN, "bounds +-1e308", evaluate_run(lambda c: _manifest_bounds(c, -1e308)), "bounds")
for label, build, expect in [
    ("points as text", lambda c: c.arrays(points=np.full((2, 4), "x")), "points"),
    ("returns as text", lambda c: c.arrays(returns=np.full(2, "x")), "returns"),
    ("points complex", lambda c: c.arrays(points=np.zeros((2, 4)) + 0j), "points"),
    ("points datetimes", lambda c: c.arrays(points=np.zeros((2, 4), "datetime64[s]")), "points"),
    ("static_count text", lambda c: c.arrays(static_count=np.array("x")), "static_count"),
    ("static_count 2.5", lambda c: c.arrays(static_count=np.array(2.5)), "static_count"),
]:
    add(KNN, label, evaluate_run(build), expect)
for label, edit, expect in [
    ("bound <400 digits>", lambda r: r["features"]["low"].__setitem__(0, -int(HUGE)), "bounds"),
    (
        "bounds [0, 5e-324]",
        lambda r: r["features"].update(low=[0.0] * 4, high=[5e-324] * 4),
        "bounds",
    ),
    ("weight 1e200", w1((1e200).hex()), "w1"),
    ("weight 2^101", w1((2.0**101).hex()), "w1"),
]:
    add(
        MLP,
        label,
        lambda c, e=edit: ["evaluate", "--policy", c.compressed(e), "--episodes", "2"],
        expect,
    )
add(
    MLP,
    "export a weight beyond float32",
    lambda c: ["export", "--policy", c.compressed(w1((1e200).hex())), "--out", c.path("fw")],
    "w1",
)
for label, meta, arrays, expect in [
    ("n_visible <400 digits>", {"n_visible": int(HUGE), "r_prior": 0.0}, {}, "n_visible"),
    ("n_visible -5", {"n_visible": -5.0, "r_prior": 0.0}, {}, "n_visible"),
    (
        "complex points",
        {"n_visible": 1.0, "r_prior": 0.0},
        {"points": np.zeros((2, 4)) + 0j},
        "points",
    ),
]:
    add(
        TRAIN,
        f"--resume with a checkpoint of {label}",
        lambda c, m=meta, a=arrays: resume(
            c, lambda o: _checkpoint_of(o, {"identity": _identity(o), "run": 0, **m}, **a)
        ),
        expect,
    )


# A second hunt (2026-12-24): finite floats whose periods are not, damaged gzip streams,
# identities beyond int32, logs whose measurements lie outside their span, prefixes that hide
# a C standard header
for label, argv in [
    ("realdata --horizon 1e308", lambda c: windows(str(EXCERPT), "--horizon", "1e308")),
    ("realdata --stride 1e308", lambda c: windows(str(EXCERPT), "--horizon", "10", "--stride",
                                                  "1e308")),
    ("realdata --segment-seconds 1e308", lambda c: [*realdata(str(EXCERPT))[:-1], "1e308"]),
    ("train --data --horizon 1e308", lambda c: [*LOG_TRAIN, "--out", c.path("t"), "--horizon",
                                                "1e308"]),
    ("verify --data --segment-seconds 1e308", lambda c: ["verify", "--data", str(EXCERPT),
                                                         "--segment-seconds", "1e308"]),
]:  # fmt: skip
    add(CLI, label, argv, label.split()[-2])
# test, all, install: CMake's reserved target names (the package did not configure);
# left_config: the configuration header of an export with --prefix left; lmsel_selector,
# lmsel_half: names of a default export (lmsel_selector_init, LMSEL_HALF_GOAL_TOLERANCE)
# m: the library target linked to libm, itself; atomic, pthread_mutex, posix_spawnattr,
# inet6_opt, atomic_flag: names C11 and POSIX headers hold (atomic_init, pthread_mutex_init)
for prefix in ("math", "string", "stdint", "f", "x", "mtx", "sem", "si", "golden", "test",
               "all", "install", "left_config", "lmsel_selector", "lmsel_half", "m", "atomic",
               "pthread_mutex", "posix_spawnattr", "inet6_opt", "atomic_flag"):  # fmt: skip
    add(
        CLI,
        f"export --prefix {prefix}",
        lambda c, p=prefix: ["export", "--prefix", p, "--out", c.path("fw")],
        "--prefix",
    )

# realdata's report is written last, and never inside the folders of its other outputs: a
# trajectory path in the way replaced --out before failing, and --out inside --trajectories
# was replaced by the index
add(
    OUT,
    "realdata --trajectories with index.json a folder, beside an existing --out",
    lambda c: realdata(
        str(EXCERPT),
        "--out",
        c.write("keep.json", "{}"),
        "--trajectories",
        str(Path(c.dir("tj/index.json")).parent),
    ),
    "index.json",
)
for flag in ("--trajectories", "--plot"):
    add(
        OUT,
        f"realdata --out inside its {flag} folder",
        lambda c, f=flag: realdata(
            str(EXCERPT), "--out", str(Path(c.dir("o")) / "index.json"), f, c.path("o")
        ),
        "inside",
    )


def _export_with(c, blocker: str, folder: bool) -> str:
    """An export folder of an earlier export, with ``blocker`` a folder (or a file) where the
    export puts a file (or a folder)."""
    out = c.path("fw")
    assert run_main(["export", "--out", out, "--selector", "m-first"]) == 0
    path = Path(out) / blocker
    if path.is_dir():
        shutil.rmtree(path)
    elif path.is_file():
        path.unlink()
    if folder:
        path.mkdir(parents=True)
    else:
        path.write_text("x")
    return out


M_FIRST_5 = ["--selector", "m-first", "--capacity", "5"]  # another export than the earlier one
# every path an export writes is checked before its first file: it failed halfway before,
# with 10 files of the earlier export already replaced (or a FileExistsError traceback)
add(
    OUT,
    "export over an earlier one whose zephyr/module.yml is a folder",
    lambda c: ["export", "--out", _export_with(c, "zephyr/module.yml", True), *M_FIRST_5],
    "module.yml",
)
add(
    OUT,
    "export where examples is a file",
    lambda c: ["export", "--out", _export_with(c, "examples", False), *M_FIRST_5],
    "examples",
)
add(
    OUT,
    "export --out holding its --policy as library.json",
    lambda c: [
        "export",
        "--policy",
        c.write("fq/library.json", REFERENCE.read_text()),
        "--out",
        c.path("fq"),
    ],
    "input",
)


def _gzip_corrupt(c) -> str:
    """The odometry as a .gz whose header is sound and whose deflate stream is not."""
    folder = Path(c.mrclam(Robot3__Odometry=None))
    data = bytearray(gzip.compress((EXCERPT / "Robot3_Odometry.dat.gz").read_bytes()))
    data[40:120] = bytes(b ^ 0xFF for b in data[40:120])
    (folder / "Robot3_Odometry.dat.gz").write_bytes(bytes(data))
    return str(folder)


add(DATA, "odometry .gz with a corrupt deflate stream", lambda c: realdata(_gzip_corrupt(c)),
    "Robot3_Odometry.dat.gz")  # fmt: skip
add(DATA, "a subject of 1e20 in Barcodes.dat",
    lambda c: realdata(c.mrclam(Barcodes=set_row(0, 0, "1e20"))), "Barcodes.dat")  # fmt: skip
add(DATA, "a barcode of 1e20 in Barcodes.dat",
    lambda c: realdata(c.mrclam(Barcodes=set_row(0, 1, "1e20"))), "Barcodes.dat")  # fmt: skip


def _replaced(c, name: str, kind: str) -> str:
    """The excerpt with its file ``name`` replaced by a FIFO (a read would block for ever), a
    folder, a link to /dev/zero (a read would never end) or a broken link."""
    folder = Path(c.mrclam())
    target = folder / name
    target.unlink()
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "folder":
        target.mkdir()
    else:
        target.symlink_to("/dev/zero" if kind == "device" else folder / "gone")
    return str(folder)


for _name, _kind, _expect in [
    ("Barcodes.dat", "fifo", "Barcodes.dat: is a FIFO"),
    ("Barcodes.dat", "device", "Barcodes.dat: is a device"),
    ("Robot3_Odometry.dat", "folder", "Robot3_Odometry.dat: is a directory"),
    ("Robot3_Measurement.dat", "broken", "Robot3_Measurement.dat: is a broken link"),
]:
    add(DATA, f"{_name} as a {_kind}",
        lambda c, n=_name, k=_kind: realdata(_replaced(c, n, k)), _expect)  # fmt: skip


add(DATA, "--data a FIFO", lambda c: realdata(_fifo(c, "logs")), "--data")
add(DATA, "--data a file", lambda c: realdata(c.write("file.dat", "1 2 3\n")), "expected a folder")
add(DATA, "train --data a missing folder",
    lambda c: ["train", "--data", c.path("gone"), "--out", c.path("t")], "--data")  # fmt: skip


add(DATA, "odometry value 0_1", lambda c: realdata(c.mrclam(Robot3__Odometry=set_row(4, 1, "0_1"))),
    "data row 5")  # fmt: skip
add(
    DATA,
    "windows of a log whose measurements all precede its odometry",
    lambda c: windows(c.mrclam(Robot3__Measurement=lambda r: [
        [f"{float(x[0]) - 1e5:.3f}", *x[1:]] for x in r])),
    "robot 3",
)  # fmt: skip


# ============================================================================================
# The runner


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A tiny finished training (1 run, 3 episodes) that cases copy and damage."""
    root = tmp_path_factory.mktemp("hostile-training")
    config = root / "tiny.toml"
    config.write_text(TINY_TOML)
    out = root / "training"
    assert main(["train", "--config", str(config), *TRAIN_ARGS, "--out", str(out)]) == 0
    return out


def snapshot(folder: Path) -> dict[str, bytes]:
    files = {}
    for path in folder.rglob("*"):
        if path.is_file() and not path.is_symlink():
            files[str(path)] = path.read_bytes()
    return files


def run_main(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse
        return exc.code


@pytest.mark.parametrize("case", CASES, ids=[f"{c.category}: {c.name}" for c in CASES])
def test_a_hostile_input_is_one_line_and_harms_nothing(case, tmp_path, trained, capfd):
    argv = case.build(Ctx(tmp_path, trained))
    capfd.readouterr()
    before = snapshot(tmp_path)
    folders = {p for p in tmp_path.rglob("*") if p.is_dir()}
    device = os.stat("/dev/full").st_mode
    code = run_main(argv)
    _out, err = capfd.readouterr()
    lines = err.splitlines()
    assert code == 2, (argv, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("lmsel: error: "), err
    assert case.expect in lines[0], lines[0]
    # a value is quoted by its start (errors.shown), never whole: 100 KB lines were
    assert len(lines[0]) <= LINE_LIMIT, f"{len(lines[0])} characters: {lines[0][:300]}"
    assert "Traceback" not in err and "Warning" not in err
    after = snapshot(tmp_path)
    for path, data in before.items():
        assert after.get(path) == data, f"{path} changed or vanished"
    assert not [p for p in after if p.endswith(".tmp")], "temporary file left behind"
    new = sorted(set(after) - set(before))
    assert not new, f"a failed command left new files: {new[:3]}"
    made = sorted(str(p) for p in tmp_path.rglob("*") if p.is_dir() and p not in folders)
    assert not made, f"a failed command left new folders: {made[:3]}"
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode) and os.stat("/dev/full").st_mode == device


def test_a_divergence_crosses_a_process_boundary_unchanged():
    """A worker's exception is pickled back to the parent: the firmware's faults and the
    filter's divergence must come back as themselves, their one line said once."""
    import pickle

    from lmsel.exact.firmware import FilterDivergedFault, FirmwareFault
    from lmsel.slam.linalg import FilterDivergedError

    for error in (FirmwareFault.of(11, "step 1"), FirmwareFault.of(3, "step 2"),
                  FilterDivergedError("pose covariance is not positive definite")):  # fmt: skip
        back = pickle.loads(pickle.dumps(error))
        assert type(back) is type(error) and str(back) == str(error)
        assert str(back).count("diverged") <= 1
    assert isinstance(FirmwareFault.of(11, "step 1"), FilterDivergedFault)


@pytest.mark.parametrize("kind", ["a file", "a name of 300 bytes"])
def test_an_unusable_compile_cache_is_one_line(kind, tmp_path, monkeypatch, capfd):
    """LMSEL_CACHE (or HOME) naming a file, or a folder whose name no file system takes
    (its stat raised ENAMETOOLONG, a 46-line traceback): the first compile says so, in one
    line. The scenario (N = 13, M = 2) is built by no other test, so no module of this
    process hides the compile."""
    blocker = tmp_path / "cache-is-a-file"
    blocker.write_text("not a folder")
    cache = blocker if kind == "a file" else tmp_path / ("z" * 300)
    monkeypatch.setenv("LMSEL_CACHE", str(cache))
    code = run_main(["evaluate", "--engine", "c", "--policy", "m-first", "--episodes", "2",
                     "--landmarks", "13", "--capacity", "2"])  # fmt: skip
    err = capfd.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1 and "LMSEL_CACHE" in err, err
    assert blocker.read_text() == "not a folder"


def test_a_relative_compile_cache_is_made_absolute(tmp_path, monkeypatch, capfd):
    """cffi compiles from a folder of its own: LMSEL_CACHE=relcache (or an empty LMSEL_CACHE
    with a relative HOME) named another place there, and every compile failed in 3 lines."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("LMSEL_CACHE", "relcache")
    code = run_main(["evaluate", "--engine", "c", "--policy", "m-first", "--episodes", "2",
                     "--landmarks", "14", "--capacity", "2", "--out", "e.json"])  # fmt: skip
    assert code == 0 and capfd.readouterr().err == ""
    assert list((tmp_path / "relcache" / "ffi").glob("*/*.so"))
    # the build's object files are gone, and the folders of their absolute paths with them
    assert not list((tmp_path / "relcache").rglob("*.o"))
    assert all(p.is_file() for p in (tmp_path / "relcache" / "ffi").glob("*/*"))


def test_the_environments_compiler_flags_do_not_reach_the_firmware(tmp_path):
    """distutils adds CFLAGS and CPPFLAGS to every compile: -fbogus-flag printed 2 lines,
    CPPFLAGS=-D... 20 warnings on success, and -Dfloat=double a 12-line traceback (the
    struct no longer matched cffi's declarations); -ffast-math would have undone the
    bit-exactness flags, and the cache key did not see any of them."""
    import subprocess
    import sys

    argv = [sys.executable, "-m", "lmsel", "evaluate", "--engine", "c", "--policy", "m-first",
            "--episodes", "2", "--landmarks", "12", "--capacity", "3", "--json"]  # fmt: skip
    env = {**os.environ, "LMSEL_CACHE": str(tmp_path / "cache"), "OPENBLAS_NUM_THREADS": "1"}
    clean = subprocess.run(argv, env=env, capture_output=True, text=True, check=True)
    flags = {"CFLAGS": "-Dfloat=double -ffast-math -fbogus-flag", "CPPFLAGS": "-DX=1 -Wall"}
    hostile = {**env, "LMSEL_CACHE": str(tmp_path / "other"), **flags}
    done = subprocess.run(argv, env=hostile, capture_output=True, text=True)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    same = ("mean_error", "std", "mean_steps")  # bits of the episodes' errors, as JSON prints them
    ours, theirs = json.loads(done.stdout), json.loads(clean.stdout)
    assert {k: ours[k] for k in same} == {k: theirs[k] for k in same}


@pytest.mark.parametrize("cc", ["gcc -Dfloat=double", "gcc -m32", ""])
def test_a_compiler_choice_that_carries_flags_is_one_line(tmp_path, monkeypatch, capsys, cc):
    """CC='gcc -Dfloat=double' was a traceback (cffi's declarations no longer matched the C),
    -m32 eight lines of compiler output, and an empty CC a line naming no variable."""
    monkeypatch.setenv("LMSEL_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("CC", cc)
    code = main(["evaluate", "--engine", "c", "--policy", "m-first", "--episodes", "1",
                 "--landmarks", "13", "--capacity", "3"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1 and "CC=" in err, err
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").rglob("*.so"))


def test_a_quoted_tilde_in_the_compile_cache_is_home(tmp_path, monkeypatch):
    """LMSEL_CACHE='~/c' (quoted, so no shell expanded it) made a folder named ~ in the
    working folder."""
    from lmsel.io import cache_dir

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("LMSEL_CACHE", "~/c")
    assert cache_dir() == tmp_path / "home" / "c"


def test_a_damaged_compile_cache_is_built_again(tmp_path):
    """A cached library cut short, or its folder left without it: the next command builds it
    again (it gave a 44-line ImportError traceback on every later run). Subprocesses: a
    module loaded once stays loaded in its process."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "LMSEL_CACHE": str(tmp_path / "cache"), "OPENBLAS_NUM_THREADS": "1"}
    argv = [sys.executable, "-m", "lmsel", "evaluate", "--engine", "c", "--policy", "m-first",
            "--episodes", "2", "--landmarks", "15", "--capacity", "2"]  # fmt: skip

    def run(name: str) -> None:
        done = subprocess.run([*argv, "--out", str(tmp_path / name)], env=env,
                              capture_output=True, text=True)  # fmt: skip
        assert done.returncode == 0 and done.stderr == "", done.stderr

    run("first.json")
    (library,) = (tmp_path / "cache" / "ffi").glob("*/*.so")
    library.write_bytes(library.read_bytes()[:100])
    run("cut.json")
    # cut after its headers, it loaded, and the process died of SIGBUS, without a word
    library.write_bytes(library.read_bytes()[:1000])
    run("cut-after-headers.json")
    library.write_bytes(library.read_bytes()[:20000])
    run("cut-later.json")
    library.unlink()
    run("missing.json")
    assert library.stat().st_size > 20000
    assert (tmp_path / "first.json").read_text().count("mean_error") >= 1


def test_cache_files_that_block_or_never_end_are_damage_built_again(tmp_path):
    """A FIFO in place of a cached library's digest, or of the library, hung every later
    command; a link to /dev/zero read without end (a MemoryError traceback under a limit).
    The same for a compiled template of the Jinja cache. Each is built again."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "LMSEL_CACHE": str(tmp_path / "cache"), "OPENBLAS_NUM_THREADS": "1"}
    argv = [sys.executable, "-m", "lmsel", "evaluate", "--engine", "c", "--policy", "m-first",
            "--episodes", "2", "--landmarks", "15", "--capacity", "2", "--json"]  # fmt: skip

    def run() -> str:
        done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and done.stderr == "", done.stderr
        return json.loads(done.stdout)["mean_error"]

    first = run()
    (library,) = (tmp_path / "cache" / "ffi").glob("*/*.so")
    digest = library.with_name(library.name + ".sha256")
    for damaged, how in [(digest, "fifo"), (library, "fifo"), (digest, "zero"), (library, "zero")]:
        damaged.unlink()
        os.mkfifo(damaged) if how == "fifo" else damaged.symlink_to("/dev/zero")
        assert run() == first, (damaged.name, how)
        assert library.is_file() and not library.is_symlink() and digest.is_file()
    template = next((tmp_path / "cache").glob("jinja-*/*.code"))
    template.unlink()
    os.mkfifo(template)
    assert run() == first


def test_the_c_engine_builds_with_standard_error_closed(tmp_path):
    """A command started with 2>&- (a daemon, a cron job) has no sys.stderr: collecting the
    compiler's output flushed it, and the build failed ("'NoneType' object has no attribute
    'flush'"), where it had worked before. With no fd 2, nothing is collected."""
    import os
    import shlex
    import subprocess
    import sys

    env = {**os.environ, "LMSEL_CACHE": str(tmp_path / "cache"), "OPENBLAS_NUM_THREADS": "1"}
    argv = [sys.executable, "-m", "lmsel", "evaluate", "--engine", "c", "--policy", "m-first",
            "--episodes", "2", "--landmarks", "15", "--capacity", "2", "--json"]  # fmt: skip
    closed = ["bash", "-c", "exec 2>&-; exec " + shlex.join(argv)]
    done = subprocess.run(closed, env=env, stdout=subprocess.PIPE, text=True, timeout=120)
    assert done.returncode == 0 and "mean_error" in json.loads(done.stdout), done.stdout


@pytest.mark.parametrize(
    ("variable", "value", "said"),
    [("CC", "/bin/true", "wrote no library"), ("LDSHARED", "gcc -shared -Wl,--bogus", "--bogus")],
)
def test_a_compiler_that_builds_nothing_or_a_linker_that_fails_is_one_line(
    tmp_path, variable, value, said
):
    """CC=/bin/true "succeeded" and left no library (a FileNotFoundError traceback); a
    linker refusing LDSHARED's flag printed its own lines before lmsel's. The compiler's
    output is now collected, and the one line names its cause."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "LMSEL_CACHE": str(tmp_path / "cache"), "OPENBLAS_NUM_THREADS": "1",
           variable: value}  # fmt: skip
    done = subprocess.run(
        [sys.executable, "-m", "lmsel", "evaluate", "--engine", "c", "--policy", "m-first",
         "--episodes", "2", "--landmarks", "15", "--capacity", "2"],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1, done.stderr
    assert done.stderr.startswith("lmsel: error: cannot compile") and said in done.stderr


@pytest.mark.parametrize(
    ("label", "argv", "env", "stdout_path", "expected"),
    [
        ("config > /dev/full", ["config"], {}, "/dev/full", "standard output"),
        ("config >&- (stdout closed)", ["config"], {}, "CLOSED", "standard output"),
        (
            "evaluate --out >&-: refused before the work",
            ["evaluate", "--policy", "m-first", "--episodes", "2", "--out", "OUT"],
            {},
            "CLOSED",
            "standard output",
        ),
        (
            "simulate --json > /dev/full",
            ["simulate", "--landmarks", "8", "--capacity", "2", "--json"],
            {},
            "/dev/full",
            "standard output",
        ),
        (
            "simulate --landmarks 0, HOME a file",
            ["simulate", "--landmarks", "0"],
            {"HOME": "FILE"},
            None,
            "filter.capacity",
        ),
        (
            "LOKY_MAX_CPU_COUNT not a whole number, --jobs 2",
            ["evaluate", "--policy", "m-first", "--episodes", "2", "--jobs", "2"],
            {"LOKY_MAX_CPU_COUNT": "1.5"},
            None,
            "LOKY_MAX_CPU_COUNT",
        ),
        (  # loky's ModuleNotFoundError traceback at the first parallel call
            "LOKY_PICKLER a module that is not there, --jobs 2",
            ["evaluate", "--policy", "m-first", "--episodes", "2", "--jobs", "2"],
            {"LOKY_PICKLER": "nonexistent"},
            None,
            "LOKY_PICKLER",
        ),
        (  # joblib's ValueError traceback (cannot find context for 'bogus')
            "JOBLIB_START_METHOD bogus, --jobs 2",
            ["evaluate", "--policy", "m-first", "--episodes", "2", "--jobs", "2"],
            {"JOBLIB_START_METHOD": "bogus"},
            None,
            "JOBLIB_START_METHOD",
        ),
    ],
)
def test_the_process_environment_adds_no_line(tmp_path, label, argv, env, stdout_path,
                                               expected):  # fmt: skip
    """What only a real process shows: stdout on a full device (a traceback from print, and a
    second one from the interpreter's flush at exit) or closed (a traceback; evaluate wrote
    its --out first), HOME a file (matplotlib's two warnings
    beside a user error: simulate imported it without --plot), LOKY_MAX_CPU_COUNT=1.5 (loky's
    traceback from int() at the first parallel call)."""
    import os
    import subprocess
    import sys

    blocker = tmp_path / "home-is-a-file"
    blocker.write_text("x")
    environment = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    environment |= {k: str(blocker) if v == "FILE" else v for k, v in env.items()}
    environment.pop("MPLCONFIGDIR", None)
    argv = [str(tmp_path / "out.json") if word == "OUT" else word for word in argv]
    closed = stdout_path == "CLOSED"
    with open(os.devnull if closed else stdout_path or os.devnull, "w") as stdout:
        done = subprocess.run([sys.executable, "-m", "lmsel", *argv], env=environment,
                              stdout=stdout, stderr=subprocess.PIPE, text=True,
                              preexec_fn=(lambda: os.close(1)) if closed else None)  # fmt: skip
    assert not (tmp_path / "out.json").exists()
    lines = done.stderr.splitlines()
    assert done.returncode == 2 and len(lines) == 1, (label, done.stderr)
    assert lines[0].startswith("lmsel: error: ") and expected in lines[0], lines[0]


def test_the_worker_environment_check_takes_what_loky_takes():
    """LOKY_PICKLER=json (a module without a Pickler) was loky's AttributeError traceback, and
    the dotted cloudpickle.cloudpickle, which loky imports, was refused; joblib strips
    JOBLIB_START_METHOD."""
    from lmsel.cli.common import check_worker_environment

    for fine in ({"LOKY_PICKLER": "cloudpickle.cloudpickle"}, {"LOKY_PICKLER": "pickle"},
                 {"JOBLIB_START_METHOD": " spawn"}, {"JOBLIB_START_METHOD": "loky"}):  # fmt: skip
        check_worker_environment(fine)
    for bad, name in (({"LOKY_PICKLER": "json"}, "LOKY_PICKLER"),
                      ({"JOBLIB_START_METHOD": "bogus"}, "JOBLIB_START_METHOD")):  # fmt: skip
        with pytest.raises(UserError, match=name):
            check_worker_environment(bad)


def test_output_lines_survive_a_strict_encoding_and_a_bad_backend(tmp_path):
    """A plot path of non-UTF-8 bytes under a strict UTF-8 stdout (a real en_US.UTF-8 locale)
    failed after the plot was written, on the line that names it; MPLBACKEND=bogus made the
    matplotlib import raise. The name is now written escaped, and lmsel draws with Agg."""
    import os
    import subprocess
    import sys

    plot = os.fsencode(tmp_path) + b"/p\xff.png"
    environment = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONIOENCODING": "utf-8",
                   "MPLBACKEND": "bogus"}  # fmt: skip
    done = subprocess.run([sys.executable, "-m", "lmsel", "simulate", "--landmarks", "6",
                           "--capacity", "2", "--plot", plot], env=environment,
                          capture_output=True)  # fmt: skip
    assert done.returncode == 0 and done.stderr == b"", done.stderr
    assert b"p\\udcff.png" in done.stdout and os.path.exists(plot)


@pytest.mark.parametrize("config_dir", ["a file", "/dev/null"])
def test_a_matplotlib_folder_that_is_no_folder_adds_no_warning(tmp_path, config_dir):
    """MPLCONFIGDIR a file (or /dev/null): matplotlib printed two warnings on a success."""
    import os
    import subprocess
    import sys

    blocker = tmp_path / "f"
    blocker.write_text("x")
    folder = str(blocker) if config_dir == "a file" else config_dir
    environment = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "MPLCONFIGDIR": folder}
    plot = tmp_path / "p.png"
    done = subprocess.run([sys.executable, "-m", "lmsel", "simulate", "--landmarks", "6",
                           "--capacity", "2", "--plot", str(plot)], env=environment,
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0 and done.stderr == "", done.stderr
    assert plot.stat().st_size > 0 and blocker.read_text() == "x"


def test_the_suite_is_large_enough():
    """At least 250 cases, over every category; the README's table is these counts."""
    counts = Counter(c.category for c in CASES)
    print("\n" + "\n".join(f"{category}: {n}" for category, n in counts.items()))
    assert len(CASES) >= 250
    assert len({(c.category, c.name) for c in CASES}) == len(CASES)  # ids are unique
    assert set(counts) == {CLI, OUT, TOML, KNN, MLP, TRAIN, DATA}


# ============================================================================================
# Cache pieces of lmsel reproduce: a damaged piece is not an error but is never taken for
# finished; the next run computes it again (and replaces whatever is in its place).
PIECE_DAMAGE = {
    "file replaced by a directory": lambda f: (_delete(f / "a.json"), (f / "a.json").mkdir()),
    "file truncated": lambda f: (f / "a.json").write_bytes(b"{"),
    "file deleted": lambda f: (f / "a.json").unlink(),
    "extra file": lambda f: (f / "b.json").write_text("{}"),
    "piece.json garbage": lambda f: (f / "piece.json").write_text("{"),
    "piece.json a list": lambda f: (f / "piece.json").write_text("[]"),
    "piece.json files a list": lambda f: (f / "piece.json").write_text('{"files": []}'),
    "piece.json is a directory": lambda f: (_delete(f / "piece.json"), (f / "piece.json").mkdir()),
    "piece folder is a file": lambda f: (shutil.rmtree(f), f.write_text("x")),
    "piece.json without seconds": lambda f: _edit_json_drop(f / "piece.json", "seconds"),
    "piece.json seconds text": lambda f: _edit_json(f / "piece.json", seconds="x"),
    # two of them made the report's time table print inf
    "piece.json seconds 1e308": lambda f: _edit_json(f / "piece.json", seconds=1e308),
    "piece.json seconds negative": lambda f: _edit_json(f / "piece.json", seconds=-5.0),
    # a FIFO hung the check for good; a link to /dev/zero would have read without end
    "piece.json a FIFO": lambda f: (_delete(f / "piece.json"), os.mkfifo(f / "piece.json")),
    "piece.json a link to /dev/zero": lambda f: (
        _delete(f / "piece.json"),
        (f / "piece.json").symlink_to("/dev/zero"),
    ),
    "file a link to /dev/zero": lambda f: (
        _delete(f / "a.json"),
        (f / "a.json").symlink_to("/dev/zero"),
    ),
    "file a link to a whole copy": lambda f: (
        (f.parent / "copy.json").write_bytes((f / "a.json").read_bytes()),
        _delete(f / "a.json"),
        (f / "a.json").symlink_to(f.parent / "copy.json"),
    ),
}


def _edit_json_drop(path: Path, key: str) -> None:
    record = json.loads(path.read_text())
    record.pop(key)
    path.write_text(json.dumps(record))


RUNS_DAMAGE = {  # runs.jsonl lines that are no invocation: a traceback, after results.json
    "not UTF-8": b"\xff\xfe garbage\n",
    "a number": b"3\n",
    "phases a list": b'{"finished": "x", "command": "c", "backend": "b", "wall_seconds": 1, '
    b'"phases": []}\n',
    "worker seconds text": b'{"finished": "x", "command": "c", "backend": "b", '
    b'"wall_seconds": 1, "phases": {"training": {"computed": 1, "worker_seconds": "x"}}}\n',
}


@pytest.mark.parametrize("damage", RUNS_DAMAGE, ids=list(RUNS_DAMAGE))
def test_a_damaged_runs_history_line_is_dropped(damage, tmp_path):
    """runs.jsonl is a record, not an input: a line that is no invocation is dropped when
    the next invocation that computes is appended, and the report reads only whole ones."""
    from lmsel.reproduce.run import _record_invocation

    path = tmp_path / "runs.jsonl"
    timing = {"backend": "loky", "wall_seconds": 2.0,
              "phases": {"training": {"computed": 1, "cached": 0, "worker_seconds": 1.5,
                                     "wall_span_seconds": 1.0}}}  # fmt: skip
    _record_invocation(path, timing, "lmsel reproduce")
    path.write_bytes(path.read_bytes() + RUNS_DAMAGE[damage])
    history = _record_invocation(path, timing, "lmsel reproduce --quick")
    assert [h["command"] for h in history] == ["lmsel reproduce", "lmsel reproduce --quick"]
    assert len(path.read_text().splitlines()) == 2


@pytest.mark.parametrize("damage", PIECE_DAMAGE, ids=list(PIECE_DAMAGE))
def test_a_damaged_cache_piece_is_computed_again(damage, tmp_path):
    from lmsel.reproduce.store import Store

    store = Store(tmp_path)
    store.write("eval", "k1", {"a.json": b'{"x": 1}'}, {"seconds": 1.0})
    assert store.has("eval", "k1")
    PIECE_DAMAGE[damage](store.folder("eval", "k1"))
    assert not store.has("eval", "k1")
    store.write("eval", "k1", {"a.json": b'{"x": 1}'}, {"seconds": 1.0})
    assert store.has("eval", "k1") and store.read("eval", "k1") == {"a.json": b'{"x": 1}'}


def test_a_guard_of_one_episode_is_refused(tmp_path, capsys):
    """compress --guard-episodes 1 printed a 95% CI of zero width ([0.928, 0.928]) and a
    verdict from one episode; a reproduction's sizes.guard_episodes = 1 would do the same."""
    from lmsel.cli import main
    from lmsel.errors import ConfigError
    from lmsel.reproduce.plan import Sizes

    (tmp_path / "runs").mkdir()  # refused before its runs are read
    code = main(["compress", str(tmp_path / "runs"), "--out", str(tmp_path / "c"),
                 "--guard-episodes", "1", "--quiet"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--guard-episodes" in err, err
    with pytest.raises(ConfigError, match=r"sizes\.guard_episodes: must be an integer >= 2"):
        Sizes(guard_episodes=1)
