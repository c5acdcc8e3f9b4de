import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from terminal import stderr_on_a_terminal

from lmsel.config import Config, to_toml
from lmsel.errors import UserError
from lmsel.features import FeatureSpec
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.qfunction import KnnQ
from lmsel.learning.training import TrainingSpec, train
from lmsel.seeding import Purpose, episode_seed
from lmsel.slam import UkfSlam
from lmsel.tasks import DecisionContext, EpisodeInfo, make_task


def small_config(**extra) -> Config:
    overrides = {
        "learning.episodes": 24,
        "learning.checkpoint_every": 4,
        "learning.calibration_episodes": 4,
    }
    overrides.update(extra)
    return Config().with_overrides(**overrides)


def arrays_of(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as data:
        return {name: np.array(data[name]) for name in data.files}


def assert_same_policy(a: Path, b: Path) -> None:
    first, second = arrays_of(a / "policy.npz"), arrays_of(b / "policy.npz")
    assert first.keys() == second.keys()
    for name in first:
        assert first[name].tobytes() == second[name].tobytes(), name
    assert (a / "training_errors.npy").read_bytes() == (b / "training_errors.npy").read_bytes()


class FixedQ:
    def __init__(self, values):
        self.values = values

    def query_one(self, state):
        return self.values


def decide(values, chi_1, chi_2, epsilon, capacity=10, n_visible=40.0):
    config = Config()
    policy = KnnPolicy(
        "p",
        FixedQ(values),
        FeatureSpec.for_scenario(2, config, make_task(config)),
        n_visible,
        epsilon=epsilon,
    )
    policy.reset(EpisodeInfo(capacity=capacity, n_landmarks=50, selection_length=44.0, task="x"))
    context = DecisionContext(
        step=0,
        landmark_id=0,
        range=5.0,
        bearing=0.0,
        estimator=UkfSlam.from_config(config),
        subgoal=(52.0, 15.0),
        leg=0,
        travelled=0.0,
        uniforms=np.array([0.5, chi_1, chi_2]),
    )
    return policy.decide(context)


def test_soft_policy_is_equation_14():
    # Q differ, greedy draw: argmax
    assert decide((-2.0, -1.0), chi_1=0.3, chi_2=0.99, epsilon=0.1) is True
    assert decide((-1.0, -2.0), chi_1=0.3, chi_2=0.01, epsilon=0.1) is False
    # exploring draw (chi_1 >= 1 - epsilon): the M / N_visible coin (10/40 = 0.25)
    assert decide((-1.0, -2.0), chi_1=0.95, chi_2=0.2, epsilon=0.1) is True
    assert decide((-2.0, -1.0), chi_1=0.95, chi_2=0.3, epsilon=0.1) is False
    # tied Q-values (an unexplored state): the coin, even for the greedy policy
    assert decide((-1.0, -1.0), chi_1=0.0, chi_2=0.2, epsilon=0.0) is True
    assert decide((-1.0, -1.0), chi_1=0.0, chi_2=0.3, epsilon=0.0) is False
    # greedy evaluation never explores
    assert decide((-1.0, -2.0), chi_1=0.999, chi_2=0.0, epsilon=0.0) is False


def test_episode_seeds_are_the_spawn_hierarchy():
    seed, runs, episodes = 12345, 3, 5
    root = np.random.SeedSequence(seed).spawn(4)
    for purpose in (Purpose.TRAINING, Purpose.EVALUATION):
        for run, run_seq in enumerate(root[purpose].spawn(runs)):
            for i, expected in enumerate(run_seq.spawn(episodes)):
                ours = episode_seed(seed, purpose, i, run=run)
                assert np.array_equal(ours.generate_state(4), expected.generate_state(4))


def test_training_is_identical_whatever_the_number_of_workers(tmp_path):
    config = small_config(**{"learning.episodes": 12})
    one = train(TrainingSpec(config, "single-goal", 5, 2, tmp_path / "one"), jobs=1, quiet=True)
    two = train(TrainingSpec(config, "single-goal", 5, 2, tmp_path / "two"), jobs=2, quiet=True)
    for a, b in zip(one, two, strict=True):
        assert_same_policy(a.parent, b.parent)
    # and the runs differ from each other
    assert (
        arrays_of(one[0].parent / "policy.npz")["returns"].tobytes()
        != arrays_of(one[1].parent / "policy.npz")["returns"].tobytes()
    )


def test_training_refuses_to_overwrite_and_resumes_finished_runs(tmp_path):
    spec = TrainingSpec(small_config(**{"learning.episodes": 6}), "single-goal", 1, 1, tmp_path)
    (path,) = train(spec, quiet=True)
    before = path.read_bytes()
    with pytest.raises(UserError, match="already holds a training"):
        train(spec, quiet=True)
    other = TrainingSpec(
        small_config(**{"learning.episodes": 6, "robot.drift": 0.02}), "single-goal", 1, 1, tmp_path
    )
    with pytest.raises(
        UserError, match=r"holds another training \(robot\.drift: 0\.\d+ there, 0\.02 here\)"
    ):
        train(other, resume=True, quiet=True)
    train(spec, resume=True, quiet=True)  # nothing left to do
    assert path.read_bytes() == before


def train_command(tmp_path, config, out, *extra):
    """The CLI command that trains one run of ``config`` into ``out``."""
    toml = tmp_path / "c.toml"
    toml.write_text(to_toml(config))
    return [
        sys.executable,
        "-m",
        "lmsel",
        "train",
        "--config",
        str(toml),
        "--runs",
        "1",
        "--out",
        str(out),
        *extra,
    ]


def _train_command(tmp_path, *extra):
    return train_command(
        tmp_path, small_config(**{"learning.episodes": 8}), tmp_path / "out", *extra
    )


# The c engine trains ~20x faster: it needs more episodes to be caught mid-run (it is killed
# after 15; with 1000 this test took 17 s alone, with 3000 65 s of the default run).
@pytest.mark.parametrize("engine, episodes", [("numpy", 60), ("c", 1000)])
def test_a_run_killed_with_sigkill_resumes_bit_identically(tmp_path, engine, episodes):
    config = small_config(**{"learning.episodes": episodes, "learning.checkpoint_every": 5})
    options = ("--seed", "7", "--quiet", "--engine", engine)
    reference = tmp_path / "reference"
    done = subprocess.run(
        train_command(tmp_path, config, reference, *options), capture_output=True, timeout=600
    )
    assert done.returncode == 0, done.stderr

    killed = tmp_path / "killed"
    command = train_command(tmp_path, config, killed, *options)
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    checkpoint = killed / "run-00" / "checkpoint.npz"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if checkpoint.exists() and len(arrays_of(checkpoint)["errors"]) >= 15:
            break
        time.sleep(0.005)
    assert process.poll() is None, "training finished before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert process.returncode == -signal.SIGKILL
    assert not (killed / "run-00" / "policy.json").exists()
    done = len(arrays_of(checkpoint)["errors"])
    assert 15 <= done < episodes

    resumed = subprocess.run([*command, "--resume"], capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert not checkpoint.exists()
    assert_same_policy(reference / "run-00", killed / "run-00")
    again = subprocess.run([*command, "--resume"], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr  # a finished run is kept as it is
    assert_same_policy(reference / "run-00", killed / "run-00")


def test_checkpoint_of_another_training_is_refused(tmp_path):
    config = small_config(**{"learning.episodes": 10, "learning.checkpoint_every": 3})
    spec = TrainingSpec(config, "single-goal", 3, 1, tmp_path)
    train(spec, quiet=True)
    # fake an interrupted run of a different seed by reusing its directory
    (tmp_path / "run-00" / "policy.json").unlink()
    from lmsel.learning.training import _save_checkpoint

    meta = {
        "identity": {"task": "single-goal", "seed": 99, "config": config.to_dict()},
        "run": 0,
        "n_visible": 30.0,
        "r_prior": -1.0,
    }
    _save_checkpoint(tmp_path / "run-00" / "checkpoint.npz", {"": KnnQ(4)}, [1.0], meta)
    with pytest.raises(UserError, match="checkpoint of a different training"):
        train(spec, resume=True, quiet=True)


def test_progress_is_quiet_when_stderr_is_not_a_terminal(tmp_path):
    result = subprocess.run(_train_command(tmp_path), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0
    assert result.stderr == ""
    assert "trained 1 runs" in result.stdout


def test_progress_bar_shows_rate_and_running_error_on_a_terminal(tmp_path):
    status, text = stderr_on_a_terminal(_train_command(tmp_path))
    assert status == 0
    assert "ep/s" in text and "mean_error=" in text


def test_a_training_started_from_a_policy_begins_with_its_points(tmp_path):
    from lmsel.learning.training import starting_policy

    config = small_config(**{"learning.episodes": 6})
    first = TrainingSpec(config, "single-goal", 3, 1, tmp_path / "first")
    train(first, quiet=True)
    start = tmp_path / "first" / "run-00"
    begun = TrainingSpec(config, "single-goal", 4, 1, tmp_path / "second",
                         start=starting_policy(start, config))  # fmt: skip
    train(begun, quiet=True)
    before, after = arrays_of(start / "policy.npz"), arrays_of(tmp_path / "second" / "run-00" /
                                                               "policy.npz")  # fmt: skip
    n = before["points"].shape[0]
    assert n > 0 and after["points"].shape[0] > n  # it learned on from there
    for name in ("points", "actions", "returns"):
        assert np.array_equal(after[name][:n], before[name]), name
    manifest = json.loads((tmp_path / "second" / "run-00" / "policy.json").read_text())
    assert manifest["start_from"] == begun.start
    # the same seed without the start is another training, and resuming it says so
    other = TrainingSpec(config, "single-goal", 4, 1, tmp_path / "second")
    with pytest.raises(
        UserError, match=r"another training \(start_from: \{.* there, absent here\)"
    ):
        train(other, resume=True, quiet=True)
    # the same start spelt otherwise (the manifest, a link, a relative path) is the same
    # training to --resume: it was compared as typed
    link = tmp_path / "link"
    link.symlink_to(start)
    for spelling in (start / "policy.json", link, Path(os.path.relpath(start))):
        again = TrainingSpec(config, "single-goal", 4, 1, tmp_path / "second",
                             start=starting_policy(spelling, config))  # fmt: skip
        assert again.start == begun.start
        train(again, resume=True, quiet=True)


@pytest.mark.parametrize(
    "start, problem",
    [
        ("lmsel/data/reference_policy.json", "not an lmsel k-NN policy"),
        ("trained-2d", "learned over the features d_est, m, this training over d_est, m, phi, d_l"),
    ],
)
def test_a_starting_policy_that_does_not_fit_is_one_line(tmp_path, capsys, start, problem):
    from lmsel.cli import main

    config = small_config(**{"learning.episodes": 4})
    toml = tmp_path / "c.toml"
    toml.write_text(to_toml(config))
    argv = ["train", "--config", str(toml), "--runs", "1", "--quiet"]
    if start == "trained-2d":
        assert main([*argv, "--features", "2", "--out", str(tmp_path / "2d")]) == 0
        start = str(tmp_path / "2d" / "run-00" / "policy.json")
    else:
        start = str(Path(__file__).parent.parent / start)
    capsys.readouterr()
    code = main([*argv, "--features", "4", "--start-from", start, "--out", str(tmp_path / "t")])
    err = capsys.readouterr().err
    assert code == 2 and not (tmp_path / "t").exists()
    assert len(err.strip().splitlines()) == 1 and err.startswith("lmsel: error: --start-from: ")
    assert problem in err
