import math

import numpy as np
import pytest

from lmsel.config import Config
from lmsel.errors import ConfigError
from lmsel.features import ENTROPY_BOUNDS, FeatureSpec
from lmsel.slam import UkfSlam
from lmsel.tasks import DecisionContext, make_task


def context(estimator, rng=5.0, bearing=0.5, subgoal=(52.0, 15.0), command=(0.0, 0.0)):
    """A first sighting at (range, bearing) from the estimator's pose, towards ``subgoal``,
    while driving ``command``; also the strong baselines' tests' situations."""
    return DecisionContext(
        step=0,
        landmark_id=7,
        range=rng,
        bearing=bearing,
        estimator=estimator,
        subgoal=subgoal,
        leg=0,
        travelled=0.0,
        uniforms=np.zeros(3),
        command=command,
    )


def test_features_follow_the_paper_definitions():
    config = Config()
    task = make_task(config)
    f = UkfSlam.from_config(config)  # at A = (8, 15), heading 0 (towards B)
    spec = FeatureSpec.for_scenario(5, config, task)
    raw = spec.raw(context(f))
    assert raw[0] == pytest.approx(44.0)  # d_est = |B - (x, y)|
    assert raw[1] == 0.0  # m / M
    assert raw[2] == 0.5  # phi
    assert raw[3] == 2 * config.sensor.max_range  # d_l while nothing is integrated
    assert raw[4] == pytest.approx(f.pose_entropy())
    # integrate two landmarks; d_l is the distance from l_new (eq. 8) to the closest
    f.add_landmark(1, 4.0, 0.0)  # at about (12, 15)
    f.add_landmark(2, 10.0, math.pi / 2)  # at about (8, 25)
    new = np.array([8 + 5 * math.cos(0.5), 15 + 5 * math.sin(0.5)])
    expected = min(np.hypot(*(f.landmark_positions() - new).T))
    raw = spec.raw(context(f))
    assert raw[1] == pytest.approx(0.2)
    assert raw[3] == pytest.approx(expected)


def test_normalised_features_lie_in_the_unit_cube_and_sets_nest():
    config = Config()
    task = make_task(config)
    f = UkfSlam.from_config(config)
    for count in (2, 4, 5):
        spec = FeatureSpec.for_scenario(count, config, task)
        for bearing in (-math.pi, 0.0, 3.0):
            vector = spec(context(f, bearing=bearing, subgoal=(500.0, 0.0)))
            assert vector.shape == (count,)
            assert (vector >= 0).all() and (vector <= 1).all()
    five = FeatureSpec.for_scenario(5, config, task)(context(f))
    four = FeatureSpec.for_scenario(4, config, task)(context(f))
    assert np.array_equal(five[:4], four)
    assert five[0] == pytest.approx(1.0)  # at A the whole leg lies ahead
    assert ENTROPY_BOUNDS[0] < f.pose_entropy() < ENTROPY_BOUNDS[1]


def test_bounds_scale_with_the_scenario():
    small = Config().with_overrides(
        **{
            "world.width": 5.0,
            "world.height": 2.5,
            "world.start": (0.5, 1.25),
            "world.goal": (4.5, 1.25),
            "sensor.max_range": 2.0,
        }
    )
    spec = FeatureSpec.for_scenario(4, small, make_task(small))
    assert spec.high[0] == pytest.approx(4.0) and spec.high[3] == pytest.approx(4.0)


def test_unknown_feature_count_is_refused():
    config = Config()
    with pytest.raises(ConfigError):
        FeatureSpec.for_scenario(3, config, make_task(config))
