import warnings

import numpy as np
import pytest
from scipy import stats

from lmsel.config import Config
from lmsel.evaluation.evaluate import compare, evaluate_policy
from lmsel.evaluation.stats import one_sample_test, paired_test, summarize, two_sample_test


def test_results_do_not_depend_on_the_number_of_workers():
    config = Config()
    one = evaluate_policy(config, "single-goal", "random", 8, seed=3, jobs=1)
    two = evaluate_policy(config, "single-goal", "random", 8, seed=3, jobs=2)
    assert one.errors.tobytes() == two.errors.tobytes()
    assert np.array_equal(one.steps, two.steps)


def test_episode_i_is_the_same_in_a_longer_evaluation():
    config = Config()
    short = evaluate_policy(config, "single-goal", "m-first", 3, seed=9)
    longer = evaluate_policy(config, "single-goal", "m-first", 6, seed=9)
    assert short.errors.tobytes() == longer.errors[:3].tobytes()
    other_seed = evaluate_policy(config, "single-goal", "m-first", 3, seed=10)
    assert not np.array_equal(short.errors, other_seed.errors)


def test_summary_uses_the_t_interval():
    values = np.array([1.0, 2.0, 4.0, 4.5, 3.0])
    summary = summarize(values)
    low, high = stats.t.interval(0.95, 4, loc=values.mean(), scale=stats.sem(values))
    assert summary.mean == pytest.approx(values.mean())
    assert summary.std == pytest.approx(values.std(ddof=1))
    assert summary.ci95 == pytest.approx((low, high))


def test_tests_are_scipys():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=20), rng.normal(0.5, size=20)
    assert paired_test(a, b).p_value == pytest.approx(stats.ttest_rel(a, b).pvalue)
    assert one_sample_test(a, 0.3).p_value == pytest.approx(stats.ttest_1samp(a, 0.3).pvalue)
    assert two_sample_test(a, b).p_value == pytest.approx(
        stats.ttest_ind(a, b, equal_var=False).pvalue
    )


@pytest.mark.parametrize("test", ["paired", "one-sample", "welch"])
def test_samples_without_spread_give_a_defined_result_and_no_warning(test):
    """Constant samples (two policies that took the same decisions; runs that all gave one
    error) leave t undefined: t = 0, p = 1 for no difference, p = 0 for one; nearly constant
    ones make scipy warn of precision loss, which lmsel's output must not carry."""
    run = {
        "paired": lambda a, b: paired_test(a, b),
        "one-sample": lambda a, b: one_sample_test(a, float(b[0])),
        "welch": lambda a, b: two_sample_test(a, b),
    }[test]
    same = np.full(5, 0.3)
    assert (run(same, same).statistic, run(same, same).p_value) == (0.0, 1.0)
    assert run(same, same + 0.25).p_value == 0.0
    nearly = same + np.array([0.0, 0.0, 0.0, 0.0, 1e-16])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = run(nearly, same)
    assert 0.0 <= result.p_value <= 1.0


def test_evaluation_record_has_the_documented_keys():
    evaluation = evaluate_policy(Config(), "round-trip", "equidistant", 2, seed=1)
    record = evaluation.to_dict()
    for key in (
        "mean_error",
        "std",
        "ci95",
        "episodes",
        "failures",
        "task",
        "policy",
        "landmarks",
        "capacity",
        "seed",
        "version",
        "config",
    ):
        assert key in record
    assert record["task"] == "round-trip" and record["episodes"] == 2
    assert record["config"]["filter"]["capacity"] == 10
    pair = compare([evaluation, evaluate_policy(Config(), "round-trip", "none", 2, seed=1)])
    assert pair[0]["first"] == "equidistant" and pair[0]["second"] == "none"


