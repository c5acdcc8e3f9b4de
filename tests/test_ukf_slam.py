import math

import numpy as np
import pytest
from scipy import stats

from lmsel.angles import wrap
from lmsel.config import Config
from lmsel.errors import CapacityFullError, InputError
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors import EquidistantSelector, MFirstSelector
from lmsel.slam import NoiseModel, UkfSlam
from lmsel.tasks import make_task, run_episode


def make_filter(capacity=4, pose=(0.0, 0.0, 0.0), noise=None, std=(0.05, 0.05, 0.02)):
    noise = noise or NoiseModel(0.05, 0.01, 0.05, 0.1, 0.02)
    return UkfSlam(capacity, noise, pose, std, spread=7.0, beta=2.0, update_batch=2)


def test_nees_is_consistent_with_a_matched_model():
    """Pose NEES over 50 Monte-Carlo episodes with the filter's model equal to the world's
    (no drift, no noise inflation). Step 0 is skipped: the start pose is known exactly, so its
    error is zero. A consistent filter keeps the averaged NEES inside the two-sided 95% chi^2
    interval at about 95% of the steps; 0.5x or 3x process noise gives 1% and 8% (measured)."""
    config = Config().with_overrides(**{"robot.drift": 0.0, "filter.process_noise_scale": 1.0})
    task = make_task(config)
    runs = 50
    nees = []
    for i in range(runs):
        trace = run_episode(
            config,
            task,
            EquidistantSelector(),
            episode_seed(2024, Purpose.TRAINING, i),
            record=True,
        ).trace
        error = trace.true_pose - trace.est_pose
        error[:, 2] = wrap(error[:, 2])
        nees.append(np.einsum("ti,tij,tj->t", error, np.linalg.inv(trace.pose_cov), error))
    steps = min(len(n) for n in nees)
    average = np.mean([n[1:steps] for n in nees], axis=0)
    low, high = stats.chi2.ppf([0.025, 0.975], 3 * runs) / runs
    inside = np.mean((average >= low) & (average <= high))
    assert inside >= 0.85, f"only {inside:.0%} of steps inside [{low:.2f}, {high:.2f}]"


def test_filter_is_invariant_to_a_half_turn_across_plus_minus_pi():
    """The same relative observations seen from a frame turned by pi must give the turned
    estimate. A half turn flips the signs of x and y, and the Cholesky factor of D P D is
    D L D, so the sigma points turn exactly and the agreement is to rounding. The heading is
    -0.05 in one frame and pi - 0.05 in the other, where turning left crosses +-pi: this
    exercises every angle wrap (circular means of sigma points, bearing residuals, the
    heading) and a landmark straight behind (bearing ~ pi)."""
    a = make_filter(pose=(0.0, 0.0, -0.05))
    b = make_filter(pose=(0.0, 0.0, math.pi - 0.05))
    observations = [(4.0, 0.5), (6.0, -math.pi + 0.01), (3.0, 2.0)]
    for f in (a, b):
        for j, (r, phi) in enumerate(observations):
            f.add_landmark(j, r, phi)
        for step in range(6):
            f.predict(1.0, 0.3, 0.5)
            f.update(
                np.array([0, 1, 2]),
                np.array([4.0, 6.1, 3.0]) - 0.1 * step,
                np.array([0.5, math.pi - 0.02, 2.0]) - 0.15 * step,
            )
    n = a.dim
    flip = np.ones(n)
    flip[[0, 1, *range(3, n)]] = -1.0
    expected_mean = flip * a.mean[:n]
    expected_mean[2] = wrap(a.mean[2] + math.pi)
    assert a.mean[2] > 0.05 and b.mean[2] < 0  # b's heading went through +-pi
    np.testing.assert_allclose(b.mean[:n], expected_mean, atol=1e-9)
    np.testing.assert_allclose(b.cov[:n, :n], np.outer(flip, flip) * a.cov[:n, :n], atol=1e-12)


def test_bearing_residual_wraps_across_plus_minus_pi():
    """A landmark straight behind, predicted at bearing -pi + 0.01 and observed at pi - 0.01:
    the innovation is -0.02 rad, not 2 pi - 0.02. The same observation written as
    -pi - 0.01 must give the same posterior, and the correction must stay small."""
    results = []
    for bearing in (math.pi - 0.01, -math.pi - 0.01):
        f = make_filter()
        f.add_landmark(0, 5.0, -math.pi + 0.01)
        f.predict(0.5, 0.0, 0.5)
        before = f.mean[:5].copy()
        f.update(np.array([0]), np.array([5.25]), np.array([bearing]))
        results.append((f.mean[:5].copy(), f.cov[:5, :5].copy()))
        assert np.abs(f.mean[:5] - before).max() < 0.1
    np.testing.assert_allclose(results[0][0], results[1][0], atol=1e-12)
    np.testing.assert_allclose(results[0][1], results[1][1], atol=1e-12)


