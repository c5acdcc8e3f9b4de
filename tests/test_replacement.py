"""The episode loop with replacement (issue 17) and its baselines: evict-oldest, evict-behind
and evict-quality, on hand-built situations, in whole episodes, tuned on calibration episodes
and behind --policy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_features import context as feature_context
from test_strong_baselines import small_tuning  # noqa: F401 (a fixture)

from lmsel.cli import main
from lmsel.engines import LANDMARK_REJECTED, LANDMARK_UNSEEN
from lmsel.evaluation.evaluate import evaluate_selector
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors import MFirstSelector, build_selector
from lmsel.selectors.replacement import (
    EvictBehindSelector,
    EvictOldestSelector,
    EvictQualitySelector,
    behind_of,
)
from lmsel.slam import UkfSlam
from lmsel.tasks import make_task, run_episode
from lmsel.tasks.episode import fuse_and_select
from lmsel.tasks.selection import EpisodeInfo, Evict


def context(estimator, rng, bearing, landmark=7, step=0):
    """A first sighting of ``landmark`` at ``step``, towards B = (52, 15)."""
    return dataclasses.replace(
        feature_context(estimator, rng, bearing), landmark_id=landmark, step=step
    )


INFO = EpisodeInfo(capacity=2, n_landmarks=10, selection_length=44.0, task="single-goal")


class Scripted:
    """A replacing selector that answers from a list and records what it saw."""

    name = "scripted"
    replaces = True

    def __init__(self, answers):
        self.answers, self.asked, self.seen = list(answers), [], []

    def observed(self, step, ids, estimator):
        self.seen.append((step, [int(i) for i in ids]))

    def decide(self, ctx):
        self.asked.append(ctx.landmark_id)
        return self.answers.pop(0)


def full_filter(config):
    f = UkfSlam.from_config(config, capacity=2)
    status = np.full(10, LANDMARK_UNSEEN, dtype=np.int64)
    for landmark, bearing in ((1, 0.5), (4, -0.5)):
        status[landmark] = f.add_landmark(landmark, 5.0, bearing)
    return f, status


def offer(f, status, selector, ids, step=3, allow=True):
    ids = np.array(ids)
    evictions = []
    decisions = fuse_and_select(
        f, status, ids, np.full(len(ids), 6.0), np.linspace(-1, 1, len(ids)), selector, allow,
        lambda landmark, rng, bearing: context(f, rng, bearing, landmark, step), None,
        step, evictions,
    )  # fmt: skip
    return decisions, evictions


def test_an_eviction_forgets_the_landmark_and_integrates_the_new_one(config):
    f, status = full_filter(config)
    selector = Scripted([Evict(1), False])
    decisions, evictions = offer(f, status, selector, [1, 4, 6, 7])
    assert selector.seen == [(3, [1, 4, 6, 7])]  # before fusion, every observation
    assert selector.asked == [6, 7] and decisions == [(6, True), (7, False)]
    assert evictions == [(6, 1)]
    assert f.slot_ids == [4, 6] and status[4] == 0 and status[6] == 1
    assert status[1] == LANDMARK_UNSEEN and status[7] == LANDMARK_REJECTED
    # the evicted landmark seen again is a new first sighting, offered again
    selector.answers = [Evict(4)]
    decisions, _ = offer(f, status, selector, [1, 6], step=4)
    assert decisions == [(1, True)] and f.slot_ids == [6, 1] and status[4] == LANDMARK_UNSEEN


def test_without_selection_a_full_filter_offers_nothing(config):
    f, status = full_filter(config)
    selector = Scripted([])
    decisions, _ = offer(f, status, selector, [1, 6], allow=False)
    assert decisions == [] and status[6] == LANDMARK_REJECTED and f.slot_ids == [1, 4]


def test_a_replacing_selector_must_evict_to_accept_when_full_and_only_then(config):
    f, status = full_filter(config)
    with pytest.raises(ValueError, match="without evicting"):
        offer(f, status, Scripted([True]), [6])
    f.remove_landmark(4)
    status[4] = LANDMARK_UNSEEN
    with pytest.raises(ValueError, match="with a free slot"):
        offer(f, status, Scripted([Evict(1)]), [7])


def test_evict_oldest_names_the_least_recently_observed_once_stale(config):
    f, _ = full_filter(config)
    rule = EvictOldestSelector(stale=5)
    rule.reset(INFO)
    rule.observed(0, np.array([1, 4]), f)
    rule.observed(2, np.array([4]), f)
    assert rule.decide(context(f, 6.0, 0.2, landmark=6, step=4)) is False  # 1: unseen 4 steps
    assert rule.decide(context(f, 6.0, 0.2, landmark=6, step=5)) == Evict(1)


def test_evict_behind_names_the_landmark_farthest_behind_along_the_route(config):
    f = UkfSlam.from_config(config, capacity=2)  # at (8, 15), heading 0, subgoal (52, 15)
    f.add_landmark(1, 5.0, 3.0)  # behind, about 5 m
    f.add_landmark(4, 5.0, 0.2)  # ahead
    ctx = context(f, 6.0, 0.0)
    behind = behind_of(ctx)
    assert behind[0] > 4.5 and behind[1] < -4.5
    assert EvictBehindSelector(4.0).decide(ctx) == Evict(1)
    assert EvictBehindSelector(6.0).decide(ctx) is False


def test_evict_quality_charges_predicted_but_missed_sightings(config):
    f, _ = full_filter(config)
    rule = EvictQualitySelector(0.5, max_range=12.0, fov=2 * np.pi)
    rule.reset(INFO)
    for step in range(3):  # landmark 4 predicted visible (5 m) but not observed
        rule.observed(step, np.array([1]), f)
    assert rule.quality[1] == 1.0 and rule.quality[4] == pytest.approx(0.75**3)
    assert rule.decide(context(f, 6.0, 0.0)) == Evict(4)
    rule.threshold = 0.4  # 0.42 is not below it
    assert rule.decide(context(f, 6.0, 0.0)) is False


@pytest.mark.parametrize("task_name", ["single-goal", "round-trip"])
def test_a_rule_that_never_evicts_is_m_first_bit_for_bit(config, task_name):
    config = config.with_overrides(**{"filter.capacity": 5})
    task = make_task(config, task_name)
    seed = episode_seed(2, Purpose.EVALUATION, 0)
    want = run_episode(config, task, MFirstSelector(), seed)
    for rule in (EvictOldestSelector(10**6), EvictBehindSelector(1e6)):
        got = run_episode(config, task, rule, seed)
        assert got.error.hex() == want.error.hex() and got.n_evicted == 0
        # asked in a full filter too, so more (rejecting) decisions; the accepted are M-first's
        assert got.decision_ids[got.accepted].tolist() == want.decision_ids[want.accepted].tolist()


def test_replacement_episodes_evict_and_stay_consistent(config):
    config = config.with_overrides(**{"filter.capacity": 5})
    result = run_episode(
        config, make_task(config), EvictBehindSelector(0.0), episode_seed(0, Purpose.EVALUATION, 0)
    )
    assert result.n_evicted > 0 and result.n_integrated == 5
    assert result.accepted.sum() == 5 + result.n_evicted  # each eviction is one acceptance


@pytest.mark.parametrize("name", ["evict-oldest", "evict-behind", "evict-quality"])
def test_replacement_baselines_tune_on_calibration_episodes_only(
    config, small_tuning, name, monkeypatch,  # noqa: F811
):  # fmt: skip
    """On a grid cut to its first and last points (the last never evicts)."""
    from lmsel.selectors import replacement

    table = name.upper().replace("-", "_") + "_PARAMETERS"
    ((key, parameter),) = getattr(replacement, table).items()
    short = dataclasses.replace(parameter, grid=(parameter.grid[0], parameter.grid[-1]))
    monkeypatch.setattr(replacement, table, {key: short})
    config = config.with_overrides(**{"filter.capacity": 5})
    selector = build_selector(name, config, "single-goal", 7)
    record = selector.tuning
    assert set(small_tuning) == {Purpose.CALIBRATION}
    assert len(small_tuning) == 3 * len(record.grid)
    assert record.chosen == record.grid[int(np.argmin(record.mean_errors))]
    assert selector.replaces and selector.name == name


def test_replacement_baselines_are_deterministic_whatever_the_jobs(config):
    config = config.with_overrides(**{"filter.capacity": 5})
    for spec in ("evict-quality:threshold=0.8",):  # the rule with the most state
        selector = build_selector(spec, config, "single-goal", 0)
        one = evaluate_selector(config, "single-goal", spec, selector, 2, seed=3, jobs=1)
        two = evaluate_selector(config, "single-goal", spec, selector, 2, seed=3, jobs=2)
        assert one.errors.tobytes() == two.errors.tobytes()


def test_evaluate_runs_a_replacement_baseline_and_refuses_the_firmware_engines(capsys):
    argv = ["evaluate", "--policy", "m-first,evict-behind:behind=4", "--episodes", "2",
            "--capacity", "5"]  # fmt: skip
    assert main(argv) == 0
    assert "evict-behind:behind=4" in capsys.readouterr().out
    assert main(["evaluate", "--policy", "evict-oldest:stale=4", "--episodes", "2",
                 "--engine", "c"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "use --engine numpy" in err


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("evict-oldest:stale=0", "stale must be an integer in [1"),
        ("evict-behind:behind=inf", "behind must be a number"),
        ("evict-quality:threshold=2", "threshold must be a number in [0, 1]"),
        ("evict-quality:stale=3", "key one of threshold"),
    ],
)
def test_bad_replacement_parameters_are_one_line_errors(capsys, spec, expected):
    assert main(["evaluate", "--policy", spec, "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"lmsel: error: --policy {spec}: ")
    assert expected in err
