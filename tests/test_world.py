import math

import numpy as np

from lmsel.config import Config
from lmsel.seeding import Purpose, episode_seed
from lmsel.world import EpisodeWorld
from lmsel.world.motion import advance, true_velocities
from lmsel.world.sensor import sense


def test_landmarks_fill_the_arena_and_are_redrawn_per_episode(config):
    a = EpisodeWorld(config, episode_seed(1, Purpose.EVALUATION, 0), 10).landmarks
    b = EpisodeWorld(config, episode_seed(1, Purpose.EVALUATION, 1), 10).landmarks
    again = EpisodeWorld(config, episode_seed(1, Purpose.EVALUATION, 0), 10).landmarks
    assert a.shape == (50, 2)
    assert (a >= 0).all() and (a[:, 0] <= 60).all() and (a[:, 1] <= 30).all()
    assert not np.array_equal(a, b)
    assert np.array_equal(a, again)


def test_seed_streams_are_disjoint_by_purpose(config):
    evaluation = EpisodeWorld(config, episode_seed(1, Purpose.EVALUATION, 0), 10)
    training = EpisodeWorld(config, episode_seed(1, Purpose.TRAINING, 0), 10)
    assert not np.array_equal(evaluation.landmarks, training.landmarks)
    assert not np.array_equal(evaluation.motion_noise, training.motion_noise)


def test_sensor_respects_range_and_field_of_view(config):
    sensor = config.sensor.__class__(max_range=10.0, min_range=0.5, fov=math.pi)
    landmarks = np.array(
        [[5.0, 0.0], [-5.0, 0.0], [0.0, 9.9], [11.0, 0.0], [0.2, 0.0], [0.0, -3.0]]
    )
    ids, ranges, bearings = sense(sensor, 0.0, 0.0, 0.0, landmarks, np.zeros((6, 2)))
    # behind (id 1) is outside a 180 degree field of view; id 3 too far; id 4 too close
    assert ids.tolist() == [0, 2, 5]
    np.testing.assert_allclose(ranges, [5.0, 9.9, 3.0])
    np.testing.assert_allclose(bearings, [0.0, math.pi / 2, -math.pi / 2])


def test_bearings_are_wrapped_behind_the_robot(config):
    # facing +x at heading pi - 0.01 means a landmark straight behind has bearing ~ +-pi
    landmarks = np.array([[10.0, 0.05]])
    ids, _, bearings = sense(config.sensor, 0.0, 0.0, math.pi - 0.01, landmarks, np.zeros((1, 2)))
    assert ids.tolist() == [0]
    assert -math.pi <= bearings[0] < math.pi
    assert abs(abs(bearings[0]) - math.pi) < 0.02


def test_drift_turns_the_robot_by_its_rate_per_metre(config):
    robot = config.robot.__class__(
        drift=0.1, speed_noise=0.0, turn_noise=0.0, turn_noise_per_metre=0.0
    )
    v_true, w_true = true_velocities(robot, 1.0, 0.0, 0.3, -0.7)
    assert v_true == 1.0 and math.isclose(w_true, 0.1)
    x, y, theta = 0.0, 0.0, 0.0
    for _ in range(20):  # 10 m at 1 m/s with dt 0.5
        x, y, theta = advance(x, y, theta, v_true, w_true, 0.5)
    assert math.isclose(theta, 1.0, rel_tol=1e-12)  # 0.1 rad/m * 10 m
    # an exact arc of radius 10 m
    assert math.isclose(math.hypot(x, y - 10.0), 10.0, rel_tol=1e-9)


def test_motion_noise_scales_with_speed(config):
    robot = Config().robot
    assert true_velocities(robot, 0.0, 0.0, 5.0, 5.0) == (0.0, 0.0)
    v, _ = true_velocities(robot, 1.0, 0.0, 1.0, 0.0)
    assert math.isclose(v, 1.0 + robot.speed_noise)
