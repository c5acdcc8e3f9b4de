"""Leave-one-robot-out pooling (lmsel.evaluation.realdata.pool_folds, issue 16 item 3)."""

from types import SimpleNamespace

import numpy as np
import pytest

from lmsel.evaluation.realdata import Fold, PolicyOnRealData, gap_closed, pool_folds
from lmsel.evaluation.stats import block_summary, block_test, time_blocks, windows_per_block
from lmsel.tasks.replay import Windows

LABELS = ["none", "all", "m-first", "learned"]


def _fold(robot: int, rng, count: int) -> Fold:
    windows = [SimpleNamespace(robot=robot, index=i, start=100.0 * i) for i in range(count)]
    results = [
        PolicyOnRealData(label, rng.random(count) + shift, np.full(count, 2), np.zeros(count))
        for label, shift in zip(LABELS, (2.0, 0.0, 0.5, 0.4), strict=True)
    ]
    return Fold(robot, Windows(300.0, 100.0, windows, {robot: 0}), results)


def test_pooled_folds_are_each_robot_s_held_out_windows_tested_in_its_blocks():
    rng = np.random.default_rng(5)
    folds = [_fold(robot, rng, count) for robot, count in ((1, 6), (2, 11), (3, 5))]
    pooled = pool_folds(folds, LABELS, "learned", "none", "all")
    robots = [1] * 6 + [2] * 11 + [3] * 5
    indices = [*range(6), *range(11), *range(5)]
    blocks = time_blocks(robots, indices, windows_per_block(300.0, 100.0))
    errors = {
        label: np.concatenate([f.results[i].errors for f in folds])
        for i, label in enumerate(LABELS)
    }
    assert pooled["windows"] == 22 and pooled["blocks"] == 4  # robot 2's 11 windows: 2 blocks
    for row, label in zip(pooled["results"], LABELS, strict=True):
        assert row["policy"] == label
        assert row["mean"] == block_summary(errors[label], blocks).mean
        assert row["per_robot"]["2"] == float(np.mean(folds[1].results[LABELS.index(label)].errors))
    learned = pooled["results"][3]
    none, every = errors["none"].mean(), errors["all"].mean()
    assert learned["gap_closed"] == pytest.approx(
        (none - errors["learned"].mean()) / (none - every)
    )
    assert [t["second"] for t in pooled["tests"]] == ["none", "all", "m-first"]
    expected = block_test(errors["learned"], errors["m-first"], blocks)
    assert pooled["tests"][2]["p_value"] == expected.p_value


def test_the_gap_closed_is_zero_at_odometry_one_at_every_landmark():
    assert gap_closed(2.0, 0.5, 2.0) == 0.0 and gap_closed(2.0, 0.5, 0.5) == 1.0
    assert gap_closed(2.0, 0.5, 0.8) == pytest.approx(0.8)
    assert np.isnan(gap_closed(1.0, 1.0, 1.0))


def test_a_fold_without_a_result_per_label_is_refused():
    rng = np.random.default_rng(0)
    fold = _fold(1, rng, 4)
    with pytest.raises(ValueError, match="one result per label"):
        pool_folds([fold], LABELS[:3], "m-first", "none", "all")


def test_realdata_defaults_to_the_policy_trained_on_all_five_robots_logs(capsys):
    import json
    from pathlib import Path

    from lmsel.cli import main
    from lmsel.cli.common import shipped
    from lmsel.cli.realdata import REFERENCE_POLICY

    data = Path(__file__).parent.parent / "lmsel" / "data"
    assert Path(shipped(REFERENCE_POLICY)) == data / "mrclam_log_policy"
    record = json.loads((data / "mrclam_log_policy" / "training.json").read_text())
    assert record["format"] == "lmsel-log-training" and record["robots"] == [1, 2, 3, 4, 5]
    assert (data / "mrclam_policy.json").is_file()  # the simulation-trained one stays
    excerpt = Path(__file__).parent / "data" / "mrclam-excerpt"
    argv = ["realdata", "--data", str(excerpt), "--capacity", "3", "--horizon", "10",
            "--policy", f"m-first,{shipped(REFERENCE_POLICY)}", "--json"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)["horizons"][0]
    assert report["labels"] == ["m-first", "mrclam_log_policy"]
    assert all(np.isfinite(r["mean"]) for r in report["results"])


def test_refit_noise_fits_the_filter_on_the_folds_training_robots_only(tmp_path, monkeypatch):
    """scripts/realdata_loro.py --refit-noise: a fold's filter is the grid point with the
    lowest error with every landmark on its training robots' windows, written as a config
    the fold's training and tests load; a second call reads it back instead of fitting."""
    import sys
    from pathlib import Path

    from lmsel.config import load

    root = Path(__file__).parent.parent
    monkeypatch.syspath_prepend(str(root / "scripts"))
    import realdata_loro

    grid = [(1.0, 1.0, 0.0), (4.0, 1.0, 0.0)]
    monkeypatch.setattr(realdata_loro, "GRID", grid)
    monkeypatch.setattr(realdata_loro, "REFIT_HORIZONS", [10.0])
    excerpt = str(Path(__file__).parent / "data" / "mrclam-excerpt")
    path, fitted = realdata_loro._filter_for(excerpt, [3], tmp_path / "fold")
    assert fitted["train_robots"] == [3] and len(fitted["rows"]) == 2
    best = min(fitted["rows"], key=lambda r: r["all_mean_error"])["point"]
    assert fitted["chosen"] == best
    config = load(path)
    for name, value in best.items():
        section, field = name.split(".")
        assert getattr(getattr(config, section), field) == value
    monkeypatch.setattr(realdata_loro, "fit", None)  # a second call must not fit again
    assert realdata_loro._filter_for(excerpt, [3], tmp_path / "fold") == (path, fitted)
    del sys.modules["realdata_loro"]
