import numpy as np
import pytest

from lmsel.compression.network import forward, loss_and_gradient, parameter_count, unpack
from lmsel.compression.rprop import RpropSettings, irprop_plus


def test_four_inputs_give_the_papers_19_parameters():
    assert parameter_count(4) == 19
    theta = np.arange(19, dtype=float)
    parts = unpack(theta, 4)
    assert parts.w1.shape == (3, 4) and parts.w1[2, 3] == 11
    assert list(parts.b1) == [12, 13, 14] and list(parts.w2) == [15, 16, 17] and parts.b2 == 18


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    x, t = rng.random((40, 4)), rng.random(40) < 0.4
    theta = rng.normal(size=19)
    _, gradient = loss_and_gradient(theta, x, t)
    numeric = np.empty(19)
    for i in range(19):
        step = np.zeros(19)
        step[i] = 1e-6
        numeric[i] = (
            loss_and_gradient(theta + step, x, t)[0] - loss_and_gradient(theta - step, x, t)[0]
        ) / 2e-6
    np.testing.assert_allclose(gradient, numeric, rtol=1e-6, atol=1e-9)


def test_loss_is_cross_entropy_and_finite_when_saturated():
    x, t = np.array([[0.2, 0.4, 0.6, 0.8]]), np.array([1.0])
    theta = np.random.default_rng(1).normal(size=19)
    y = forward(theta, x)[0]
    assert loss_and_gradient(theta, x, t)[0] == pytest.approx(-np.log(y))
    huge = theta * 1e4
    loss, gradient = loss_and_gradient(huge, x, 1 - t)
    assert np.isfinite(loss) and np.isfinite(gradient).all()


def quadratic(w):
    return 0.5 * float((w[0] - 3.0) ** 2), np.array([w[0] - 3.0])


def test_rprop_follows_the_hand_worked_trajectory():
    """f(w) = (w - 3)^2 / 2 from w = 0 with Delta_0 = 0.1: the step grows by 1.2 each epoch,
    so after k epochs w = 0.5 (1.2^k - 1), until it passes 3 at epoch 11 (w = 3.2150). There
    the gradient changes sign while the loss fell (0.0816 -> 0.0231): the step shrinks to
    0.1 * 1.2^10 * 0.5, nothing moves (no backtracking), and epoch 13 steps back by it."""
    trajectory = []
    for epochs in range(1, 14):
        result = irprop_plus(
            quadratic, np.zeros(1), RpropSettings(max_epochs=epochs, patience=10**6)
        )
        trajectory.append(result.theta[0])
    for k in range(1, 12):
        assert trajectory[k - 1] == pytest.approx(0.5 * (1.2**k - 1))
    assert trajectory[11] == trajectory[10]  # epoch 12: sign change, loss fell: no step
    assert trajectory[12] == pytest.approx(trajectory[10] - 0.5 * 0.1 * 1.2**10)


def test_rprop_backtracks_when_the_loss_rises():
    """Delta_0 = 7 overshoots to w = 7 (loss 8 > 4.5): the next epoch undoes the step (w = 0)
    with the step halved, skips the sign test once, then steps +3.5 to w = 3.5."""
    ws = [
        irprop_plus(
            quadratic, np.zeros(1), RpropSettings(delta_0=7.0, max_epochs=e, patience=10**6)
        ).theta[0]
        for e in (1, 2, 3)
    ]
    assert ws == [7.0, 0.0, 3.5]


def test_rprop_separates_a_separable_set():
    rng = np.random.default_rng(2)
    x = rng.random((400, 4))
    t = (x[:, 0] + 0.5 * x[:, 2] > 0.8).astype(float)
    theta = rng.normal(scale=0.5, size=19)
    result = irprop_plus(lambda th: loss_and_gradient(th, x, t), theta)
    accuracy = np.mean((forward(result.theta, x) >= 0.5) == (t == 1))
    assert accuracy >= 0.98
    assert result.history[-1] < 0.25 * result.history[0]


def test_the_in_place_loss_gives_the_bits_of_the_plain_expressions():
    """CrossEntropy writes its intermediates in place; the bits must be the textbook
    expressions' (a fit's result, and so every compressed policy, depends on them)."""
    from lmsel.compression.network import CrossEntropy
    from lmsel.compression.network import reference_loss_and_gradient as plain

    rng = np.random.default_rng(np.random.SeedSequence(3))
    for n, d in [(1, 4), (7, 2), (1000, 4), (30001, 5)]:
        x, t = rng.random((n, d)), (rng.random(n) < 0.4).astype(float)
        objective = CrossEntropy(x, t)
        for _ in range(5):
            theta = rng.normal(scale=3.0, size=parameter_count(d))
            (a, ga), (b, gb) = plain(theta, x, t), objective(theta)
            assert a == b and ga.tobytes() == gb.tobytes()
