import json

import numpy as np
import pytest

from lmsel.cli import main
from lmsel.config import Config
from lmsel.evaluation.evaluate import compare, evaluate
from lmsel.learning.training import TrainingSpec, train
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors.calibration import information_gain_threshold
from lmsel.selectors.information_gain import InformationGainSelector
from lmsel.tasks import make_task, run_episode


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    config = Config().with_overrides(
        **{"learning.episodes": 15, "learning.calibration_episodes": 4}
    )
    out = tmp_path_factory.mktemp("trained")
    train(TrainingSpec(config, "single-goal", 2, 3, out), jobs=1, quiet=True)
    return out


def test_a_training_directory_is_evaluated_run_by_run(trained, capsys):
    assert (
        main(["evaluate", "--policy", f"{trained},equidistant", "--episodes", "4", "--json"]) == 0
    )
    payload = json.loads(capsys.readouterr().out)
    learned, heuristic = payload["results"]
    assert learned["kind"] == "learned" and learned["runs"] == 3
    assert learned["ci95_across"] == "runs" and len(learned["per_run"]) == 3
    means = [r["mean_error"] for r in learned["per_run"]]
    assert learned["mean_error"] == pytest.approx(np.mean(means))
    assert heuristic["kind"] == "heuristic" and heuristic["episodes"] == 4
    (test,) = payload["tests"]
    assert test["test"] == "one-sample t-test" and "paired_over_episodes" in test


def test_one_run_is_a_policy_too(trained, capsys):
    assert main(["evaluate", "--policy", str(trained / "run-01"), "--episodes", "3", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["runs"] == 1 and record["per_run"][0]["run"] == "run-01"


def test_learned_vs_learned_is_a_two_sample_test(trained):
    config = Config()
    a = evaluate(config, "single-goal", str(trained), 3, seed=0)
    b = evaluate(config, "single-goal", str(trained), 3, seed=0)
    (row,) = compare([a, b])
    assert row["test"] == "Welch two-sample t-test"
    assert np.array_equal(a.run_means, b.run_means)  # deterministic


def test_greedy_policies_use_evaluation_seeds_only(trained):
    """Training used (TRAINING, run, i); evaluation uses (EVALUATION, 0, i): no overlap."""
    training = {
        tuple(episode_seed(2, Purpose.TRAINING, i, run=r).generate_state(2))
        for r in range(3)
        for i in range(15)
    }
    testing = {tuple(episode_seed(2, Purpose.EVALUATION, i).generate_state(2)) for i in range(100)}
    assert not training & testing


def test_information_gain_threshold_gives_about_m_landmarks():
    config = Config()
    threshold = information_gain_threshold(config, "single-goal", seed=4, episodes=6, iterations=8)
    roomy = config.with_overrides(**{"filter.capacity": 50})
    selector = InformationGainSelector(threshold, config.robot.max_speed, config.robot.dt)
    task = make_task(roomy)
    used = [
        run_episode(roomy, task, selector, episode_seed(4, Purpose.CALIBRATION, i)).n_integrated
        for i in range(6)
    ]
    assert abs(np.mean(used) - config.filter.capacity) <= 2.0
    higher = InformationGainSelector(threshold * 1.5, config.robot.max_speed, config.robot.dt)
    fewer = [
        run_episode(roomy, task, higher, episode_seed(4, Purpose.CALIBRATION, i)).n_integrated
        for i in range(6)
    ]
    assert np.mean(fewer) < np.mean(used)
