"""The strong baselines of issue 15: spread, track-length and anticipatory information gain,
their rules on hand-built situations, their tuning (calibration episodes only), determinism
and their parameters' one-line errors."""

import math
import typing

import numpy as np
import pytest
from test_features import context as feature_context

import lmsel.selectors.tuning as tuning
import lmsel.tasks.episode as episode_module
from lmsel.cli import main
from lmsel.errors import ConfigError, UserError
from lmsel.evaluation.evaluate import evaluate_selector
from lmsel.features import GAIN_BOUNDS, GAIN_HORIZON, FeatureSpec
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors import MFirstSelector, build_selector
from lmsel.selectors.anticipatory import (
    ANTICIPATORY_PARAMETERS,
    AnticipatorySelector,
    anticipated_gain,
)
from lmsel.selectors.front_end import SpreadSelector, TrackLengthSelector
from lmsel.slam import UkfSlam
from lmsel.tasks import make_task, run_episode
from lmsel.tasks.episode import SightingStreaks
from lmsel.world import EpisodeWorld


def context(estimator, rng, bearing, subgoal=(52.0, 15.0), command=(1.0, 0.0)):
    return feature_context(estimator, rng, bearing, subgoal, command)


# -- spread ------------------------------------------------------------------------------------


def test_spread_accepts_only_beyond_delta_from_every_integrated_landmark(config):
    f = UkfSlam.from_config(config)  # at (8, 15), heading 0
    rule = SpreadSelector(delta=3.0)
    assert rule.decide(context(f, 5.0, 0.0))  # nothing integrated: nothing is near
    f.add_landmark(1, 5.0, 0.0)  # at about (13, 15)
    assert not rule.decide(context(f, 7.0, 0.0))  # about 2 m beyond it
    assert rule.decide(context(f, 9.0, 0.0))  # about 4 m beyond it
    assert rule.decide(context(f, 5.0, math.pi / 2))  # at (8, 20): ~7 m away
    assert SpreadSelector(delta=0.0).decide(context(f, 5.0, 0.0))  # delta 0 is M-first


# -- track-length ------------------------------------------------------------------------------


def test_streaks_count_consecutive_steps_and_restart_after_a_gap():
    streaks = SightingStreaks(4, 3)
    seen = [
        (0, [0, 1]),
        (0, [0]),  # a second frame of the same step counts once
        (1, [0, 1]),
        (2, [0, 2]),  # 0 reaches 3; 1 has a gap
        (3, [1, 2]),
        (4, [1, 2]),  # 2 reaches 3
        (5, [1, 2]),  # 1 reaches 3 again after its gap; 2 stays ready
    ]
    ready = [streaks.ready(np.array(ids), step).tolist() for step, ids in seen]
    assert ready == [
        [False, False],
        [False],
        [False, False],
        [True, False],
        [False, False],
        [False, True],
        [True, True],
    ]


class LoggingWorld(EpisodeWorld):
    """The world, noting each step's observations."""

    log: typing.ClassVar[dict] = {}

    def sense(self, step):
        obs = super().sense(step)
        LoggingWorld.log[step] = dict(zip(obs.ids.tolist(), obs.ranges.tolist(), strict=True))
        return obs


def test_track_length_offers_at_the_kth_consecutive_sighting_with_that_observation(
    config, monkeypatch
):
    monkeypatch.setattr(episode_module, "EpisodeWorld", LoggingWorld)
    config = config.with_overrides(**{"filter.capacity": 5})
    task = make_task(config)
    offered = []

    class Spy(TrackLengthSelector):
        def decide(self, c):
            offered.append((c.step, c.landmark_id, c.range))
            return super().decide(c)

    for i in range(3):
        LoggingWorld.log, offered[:] = {}, []
        result = run_episode(config, task, Spy(3), episode_seed(2, Purpose.EVALUATION, i))
        assert len(offered) == result.n_integrated == 5
        for step, landmark, rng in offered:
            log = LoggingWorld.log
            assert all(landmark in log[s] for s in (step - 2, step - 1, step))
            assert rng == log[step][landmark]  # initialised from the k-th observation
            # not offered earlier: no earlier run of three consecutive sightings
            runs = [s for s in range(2, step) if all(landmark in log[t] for t in (s - 2, s - 1, s))]
            assert not runs