def test_an_episode_plot_frames_the_whole_trajectory():
    """The frame holds the world and every path (a true path that drifted out of a 100 x 2 m
    world was cut off at its edge), with equal axes unless the frame is long and thin."""
    import matplotlib.pyplot as plt

    from lmsel.config import Config
    from lmsel.evaluation.plots import MAX_EQUAL_ASPECT, _frame

    world = {"world.width": 100.0, "world.height": 2.0, "world.start": (2.0, 1.0),
             "world.goal": (98.0, 1.0)}  # fmt: skip
    thin = Config().with_overrides(**world)
    drifted = np.column_stack([np.linspace(2, 90, 50), np.linspace(1, 33, 50)])
    straight = np.column_stack([np.linspace(2, 98, 50), np.full(50, 1.0)])
    for path, equal in ((drifted, True), (straight, False)):
        fig, ax = plt.subplots()
        _frame(ax, thin.world, path, np.array([[np.nan, np.nan]]))
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert x0 <= -1 and x1 >= 101 and y0 <= min(path[:, 1]) - 1 and y1 >= path[:, 1].max() + 1
        assert (ax.get_aspect() == 1.0) == equal, ax.get_aspect()
        assert equal == (max((x1 - x0) / (y1 - y0), (y1 - y0) / (x1 - x0)) <= MAX_EQUAL_ASPECT)
        plt.close(fig)


@pytest.mark.parametrize("engine", ["numpy", "c"])
def test_a_policys_calibration_runs_on_the_evaluations_engine(engine, tmp_path, monkeypatch):
    """N_visible (the random heuristic's acceptance rate; a k-NN policy's where its Q-values
    tie) comes from rollouts on the engine the evaluation runs, as a training's and the
    reproduction's do; `evaluate --engine c` had run 50 numpy rollouts for it (~1.5 s)."""
    from lmsel.evaluation import policies
    from lmsel.learning.training import TrainingSpec, train
    from lmsel.native.engine import runner_for
    from lmsel.selectors import calibration

    config = Config().with_overrides(**{"world.n_landmarks": 12, "filter.capacity": 3,
                                        "learning.episodes": 2})  # fmt: skip
    (run,) = train(TrainingSpec(config, "single-goal", 0, 1, tmp_path / "t"), quiet=True)
    seen = []
    rollouts = calibration._rollouts

    def spy(config, task_name, selector, seed, episodes, runner=None):
        seen.append(runner)
        return rollouts(config, task_name, selector, seed, episodes, runner)

    monkeypatch.setattr(calibration, "_rollouts", spy)
    for spec in ("random", str(run.parent)):
        group = policies.resolve(spec, config, "single-goal", 0, engine, "double")
        assert seen.pop() == runner_for(engine, "double") and not seen, spec
        n_visible = calibration.expected_visible(config, "single-goal", 0,
                                                 runner=runner_for(engine, "double"))  # fmt: skip
        selector = group.members[0][1]
        assert getattr(selector, "expected_visible", None) == n_visible, spec
        seen.clear()


def test_the_t_interval_and_tail_are_scipy_stats_bit_for_bit():
    """summarize and the block test take the t quantile and tail from scipy.special, so that
    a command that only summarises does not import scipy.stats (about a second); their
    values must be scipy.stats' own, to the bit."""
    from lmsel.evaluation.stats import t_interval, t_two_sided_p

    rng = np.random.default_rng(5)
    for _ in range(400):
        df = int(rng.integers(1, 5000))
        loc, scale = float(rng.normal(0, 10)), float(rng.lognormal(-2, 2))
        low, high = stats.t.interval(0.95, df, loc=loc, scale=np.float64(scale))
        assert t_interval(df, loc, scale) == (float(low), float(high))
        statistic = float(rng.normal(0, 4))
        assert t_two_sided_p(statistic, df) == float(2.0 * stats.t.sf(abs(statistic), df))


def test_a_summary_alone_does_not_import_scipy_stats():
    import subprocess
    import sys

    code = ("import sys; from lmsel.evaluation.stats import summarize; summarize([1.0, 2.0, 4.0]);"
            "print('scipy.stats' in sys.modules)")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"
