"""The block t-test for overlapping windows: honest where the naive paired t-test is not."""

import numpy as np
import pytest

from lmsel.evaluation.stats import (
    block_summary,
    block_test,
    paired_test,
    time_blocks,
    windows_per_block,
)

LOG_SECONDS, ROBOTS = 900, 5


def overlapping_windows(rng, horizon: int, stride: int, shift: float = 0.0):
    """Per robot, the means of white noise (one value a second) over windows of ``horizon``
    seconds every ``stride`` seconds: the overlap makes neighbouring windows correlated, as
    the error differences of overlapping replay windows are."""
    values, robots, indices = [], [], []
    for robot in range(ROBOTS):
        cumulative = np.concatenate([[0.0], np.cumsum(rng.standard_normal(LOG_SECONDS))])
        starts = np.arange(0, LOG_SECONDS - horizon + 1, stride)
        values.append((cumulative[starts + horizon] - cumulative[starts]) / horizon + shift)
        robots += [robot] * starts.size
        indices += list(range(starts.size))
    return np.concatenate(values), np.array(robots), np.array(indices)


def rejection_rates(horizon, stride, shift=0.0, datasets=400):
    rng = np.random.default_rng(20261216)
    per_block = windows_per_block(horizon, stride)
    naive = block = 0
    for _ in range(datasets):
        difference, robots, indices = overlapping_windows(rng, horizon, stride, shift)
        zero = np.zeros_like(difference)
        blocks = time_blocks(robots, indices, per_block)
        naive += paired_test(difference, zero).p_value < 0.05
        block += block_test(difference, zero, blocks).p_value < 0.05
    return naive / datasets, block / datasets


@pytest.mark.parametrize(("horizon", "stride"), [(60, 15), (120, 30), (300, 60)])
def test_on_overlapping_null_windows_the_naive_test_over_rejects_and_the_block_test_does_not(
    horizon, stride
):
    naive, block = rejection_rates(horizon, stride)
    # 400 data sets: a rate's Monte-Carlo standard error is ~ 0.011 at 0.05
    assert naive > 0.2
    assert block < 0.09


def test_the_block_test_still_finds_a_real_difference():
    # a shift of one window-mean standard deviation / 2 over ~ 280 windows
    _, block = rejection_rates(60, 15, shift=0.5 / np.sqrt(60), datasets=100)
    assert block > 0.8


def test_blocks_are_consecutive_windows_of_one_robot():
    robots = np.array([1, 1, 1, 1, 1, 2, 2, 2])
    indices = np.array([0, 1, 2, 3, 4, 0, 1, 2])
    labels = time_blocks(robots, indices, 2)
    assert labels.tolist() == [0, 0, 1, 1, 2, 3, 3, 4]
    assert windows_per_block(60, 15) == 12 and windows_per_block(60, 60) == 3
    assert windows_per_block(600, 60) == 30


def test_with_single_windows_as_blocks_the_block_test_is_the_paired_t_test():
    rng = np.random.default_rng(3)
    first, second = rng.random(30), rng.random(30)
    blocks = np.arange(30)
    ours, theirs = block_test(first, second, blocks), paired_test(first, second)
    assert ours.statistic == pytest.approx(theirs.statistic, rel=1e-12)
    assert ours.p_value == pytest.approx(theirs.p_value, rel=1e-9)
    summary = block_summary(first, blocks)
    assert summary.mean == pytest.approx(first.mean())


def test_one_block_gives_no_p_value_rather_than_a_false_one():
    result = block_test([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [0, 0, 0])
    assert np.isnan(result.p_value)
    assert np.isnan(block_summary([1.0, 2.0], [0, 0]).ci95[0])
