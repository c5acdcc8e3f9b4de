import numpy as np
import pytest

from lmsel.errors import UserError
from lmsel.evaluation.stats import paired_test
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors import (
    AllSelector,
    EquidistantSelector,
    MFirstSelector,
    NoneSelector,
    RandomSelector,
    build_selector,
)
from lmsel.selectors.calibration import expected_visible
from lmsel.selectors.registry import effective_config
from lmsel.tasks import make_task, run_episode


def episodes(config, selector, count, seed=11):
    task = make_task(config)
    return [
        run_episode(config, task, selector, episode_seed(seed, Purpose.EVALUATION, i))
        for i in range(count)
    ]


def test_none_and_m_first_and_all(config):
    for result in episodes(config, NoneSelector(), 3):
        assert result.n_integrated == 0 and not result.accepted.any()
    for result in episodes(config, MFirstSelector(), 3):
        # the first M sightings are accepted, and nothing is offered after that
        assert result.n_integrated == 10 and result.accepted.all() and result.accepted.size == 10
    everything = effective_config(AllSelector(), config)
    assert everything.filter.capacity == 50
    for result in episodes(everything, AllSelector(), 2):
        assert result.n_integrated == result.accepted.size > 10


def test_equidistant_follows_its_schedule(config):
    spacing = make_task(config).first_leg_length / config.filter.capacity
    task = make_task(config)
    seen = []

    class Spy(EquidistantSelector):
        def decide(self, context):
            answer = super().decide(context)
            if answer:
                seen.append((context.n_integrated, context.travelled))
            return answer

    for i in range(5):
        seen.clear()
        run_episode(config, task, Spy(), episode_seed(4, Purpose.EVALUATION, i))
        for j, travelled in seen:
            assert travelled >= j * spacing
        assert len(seen) >= 8


def acceptance(config, selector, count):
    results = episodes(config, selector, count)
    offered = sum(r.accepted.size for r in results)
    return sum(int(r.accepted.sum()) for r in results) / offered, offered


def test_random_accepts_at_rate_m_over_n_visible(config):
    rate, offered = acceptance(config, RandomSelector(expected_visible=40.0), 60)
    # offers stop once the filter is full, which censors the count a little: 4-sigma band
    p = config.filter.capacity / 40.0
    assert abs(rate - p) < 4 * np.sqrt(p * (1 - p) / offered) + 0.03
    roomy = config.with_overrides(**{"filter.capacity": 50})
    rate, _ = acceptance(roomy, RandomSelector(expected_visible=40.0), 5)
    assert rate == 1.0  # M / N_visible > 1 is capped at certainty


def test_a_prior_return_without_any_decision_is_one_line_not_a_crash(config):
    from lmsel.selectors.calibration import prior_return

    blind = config.with_overrides(**{"sensor.max_range": 0.02, "sensor.min_range": 0.01})
    with pytest.raises(UserError, match="no landmark was offered to the selector in 3"):
        prior_return(blind, "single-goal", 0, 1.0, episodes=3)


def test_expected_visible_counts_first_sightings(config):
    n_visible = expected_visible(config, "single-goal", seed=0, episodes=10)
    assert 10 < n_visible <= config.world.n_landmarks


def test_unknown_policy_is_a_user_error(config):
    with pytest.raises(UserError, match="unknown policy 'greedy'"):
        build_selector("greedy", config, "single-goal", 0)


def test_landmarks_matter_and_heuristics_differ(config):
    """The simulator's reason to exist: all << equidistant < m-first << none, paired."""
    errors = {}
    for name in ("none", "m-first", "equidistant", "all"):
        selector = build_selector(name, config, "single-goal", 0)
        errors[name] = np.array(
            [r.error for r in episodes(effective_config(selector, config), selector, 60)]
        )
    assert errors["all"].mean() * 5 < errors["none"].mean()
    test = paired_test(errors["equidistant"], errors["m-first"])
    assert test.mean_difference < 0 and test.p_value < 0.01
    assert paired_test(errors["all"], errors["equidistant"]).p_value < 0.01
