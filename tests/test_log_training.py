"""lmsel train --data: the k-NN policy learned on windows of a log (issue 16, item 3)."""

import json
from pathlib import Path

import numpy as np

from lmsel.cli import main
from lmsel.learning.log_training import window_returns
from lmsel.tasks.replay import ReplayResult
from lmsel.tasks.tasks import Task

ROOT = Path(__file__).parent.parent
EXCERPT = ROOT / "tests" / "data" / "mrclam-excerpt"
TRAIN = ["train", "--data", str(EXCERPT), "--robots", "3", "--horizon", "10", "--stride", "2.5",
         "--capacity", "3", "--episodes", "12", "--runs", "1", "--quiet"]  # fmt: skip


def test_a_decision_s_return_is_eq_7_from_its_period_on():
    rng = np.random.default_rng(0)
    true_xy, est_xy = rng.random((20, 2)), rng.random((20, 2))
    result = ReplayResult(3, 0, 0.0, 0, 0, 0, est_xy, true_xy)
    steps = np.array([0, 3, 3, 19])
    round_trip = Task("round-trip", ((1.0, 0.0),), selection_legs=1, start=(0.0, 0.0))
    assert np.array_equal(
        window_returns(result, steps), round_trip.decision_returns(steps, true_xy, est_xy)
    )


def test_training_on_a_log_is_reproducible_and_its_policy_replays(tmp_path, capsys):
    first, second = tmp_path / "a", tmp_path / "b"
    assert main([*TRAIN, "--out", str(first)]) == 0
    assert main([*TRAIN, "--out", str(second)]) == 0
    a, b = np.load(first / "run-00" / "policy.npz"), np.load(second / "run-00" / "policy.npz")
    assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
    assert a["points"].shape[0] > 0  # decisions were learned from
    record = json.loads((first / "training.json").read_text())
    assert record["robots"] == [3] and record["horizon_seconds"] == 10.0
    out = tmp_path / "real.json"
    argv = ["realdata", "--data", str(EXCERPT), "--capacity", "3", "--horizon", "10",
            "--stride", "5", "--policy", f"m-first,{first / 'run-00' / 'policy.json'}",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    report = json.loads(out.read_text())["horizons"][0]
    assert [r["policy"] for r in report["results"]] == ["m-first", "run-00"]
    assert all(np.isfinite(r["mean"]) for r in report["results"])


def test_training_on_a_log_holds_blas_to_one_thread(tmp_path, monkeypatch):
    # the filter's small matrices only pay for OpenBLAS's threads (see one_blas_thread)
    from threadpoolctl import threadpool_info

    import lmsel.learning.log_training as log_training

    seen = []
    replay = log_training.run_replay

    def recording(*args, **kwargs):
        seen.append({pool["num_threads"] for pool in threadpool_info()})
        return replay(*args, **kwargs)

    monkeypatch.setattr(log_training, "run_replay", recording)
    assert main([*TRAIN, "--episodes", "2", "--out", str(tmp_path / "t")]) == 0
    assert seen and all(threads <= {1} for threads in seen)


def test_one_blas_thread_holds_the_filter_s_lapack_too():
    # a fresh process: scipy's OpenBLAS is loaded lazily, after the context is entered
    import subprocess
    import sys

    code = (
        "from threadpoolctl import threadpool_info\n"
        "from lmsel.tasks.replay import one_blas_thread\n"
        "with one_blas_thread():\n"
        "    from lmsel.slam.linalg import solve_lower\n"
        "    import numpy as np\n"
        "    solve_lower(np.eye(3), np.ones((3, 4)))\n"
        "    print(sorted({pool['num_threads'] for pool in threadpool_info()}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[1]"


def test_a_log_trained_policy_compresses_on_its_training_windows_reproducibly(tmp_path, capsys):
    from lmsel.compression.mlp_policy import load_compressed
    from lmsel.config import from_mapping
    from lmsel.learning.log_training import training_windows

    trained = tmp_path / "t"
    assert main([*TRAIN, "--out", str(trained)]) == 0
    record = json.loads((trained / "training.json").read_text())
    config = from_mapping(record["config"])
    assert len(training_windows(trained, config)) == record["windows"]
    outs = [tmp_path / "c1", tmp_path / "c2"]
    for out in outs:
        assert main(["compress", str(trained), "--out", str(out)]) == 0
    assert "training windows of the log" in capsys.readouterr().out
    first, second = (json.loads((o / "run-00.json").read_text()) for o in outs)
    assert first["parameters"] == second["parameters"]
    training = first["training"]
    assert training["decisions"] > 0 and training["windows"] == record["windows"]
    assert training["search"] == "not run on logs"
    network = load_compressed(outs[0] / "run-00.json")
    assert network.features.names == ("d_est", "m", "phi", "d_l")
