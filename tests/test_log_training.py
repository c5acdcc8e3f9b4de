"""lmsel train --data: the k-NN policy learned on windows of a log (issue 16, item 3)."""

import json
from pathlib import Path

import numpy as np
from test_learning import assert_same_policy

from lmsel.cli import main
from lmsel.seeding import Purpose, episode_seed
from lmsel.tasks.tasks import Task

ROOT = Path(__file__).parent.parent
EXCERPT = ROOT / "tests" / "data" / "mrclam-excerpt"
TRAIN = ["train", "--data", str(EXCERPT), "--robots", "3", "--horizon", "10", "--stride", "2.5",
         "--capacity", "3", "--episodes", "12", "--runs", "1", "--quiet"]  # fmt: skip


def test_a_decision_s_return_is_minus_the_mean_error_from_its_period_on():
    from lmsel.config import load
    from lmsel.learning.log_training import log_training, window_coins_of
    from lmsel.seeding import Stream, stream
    from lmsel.selectors.heuristics import RandomSelector
    from lmsel.tasks.replay import run_replay

    config = load(ROOT / "lmsel" / "data" / "mrclam.toml").with_overrides(**{"filter.capacity": 3})
    spec = log_training(config, EXCERPT, [3], 10.0, 2.5, 0, 1, ROOT / "unused")
    runner = spec.runner
    task = Task("round-trip", ((1.0, 0.0),), selection_legs=1, start=(0.0, 0.0))
    seed = episode_seed(4, Purpose.TRAINING, 2)
    result = runner(config, task, RandomSelector(2.0))(seed)
    # the same window and coins by hand: the episode's LANDMARKS and DECISIONS streams
    window = runner.windows[int(stream(seed, Stream.LANDMARKS).integers(len(runner.windows)))]
    replay = run_replay(config, window, RandomSelector(2.0), window_coins_of(seed, config))
    errors = np.hypot(*(replay.true_xy - replay.est_xy).T)
    assert result.returns.size == replay.decisions > 0
    expected = [-np.mean(errors[k:]) for k in replay.decision_steps]
    np.testing.assert_allclose(result.returns, expected, rtol=1e-12)
    assert result.error == replay.error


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


def test_runs_on_logs_in_parallel_equal_runs_one_after_another(tmp_path):
    argv = [*TRAIN, "--runs", "2", "--episodes", "8"]
    assert main([*argv, "--out", str(tmp_path / "one")]) == 0
    assert main([*argv, "--jobs", "2", "--out", str(tmp_path / "two")]) == 0
    for run in ("run-00", "run-01"):
        assert_same_policy(tmp_path / "one" / run, tmp_path / "two" / run)
    record = json.loads((tmp_path / "two" / "run-01" / "policy.json").read_text())
    assert record["robots"] == [3] and record["windows"] >= 1  # what it was trained on


def test_a_log_training_killed_with_sigkill_resumes_bit_identically(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    argv = [*TRAIN, "--episodes", "500", "--checkpoint-every", "5"]
    argv.remove("--quiet")
    reference = tmp_path / "reference"
    assert main([*argv, "--quiet", "--out", str(reference)]) == 0
    killed = tmp_path / "killed"
    command = [sys.executable, "-m", "lmsel", *argv, "--quiet", "--out", str(killed)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    checkpoint = killed / "run-00" / "checkpoint.npz"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if checkpoint.exists():
            try:
                with np.load(checkpoint) as data:
                    if len(data["errors"]) >= 15:
                        break
            except (OSError, ValueError, KeyError):
                pass  # caught while the file is replaced: look again
        time.sleep(0.005)
    assert process.poll() is None, "training finished before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert not (killed / "run-00" / "policy.json").exists()
    resumed = subprocess.run([*command, "--resume"], capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert not checkpoint.exists()
    assert_same_policy(reference / "run-00", killed / "run-00")
    # other windows are another training: refused in one line, nothing replaced
    other = [*command, "--resume"]
    other[other.index("--stride") + 1] = "5"
    refused = subprocess.run(other, capture_output=True, text=True, timeout=600)
    assert refused.returncode == 2
    (line,) = refused.stderr.strip().splitlines()
    assert line.startswith(f"lmsel: error: {killed}: holds another training (stride_seconds: ")
    assert line.endswith(
        " there, 5.0 here); resume it with its own settings, or choose another --out"
    )
    assert_same_policy(reference / "run-00", killed / "run-00")


def test_a_replacing_policy_learns_on_logs_and_its_replacement_features_follow_the_window(
    tmp_path, capsys
):
    from lmsel.config import load
    from lmsel.learning.log_training import log_training
    from lmsel.learning.policy_file import load_policy
    from lmsel.learning.replacing_policy import knn_selector
    from lmsel.tasks.replay import rescale_features

    out = tmp_path / "replacing"
    argv = [*TRAIN, "--capacity", "2", "--episodes", "20", "--replacement", "behind"]
    assert main([*argv, "--out", str(out)]) == 0
    loaded = load_policy(out / "run-00")
    assert loaded.replacement is not None and loaded.replacement.proposer == "behind"
    assert loaded.replacement.q.to_arrays()["points"].shape[0] > 0  # it decided evictions
    # both feature sets are bound to a window's selection distance, not the scenario's
    config = load(ROOT / "lmsel" / "data" / "mrclam.toml")
    window = log_training(config, EXCERPT, [3], 10.0, 2.5, 0, 1, tmp_path).runner.windows[1]
    selector = knn_selector("r", loaded.q, loaded.features, 2.0,
                            (loaded.replacement.q, loaded.replacement.features))  # fmt: skip
    rescale_features(selector, config, window)
    start, goal = np.array(window.initial_pose[:2]), np.array(window.subgoal)
    distance = float(np.hypot(*(goal - start)))
    assert selector.features.high[0] == selector.replace_features.high[0] == distance
    # its compression from logs is not built: one line, nothing written
    capsys.readouterr()
    assert main(["compress", str(out), "--out", str(tmp_path / "net")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "replaces landmarks" in err
    assert not (tmp_path / "net").exists()


def test_a_log_training_given_a_relative_data_path_compresses_from_any_directory(
    tmp_path, monkeypatch, capsys
):
    """training.json recorded --data as typed, so compress from another directory cut the
    windows from a folder that was not there ('mrx: not a folder') and left an empty --out."""
    import shutil

    shutil.copytree(EXCERPT, tmp_path / "mrx")
    monkeypatch.chdir(tmp_path)
    argv = [*TRAIN, "--episodes", "2", "--out", "logt"]
    argv[argv.index("--data") + 1] = "mrx"
    assert main(argv) == 0
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    out = tmp_path / "compressed"
    assert main(["compress", str(tmp_path / "logt"), "--out", str(out), "--quiet"]) == 0
    assert (out / "run-00.json").is_file()
    # a log that is gone: one line naming the record, and no empty --out left behind
    shutil.rmtree(tmp_path / "mrx")
    capsys.readouterr()
    gone = tmp_path / "gone"
    assert main(["compress", str(tmp_path / "logt"), "--out", str(gone), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "training.json: the log it records" in err
    assert not gone.exists()