def test_track_length_one_is_m_first_bit_for_bit(config):
    task = make_task(config)
    for i in range(3):
        seed = episode_seed(5, Purpose.EVALUATION, i)
        a = run_episode(config, task, TrackLengthSelector(1), seed)
        b = run_episode(config, task, MFirstSelector(), seed)
        assert a.error == b.error and (a.decision_ids == b.decision_ids).all()


# -- anticipatory ------------------------------------------------------------------------------


def test_a_landmark_ahead_on_the_path_gains_more_than_one_behind(config):
    f = UkfSlam.from_config(config)  # at (8, 15), heading 0 towards (52, 15)
    f.predict(1.0, 0.0, config.robot.dt)  # some pose uncertainty to remove
    f.add_landmark(1, 6.0, 1.0)
    # 16 steps at 1 m/s: 8 m on; the one behind leaves the 12 m reach after 2 m
    ahead = anticipated_gain(config, context(f, 10.0, 0.3), horizon=16)
    behind = anticipated_gain(config, context(f, 10.0, math.pi - 0.3), horizon=16)
    assert ahead > 2 * behind > 0


def test_the_anticipatory_score_is_a_feature_the_learned_policy_can_read(config):
    """g_ant (feature set 4g) is anticipated_gain at H = GAIN_HORIZON, read through the
    scenario the spec was built for; a spec read from a file has no scenario until it is
    bound to one, and says so in one line."""
    f = UkfSlam.from_config(config)
    f.predict(1.0, 0.0, config.robot.dt)
    f.add_landmark(1, 6.0, 1.0)
    spec = FeatureSpec.for_scenario("4g", config, make_task(config, "single-goal"))
    ahead, behind = context(f, 10.0, 0.3), context(f, 10.0, math.pi - 0.3)
    gains = [spec.raw(c)[spec.index("g_ant")] for c in (ahead, behind)]
    assert gains == [anticipated_gain(config, c, GAIN_HORIZON) for c in (ahead, behind)]
    assert gains[0] > gains[1] > 0.0
    assert spec(ahead)[-1] == min(gains[0] / GAIN_BOUNDS[1], 1.0)
    unbound = FeatureSpec.from_dict(spec.to_dict())
    assert unbound == spec and unbound.config is None
    with pytest.raises(ConfigError, match="g_ant needs the scenario"):
        unbound.raw(ahead)


def test_a_policy_with_the_anticipatory_score_trains_compresses_and_evaluates(tmp_path):
    """The whole path of a 4g policy on the numpy engine: its file's spec is bound to its
    training scenario when loaded (the compression reads g_ant there), and the network
    carries the five features."""
    from lmsel.compression.mlp_policy import load_compressed
    from lmsel.learning.policy_file import load_policy

    train, net = tmp_path / "train", tmp_path / "net"
    common = ["--task", "single-goal", "--landmarks", "20", "--capacity", "3"]
    assert main(["train", *common, "--features", "4g", "--episodes", "3", "--runs", "1",
                 "--out", str(train), "--quiet"]) == 0  # fmt: skip
    loaded = load_policy(train / "run-00")
    assert loaded.features.names[-1] == "g_ant" and loaded.features.config is not None
    assert main(["compress", str(train), "--out", str(net), "--rollouts", "2", "--engine",
                 "numpy", "--search-generations", "0", "--guard-episodes", "0"]) == 0  # fmt: skip
    assert load_compressed(net / "run-00.json").features.names == loaded.features.names
    assert main(["evaluate", *common, "--episodes", "2",
                 "--policy", f"{train},{net / 'run-00.json'}"]) == 0  # fmt: skip


def test_a_landmark_never_visible_again_gains_nothing(config):
    f = UkfSlam.from_config(config)
    f.predict(1.0, 0.0, config.robot.dt)
    f.add_landmark(1, 6.0, 1.0)
    reach = config.sensor.max_range - 0.05  # behind the robot, out of reach after one step
    gain = anticipated_gain(config, context(f, reach, math.pi), horizon=8)
    assert abs(gain) < 1e-9
    rule = AnticipatorySelector(config, horizon=8, threshold=0.01)
    assert not rule.decide(context(f, reach, math.pi))
    assert rule.decide(context(f, 8.0, 0.3))


# -- tuning ------------------------------------------------------------------------------------


@pytest.fixture
def small_tuning(monkeypatch):
    """Tuning on 3 calibration episodes, every episode it runs checked to be one."""
    monkeypatch.setattr(tuning, "TUNING_EPISODES", 3)
    monkeypatch.setattr(tuning, "_TUNED", {})
    purposes = []
    real = tuning.run_episode

    def spy(config, task, selector, seed):
        purposes.append(seed.spawn_key[0])
        return real(config, task, selector, seed)

    monkeypatch.setattr(tuning, "run_episode", spy)
    return purposes


