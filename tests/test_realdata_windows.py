"""lmsel realdata --horizon/--stride: overlapping windows, block tests, and TUM trajectories
that evo scores as lmsel does."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from lmsel.config import load
from lmsel.evaluation.realdata import evaluate_horizon, evaluate_segments
from lmsel.tasks.replay import cut_windows, observes_in_selection, segments
from lmsel.world.mrclam import load_robot

ROOT = Path(__file__).parent.parent
EXCERPT = ROOT / "tests" / "data" / "mrclam-excerpt"
POLICIES = ["none", "m-first", "equidistant"]


@pytest.fixture(scope="module")
def config():
    return load(ROOT / "configs" / "mrclam.toml").with_overrides(**{"filter.capacity": 3})


@pytest.fixture(scope="module")
def log():
    return load_robot(EXCERPT, 3)


def test_windows_start_every_stride_and_share_the_periods_they_overlap(log, config):
    cut = segments(log, config, 10.0, 1 / 3, stride=2.5, flag="--horizon")
    assert len(cut) >= 4
    assert np.allclose(np.diff([s.start for s in cut]), 2.5)
    assert [s.index for s in cut] == list(range(len(cut)))
    first, second = cut[0], cut[1]
    assert first.periods == second.periods == 20
    # the 5 periods second starts after first are the same periods, the same controls
    assert np.array_equal(first.controls[5:], second.controls[:15])
    assert np.allclose(first.true_xy[5:], second.true_xy[:15])


def test_windows_with_the_stride_of_their_length_are_the_consecutive_segments(log, config):
    old = segments(log, config, 10.0, 1 / 3)
    new = segments(log, config, 10.0, 1 / 3, stride=10.0, flag="--horizon")
    assert [s.start for s in old] == [s.start for s in new]
    for a, b in zip(old, new, strict=True):
        assert np.array_equal(a.controls, b.controls) and np.array_equal(a.true_xy, b.true_xy)


def test_a_window_observing_nothing_while_selecting_is_left_out_and_counted(log, config):
    cut = segments(log, config, 6.0, 1 / 3, stride=3.0, flag="--horizon")
    silent = cut[2]  # drop every observation of window 2's selection part
    start, stop = silent.start, silent.start + silent.selection_periods * silent.dt
    keep = (log.times < start) | (log.times >= stop)
    quiet = dataclasses.replace(
        log,
        times=log.times[keep],
        landmark_ids=log.landmark_ids[keep],
        ranges=log.ranges[keep],
        bearings=log.bearings[keep],
    )
    windows = cut_windows([quiet], config, 6.0, 3.0, 1 / 3)
    assert 2 not in [s.index for s in windows.windows]
    assert windows.skipped[3] >= 1
    assert all(observes_in_selection(s) for s in windows.windows)
    assert len(windows.windows) + windows.skipped[3] == len(cut)


def test_windows_of_the_segment_length_score_as_the_segments(log, config):
    """The same windows give the same errors in both protocols: only the tests differ."""
    old, (cut, _) = evaluate_segments(config, [log], POLICIES, seed=4, length=10.0)
    new, (windows, _) = evaluate_horizon(config, [log], POLICIES, 10.0, 10.0, seed=4)
    assert [s.start for s in windows.windows] == [s.start for s in cut]
    for a, b in zip(old["results"], new["results"], strict=True):
        assert a["policy"] == b["policy"] and a["mean"] == b["mean"]
    assert all(t["test"] == "paired t-test" for t in old["tests"])
    assert all(t["test"].startswith("block t-test") for t in new["tests"])


def test_evo_ape_without_alignment_is_lmsel_error_on_the_written_trajectories(tmp_path, capsys):
    from evo.core import metrics, sync
    from evo.tools import file_interface

    from lmsel.cli import main

    out, trajectories, plots = tmp_path / "r.json", tmp_path / "tum", tmp_path / "plots"
    argv = ["realdata", "--data", str(EXCERPT), "--capacity", "3", "--policy", ",".join(POLICIES),
            "--horizon", "8,12", "--stride", "4", "--out", str(out), "--trajectories",
            str(trajectories), "--plot", str(plots)]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "block t-tests" in printed and "time blocks" in printed
    assert (plots / "error-vs-horizon-M3.png").stat().st_size > 0
    report = json.loads(out.read_text())
    assert [h["horizon_seconds"] for h in report["horizons"]] == [8.0, 12.0]
    index = json.loads((trajectories / "index.json").read_text())["windows"]
    assert len(index) == sum(h["windows"] for h in report["horizons"])
    compared = 0
    for entry in index:
        folder = trajectories / entry["folder"]
        truth = file_interface.read_tum_trajectory_file(str(folder / entry["truth"]))
        for label, name in entry["estimates"].items():
            estimate = file_interface.read_tum_trajectory_file(str(folder / name))
            reference, estimate = sync.associate_trajectories(truth, estimate)
            assert reference.num_poses == truth.num_poses  # every pose paired
            ape = metrics.APE(metrics.PoseRelation.translation_part)
            ape.process_data((reference, estimate))
            mean = ape.get_statistic(metrics.StatisticsType.mean)
            assert mean == pytest.approx(entry["error"][label], rel=1e-12, abs=0)
            compared += 1
    assert compared == len(index) * len(POLICIES)
    for horizon in report["horizons"]:  # and the table's means are those windows' errors
        rows = [e for e in index if e["horizon_seconds"] == horizon["horizon_seconds"]]
        for result in horizon["results"]:
            errors = [e["error"][result["policy"]] for e in rows]
            assert result["mean"] == pytest.approx(np.mean(errors), rel=1e-12)


def test_a_second_run_into_the_trajectories_folder_leaves_only_its_own_windows(tmp_path, capsys):
    """Another horizon and another policy set into the same folder: the first run's files
    that the second did not write are gone (its index lists them), a user's file stays."""
    from lmsel.cli import main

    trajectories = tmp_path / "tum"
    base = ["realdata", "--data", str(EXCERPT), "--capacity", "3", "--stride", "4",
            "--out", str(tmp_path / "r.json"), "--trajectories", str(trajectories)]  # fmt: skip
    assert main([*base, "--horizon", "8", "--policy", ",".join(POLICIES)]) == 0
    first = {p.relative_to(trajectories) for p in trajectories.rglob("*.tum")}
    (trajectories / "notes.txt").write_text("mine")
    (tmp_path / "r.json").unlink()
    assert main([*base, "--horizon", "12", "--policy", POLICIES[0]]) == 0
    capsys.readouterr()
    index = json.loads((trajectories / "index.json").read_text())["windows"]
    written = {Path(e["folder"]) / n for e in index for n in [e["truth"], *e["estimates"].values()]}
    now = {p.relative_to(trajectories) for p in trajectories.rglob("*.tum")}
    assert now == written and not (now & first)  # 8 s windows all gone, 12 s ones all there
    assert not (trajectories / "h8s").exists()
    assert (trajectories / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("failing", [".png", ".tum", "r.json"])
def test_a_rerun_that_fails_writing_leaves_every_earlier_output_as_it_was(
    tmp_path, capsys, monkeypatch, failing
):
    """A full disk in a rerun (a hunt's tmpfs) wrote some new trajectories and index.json,
    then failed on the plot: outputs of two runs side by side. --trajectories, --plot and
    --out are now written together; a failure at any file leaves all of them as they were."""
    from lmsel import io
    from lmsel.cli import main
    from lmsel.errors import UserError

    def argv(capacity):
        outputs = ["--out", str(tmp_path / "r.json"), "--trajectories", str(tmp_path / "tum"),
                   "--plot", str(tmp_path / "plots")]  # fmt: skip
        return ["realdata", "--data", str(EXCERPT), "--capacity", str(capacity), "--policy",
                ",".join(POLICIES), "--segment-seconds", "10", *outputs]  # fmt: skip

    assert main(argv(3)) == 0
    capsys.readouterr()
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    staged = io._staged

    def full_disk(path, write):
        if str(path).endswith(failing):
            raise UserError(f"{path}: cannot write it (No space left on device)")
        return staged(path, write)

    monkeypatch.setattr(io, "_staged", full_disk)
    assert main(argv(2)) == 2
    assert capsys.readouterr().err.count("\n") == 1
    after = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before


def test_a_tum_line_is_time_position_and_the_heading_as_a_quaternion_about_z():
    from lmsel.evaluation.trajectories import tum_text

    text = tum_text([1.0, 2.0], np.array([[0.0, 1.0], [2.0, 3.0]]), [0.0, np.pi / 2])
    lines = [line.split() for line in text.splitlines()[1:]]
    assert [float(v) for v in lines[0]] == [1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    assert float(lines[1][6]) == pytest.approx(np.sqrt(0.5))
    assert float(lines[1][7]) == pytest.approx(np.sqrt(0.5))