def test_landmark_initialisation_matches_first_order_propagation():
    """With tiny uncertainties the unscented initialisation must match the linearised one:
    l = p + r (cos(theta + phi), sin(theta + phi)), Sigma_l = J Sigma J^T."""
    noise = NoiseModel(0.0, 0.0, 0.0, 1e-4, 1e-5)
    std = (1e-4, 2e-4, 1e-5)
    f = make_filter(pose=(1.0, 2.0, 0.3), noise=noise, std=std)
    r, phi = 5.0, -0.7
    f.add_landmark(7, r, phi)
    direction = 0.3 + phi
    np.testing.assert_allclose(
        f.mean[3:5], [1 + r * math.cos(direction), 2 + r * math.sin(direction)]
    )
    jac = np.array(
        [
            [1, 0, -r * math.sin(direction), math.cos(direction), -r * math.sin(direction)],
            [0, 1, r * math.cos(direction), math.sin(direction), r * math.cos(direction)],
        ]
    )
    joint = np.diag(np.square([*std, 1e-4, 1e-5]))
    np.testing.assert_allclose(f.cov[3:5, 3:5], jac @ joint @ jac.T, rtol=1e-3)
    np.testing.assert_allclose(f.cov[3:5, :3], jac[:, :3] @ joint[:3, :3], rtol=1e-3, atol=1e-15)
    assert f.slot_of == {7: 0} and f.n_landmarks == 1


def test_full_capacity_refuses_and_leaves_state_untouched():
    f = make_filter(capacity=3)
    for j in range(3):
        f.add_landmark(j, 3.0 + j, 0.4 * j)
    assert f.is_full
    mean, cov = f.mean.copy(), f.cov.copy()
    with pytest.raises(CapacityFullError, match="capacity 3 is full"):
        f.add_landmark(9, 2.0, 0.0)
    assert np.array_equal(mean, f.mean) and np.array_equal(cov, f.cov)
    assert f.mean.shape == (9,) and f.cov.shape == (9, 9)


def test_unused_slots_take_no_part():
    f = make_filter(capacity=5)
    f.add_landmark(0, 4.0, 0.3)
    f.add_landmark(1, 5.0, -0.3)
    for _ in range(4):
        f.predict(1.0, 0.1, 0.5)
        f.update(np.array([1, 0]), np.array([4.5, 3.5]), np.array([-0.35, 0.35]))
    n = f.dim
    assert n == 7
    assert not f.mean[n:].any()
    assert not f.cov[n:, :].any() and not f.cov[:, n:].any()
    np.testing.assert_allclose(f.cov[:n, :n], f.cov[:n, :n].T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(f.cov[:n, :n]) > 0)


def test_pose_entropy_is_equation_12():
    f = make_filter(std=(0.1, 0.2, 0.05))
    expected = math.log(math.sqrt((2 * math.pi * math.e) ** 3 * (0.1 * 0.2 * 0.05) ** 2))
    assert math.isclose(f.pose_entropy(), expected, rel_tol=1e-12)
    before = f.pose_entropy()
    f.predict(1.0, 0.2, 0.5)
    assert f.pose_entropy() > before  # motion adds uncertainty


def test_observations_reduce_uncertainty():
    f = make_filter()
    f.add_landmark(0, 5.0, 0.2)
    for _ in range(3):
        f.predict(1.0, 0.0, 0.5)
    before = f.pose_entropy()
    f.update(np.array([0]), np.array([3.6]), np.array([0.28]))
    assert f.pose_entropy() < before


@pytest.mark.parametrize(
    "call",
    [
        lambda f: f.update(np.array([0]), np.array([np.nan]), np.array([0.1])),
        lambda f: f.update(np.array([0]), np.array([2.0]), np.array([np.inf])),
        lambda f: f.update(np.array([0]), np.array([-1.0]), np.array([0.1])),
        lambda f: f.update(np.array([5]), np.array([2.0]), np.array([0.1])),
        lambda f: f.predict(1.0, 0.0, 0.0),
        lambda f: f.predict(float("nan"), 0.0, 0.5),
        lambda f: f.add_landmark(1, float("nan"), 0.0),
        lambda f: f.add_landmark(0, 2.0, 0.0),  # already integrated
    ],
)
def test_bad_input_is_refused_without_changing_the_state(call):
    f = make_filter()
    f.add_landmark(0, 4.0, 0.1)
    mean, cov = f.mean.copy(), f.cov.copy()
    with pytest.raises(InputError):
        call(f)
    assert np.array_equal(mean, f.mean) and np.array_equal(cov, f.cov)


def test_episode_at_full_capacity_stops_asking_the_selector(config):
    config = config.with_overrides(**{"filter.capacity": 2})
    calls = []

    class Counting(MFirstSelector):
        def decide(self, context):
            calls.append(context.n_integrated)
            return True

    result = run_episode(
        config, make_task(config), Counting(), episode_seed(3, Purpose.EVALUATION, 0)
    )
    assert calls == [0, 1]
    assert result.n_integrated == 2 and result.success


def test_the_landmark_walk_adds_its_variance_to_every_landmark_and_only_there():
    """filter.landmark_noise in the numpy engine: rate * dt on each landmark's x and y
    variance at a prediction, the rest of the landmark block untouched; 0 adds nothing."""
    from lmsel.config import Config
    from lmsel.slam import UkfSlam

    for noise in (0.0, 1e-3):
        slam = UkfSlam.from_config(Config().with_overrides(**{"filter.landmark_noise": noise}))
        slam.add_landmark(0, 4.0, 0.2)
        slam.add_landmark(1, 5.0, -0.3)
        before = slam.cov[3:7, 3:7].copy()
        slam.predict(0.0, 0.0, 0.5)
        assert np.array_equal(slam.cov[3:7, 3:7], before + np.eye(4) * (noise**2 * 0.5))