@pytest.mark.parametrize("name", ["spread", "track-length"])
def test_tuning_runs_calibration_episodes_only_and_keeps_the_best(config, small_tuning, name):
    config = config.with_overrides(**{"filter.capacity": 5})
    selector = build_selector(name, config, "single-goal", 7)
    record = selector.tuning
    assert small_tuning and set(small_tuning) == {Purpose.CALIBRATION}
    assert len(small_tuning) == 3 * len(record.grid)
    assert record.chosen == record.grid[int(np.argmin(record.mean_errors))]
    assert record.to_dict()["purpose"] == "calibration"
    # the chosen point's table entry is its mean over the calibration episodes, recomputed
    task = make_task(config)
    again = build_selector(f"{name}:" + ":".join(f"{k}={v}" for k, v in record.chosen.items()),
                           config, "single-goal", 7)  # fmt: skip
    assert again.tuning.mean_errors == ()  # given: nothing run
    errors = [
        run_episode(config, task, again, episode_seed(7, Purpose.CALIBRATION, i)).error
        for i in range(3)
    ]
    assert min(record.mean_errors) == float(np.mean(errors))


def test_a_tuned_baseline_on_real_logs_reports_what_tuning_chose(tmp_path, capsys, small_tuning):
    import json
    from pathlib import Path

    from lmsel.selectors.tuning import Tuning

    excerpt = Path(__file__).parent / "data" / "mrclam-excerpt"
    out = tmp_path / "real.json"
    argv = ["realdata", "--data", str(excerpt), "--capacity", "3", "--horizon", "10",
            "--stride", "5", "--policy", "m-first,spread", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    rows = json.loads(out.read_text())["horizons"][0]["results"]
    assert "tuning" not in rows[0]  # m-first has nothing to tune
    record = Tuning.from_dict(rows[1]["tuning"])
    assert set(small_tuning) == {Purpose.CALIBRATION} and record.episodes == 3
    assert record.chosen == record.grid[int(np.argmin(record.mean_errors))]
    assert record.describe() in printed  # the same line the table prints


def test_anticipatory_tunes_horizon_and_threshold_on_calibration_episodes(config, small_tuning):
    config = config.with_overrides(**{"filter.capacity": 5})
    selector = build_selector("anticipatory:horizon=4", config, "single-goal", 1)
    assert set(small_tuning) == {Purpose.CALIBRATION}
    assert {p["horizon"] for p in selector.tuning.grid} == {4}
    assert len(selector.tuning.grid) == len(ANTICIPATORY_PARAMETERS["threshold"].grid)
    assert selector.horizon == 4 and selector.threshold == selector.tuning.chosen["threshold"]


def test_tuned_baselines_are_deterministic_whatever_the_jobs(config):
    config = config.with_overrides(**{"filter.capacity": 5})
    for spec in ("spread:delta=2", "track-length:k=3", "anticipatory:horizon=4:threshold=1"):
        selector = build_selector(spec, config, "single-goal", 0)
        one = evaluate_selector(config, "single-goal", spec, selector, 4, seed=3, jobs=1)
        two = evaluate_selector(config, "single-goal", spec, selector, 4, seed=3, jobs=2)
        assert one.errors.tobytes() == two.errors.tobytes()
        assert one.to_dict()["tuning"]["chosen"] == selector.tuning.chosen


# -- errors ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("spread:delta=-1", "delta must be a number in [0"),
        ("spread:delta=nan", "delta must be a number"),
        ("spread:k=3", "key one of delta"),
        ("spread:delta", "expected key=value"),
        ("spread:delta=1:delta=2", "delta given twice"),
        ("track-length:k=2.5", "k must be an integer"),
        ("track-length:k=0", "k must be an integer in [1"),
        ("anticipatory:horizon=0", "horizon must be an integer in [1"),
        ("anticipatory:threshold=inf", "threshold must be a number"),
        ("m-first:k=2", "m-first takes no parameters"),
    ],
)
def test_bad_parameters_are_one_line_errors(capsys, spec, expected):
    with pytest.raises(UserError):
        build_selector(spec, None, "single-goal", 0)  # refused before the config is read
    assert main(["evaluate", "--policy", spec, "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"lmsel: error: --policy {spec}: ")
    assert expected in err
