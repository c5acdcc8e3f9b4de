"""The replay task on segments cut from the real log excerpt."""

from pathlib import Path

import numpy as np
import pytest

from lmsel.config import load
from lmsel.selectors.registry import build_selector
from lmsel.tasks.replay import mean_controls, run_replay, segments
from lmsel.world.mrclam import load_robot

ROOT = Path(__file__).parent.parent
EXCERPT = ROOT / "tests" / "data" / "mrclam-excerpt"


@pytest.fixture(scope="module")
def config():
    return load(ROOT / "configs" / "mrclam.toml").with_overrides(**{"filter.capacity": 3})


@pytest.fixture(scope="module")
def log():
    return load_robot(EXCERPT, 3)


def test_period_controls_are_time_averages_of_the_held_odometry(log):
    edges = log.odometry[0, 0] + 0.5 * np.arange(20)
    means = mean_controls(log.odometry, edges)
    fine = edges[:-1, None] + 0.5 * (np.arange(10_000) + 0.5) / 10_000  # midpoints, 0.05 ms
    held = np.searchsorted(log.odometry[:, 0], fine, side="right") - 1
    brute = log.odometry[held, 1:3].mean(axis=1)
    assert np.allclose(means, brute, rtol=0, atol=2e-4)


def test_segments_cover_the_log_with_ordered_unique_frames(log, config):
    cut = segments(log, config, length=10.0, selection_fraction=1 / 3)
    start = max(log.odometry[0, 0], log.groundtruth[0, 0], log.times[0])
    stop = min(log.odometry[-1, 0], log.groundtruth[-1, 0])
    assert len(cut) == int((stop - start) // 10.0) >= 2
    for segment in cut:
        assert segment.periods == 20 and segment.selection_periods == 7
        observed = 0
        for frames in segment.frames:
            for frame in frames:
                assert (np.diff(frame.ids) > 0).all()
                observed += len(frame.ids)
        assert observed > 0
        assert np.allclose(segment.true_xy[0], log.pose_at(segment.start + 0.5)[:2])
    starts = [s.start for s in cut]
    assert np.allclose(np.diff(starts), 10.0)


def test_replay_runs_every_heuristic_and_landmarks_are_used(log, config):
    cut = segments(log, config, length=10.0, selection_fraction=1 / 3)
    uniforms = np.random.default_rng(np.random.SeedSequence(1)).random((15, 3))
    results = {}
    for name in ("none", "m-first", "equidistant", "random"):
        selector = build_selector(name, config, "single-goal", 0)
        results[name] = [run_replay(config, s, selector, uniforms) for s in cut]
    assert all(r.integrated == 0 and r.decisions > 0 for r in results["none"])
    assert all(r.integrated == config.filter.capacity for r in results["m-first"])
    for rows in results.values():
        assert all(np.isfinite(r.error) and r.error < 1.0 for r in rows)
    # the estimate differs from odometry alone once landmarks are fused
    assert any(
        not np.allclose(a.est_xy, b.est_xy)
        for a, b in zip(results["none"], results["m-first"], strict=True)
    )


def test_realdata_command_on_the_excerpt(tmp_path, capsys):
    import json

    from lmsel.cli import main

    out = tmp_path / "real.json"
    argv = ["realdata", "--data", str(EXCERPT), "--capacity", "3", "--policy",
            "none,m-first,equidistant", "--segment-seconds", "10", "--out", str(out),
            "--plot", str(tmp_path / "plots")]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    report = json.loads(out.read_text())
    assert report["segments"] >= 2 and report["capacity"] == 3
    assert {r["policy"] for r in report["results"]} == {"none", "m-first", "equidistant"}
    assert "paired t-tests" in printed
    assert list((tmp_path / "plots").glob("*.png"))
    assert main(["realdata", "--data", str(tmp_path / "missing"), "--capacity", "3"]) == 2
    assert "--data" in (err := capsys.readouterr().err) and "no such folder" in err


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_the_firmware_replays_real_segments_bit_for_bit(scalar, capsys):
    """lmsel verify --data: the C and the exact engine on every call of the real segments,
    the gate included (the firmware check's config, in which it fires on the excerpt; the
    shipped fit's noise gates nothing there), with the shipped policy; no fault."""
    from lmsel.cli import main

    argv = ["verify", "--data", str(EXCERPT), "--capacity", "3", "--scalar", scalar,
            "--segment-seconds", "10",
            "--config", str(ROOT / "configs" / "mrclam-firmware-check.toml")]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "bit-identical on real data: 2 replayed segments" in printed
    assert " 0 observations gated" not in printed  # the real data exercises the gate


def test_replay_offers_track_length_landmarks_at_their_kth_consecutive_period(log, config):
    from lmsel.selectors.front_end import TrackLengthSelector

    cut = segments(log, config, length=10.0, selection_fraction=0.6)
    uniforms = np.zeros((15, 3))
    offered = []

    class Spy(TrackLengthSelector):
        def decide(self, context):
            offered.append((context.step, context.landmark_id))
            return super().decide(context)

    checked = 0
    for segment in cut:
        offered.clear()
        run_replay(config, segment, Spy(3), uniforms)
        seen = [{int(i) for frame in frames for i in frame.ids} for frames in segment.frames]
        for period, landmark in offered:
            assert all(landmark in seen[p] for p in (period - 2, period - 1, period))
            checked += 1
        one = run_replay(config, segment, TrackLengthSelector(1), uniforms)
        first = run_replay(config, segment, build_selector("m-first", config, "", 0), uniforms)
        assert one.error == first.error and (one.est_xy == first.est_xy).all()
    assert checked > 0
