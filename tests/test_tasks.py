import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import quiet

from lmsel.config import Config
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors import MFirstSelector, NoneSelector
from lmsel.tasks import make_task, run_episode
from lmsel.tasks.controller import control


def test_controller_respects_every_limit():
    config = Config()
    robot, gains = config.robot, config.controller
    rng = np.random.default_rng(0)
    for _ in range(2000):
        pose = (*rng.uniform(-30, 30, 2), rng.uniform(-4, 4))
        v = rng.uniform(0, robot.max_speed)
        w = rng.uniform(-robot.max_turn_rate, robot.max_turn_rate)
        goal = tuple(rng.uniform(-30, 30, 2))
        v2, w2 = control(robot, gains, pose, v, w, goal)
        assert 0.0 <= v2 <= robot.max_speed
        assert abs(w2) <= robot.max_turn_rate
        assert abs(v2 - v) <= robot.max_accel * robot.dt + 1e-12
        assert abs(w2 - w) <= robot.max_turn_accel * robot.dt + 1e-12


def test_controller_turns_on_the_spot_when_facing_away():
    config = Config()
    v, w = control(config.robot, config.controller, (0.0, 0.0, 0.0), 0.0, 0.0, (-10.0, 0.0))
    assert v == 0.0 and w != 0.0


def test_noise_free_single_goal_reaches_b(config):
    config = quiet(config)
    result = run_episode(
        config, make_task(config), NoneSelector(), episode_seed(0, Purpose.EVALUATION, 0)
    )
    assert result.success
    assert result.error < config.controller.goal_tolerance


def test_round_trip_visits_b_a_b_a_and_selects_only_on_the_first_leg(config):
    config = quiet(config, **{"task.name": "round-trip"})
    task = make_task(config)
    assert task.subgoals == (config.world.goal, config.world.start) * 2
    result = run_episode(
        config, task, MFirstSelector(), episode_seed(0, Purpose.EVALUATION, 0), record=True
    )
    assert result.success
    xy = result.trace.true_pose[:, :2]
    near_b = np.flatnonzero(np.hypot(*(xy - config.world.goal).T) < 0.5)
    near_a = np.flatnonzero(np.hypot(*(xy - config.world.start).T) < 0.5)
    first_at_b = near_b[0]
    assert near_a[-1] == len(xy) - 1  # ends at A
    # B is visited twice, with a visit of A between
    second_visits = near_b[near_b > near_a[near_a > first_at_b][0]]
    assert second_visits.size > 0
    assert result.decision_steps.max() <= first_at_b


def test_single_goal_returns_are_equation_6():
    config = Config()
    task = make_task(config)
    true_xy = np.array([[0.0, 0.0], [1.0, 0.0], [52.0, 18.0]])
    est_xy = true_xy.copy()
    returns = task.decision_returns(np.array([0, 1]), true_xy, est_xy)
    assert np.array_equal(returns, [-3.0, -3.0])  # |B - final| = |(52,15) - (52,18)|


def test_round_trip_returns_are_equation_7():
    config = Config()
    task = make_task(config, "round-trip")
    rng = np.random.default_rng(1)
    true_xy, est_xy = rng.normal(size=(30, 2)), rng.normal(size=(30, 2))
    errors = np.hypot(*(true_xy - est_xy).T)
    steps = np.array([0, 4, 17, 29])
    expected = [-errors[t:].mean() for t in steps]
    np.testing.assert_allclose(task.decision_returns(steps, true_xy, est_xy), expected, rtol=1e-12)
    assert math.isclose(task.error(config.world.start, true_xy, est_xy), errors.mean())


def test_an_episode_that_hits_the_step_cap_is_a_counted_failure(config):
    task = replace(make_task(config), max_steps=15)
    result = run_episode(config, task, MFirstSelector(), episode_seed(0, Purpose.EVALUATION, 0))
    assert not result.success and result.steps == 15
    assert result.error > 30  # still far from B, and scored as such


@pytest.mark.parametrize("task_name", ["single-goal", "round-trip"])
def test_common_random_numbers_across_policies(config, task_name):
    config = config.with_overrides(**{"task.name": task_name})
    seed = episode_seed(5, Purpose.EVALUATION, 3)
    a = run_episode(config, make_task(config), NoneSelector(), seed, record=True)
    b = run_episode(config, make_task(config), MFirstSelector(), seed, record=True)
    assert np.array_equal(a.trace.landmarks, b.trace.landmarks)
    # identical until the first integration changes the estimate, hence the controls
    first = b.decision_steps[0]
    assert np.array_equal(a.trace.true_pose[: first + 1], b.trace.true_pose[: first + 1])
    again = run_episode(config, make_task(config), MFirstSelector(), seed, record=True)
    assert np.array_equal(b.trace.est_pose, again.trace.est_pose)
