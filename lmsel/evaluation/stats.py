"""Statistics for comparing policies: scipy.stats' tests, and a block t-test for windows
that overlap in time.

scipy.stats is imported by the tests that need it, not with this module: it takes about a
second, which a command that only summarises (one policy's evaluation) would pay for nothing.
The t interval and tail come from scipy.special, with scipy.stats' own operations (see
:func:`t_interval`), so their bits are the same."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from lmsel.student_t import CONFIDENCE, t_interval, t_two_sided_p  # noqa: F401 (re-exported)


@dataclass(frozen=True)
class Summary:
    mean: float
    std: float  # sample standard deviation (ddof = 1)
    ci95: tuple[float, float]  # t-interval of the mean
    count: int

    def to_dict(self) -> dict:
        return {"mean": self.mean, "std": self.std, "ci95": list(self.ci95), "count": self.count}


def summarize(values) -> Summary:
    """Mean, sample std and the 95% t confidence interval of the mean."""
    values = np.asarray(values, dtype=float)
    count = values.size
    mean = float(values.mean()) if count else float("nan")
    if count < 2:
        return Summary(mean, float("nan"), (float("nan"), float("nan")), count)
    std = float(values.std(ddof=1))
    sem = std / np.sqrt(count)
    if sem == 0.0:
        return Summary(mean, std, (mean, mean), count)
    return Summary(mean, std, t_interval(count - 1, mean, sem), count)


@dataclass(frozen=True)
class TestResult:
    test: str
    statistic: float
    p_value: float
    mean_difference: float  # first minus second (or minus the reference value)

    def to_dict(self) -> dict:
        return {
            "test": self.test,
            "statistic": self.statistic,
            "p_value": self.p_value,
            "mean_difference": self.mean_difference,
        }


def paired_test(first, second) -> TestResult:
    """Paired t-test on the same episodes (common random numbers)."""
    first, second = np.asarray(first, float), np.asarray(second, float)
    difference = first - second
    return _t_test(
        "paired t-test",
        float(np.mean(difference)),
        _constant(difference),
        lambda: _stats().ttest_rel(first, second),
    )


def one_sample_test(values, reference: float) -> TestResult:
    """One-sample t-test of ``values`` against a fixed ``reference`` (e.g. runs vs a heuristic)."""
    values = np.asarray(values, float)
    return _t_test(
        "one-sample t-test",
        float(values.mean() - reference),
        _constant(values),
        lambda: _stats().ttest_1samp(values, reference),
    )


def two_sample_test(first, second) -> TestResult:
    """Welch's two-sample t-test (independent samples, unequal variances)."""
    first, second = np.asarray(first, float), np.asarray(second, float)
    return _t_test(
        "Welch two-sample t-test",
        float(first.mean() - second.mean()),
        _constant(first) and _constant(second),
        lambda: _stats().ttest_ind(first, second, equal_var=False),
    )


def _stats():
    from scipy import stats

    return stats


def _constant(values: np.ndarray) -> bool:
    """At least two values, all equal: no spread to test against."""
    return values.size >= 2 and np.ptp(values) == 0.0


def _t_test(name: str, mean_difference: float, constant: bool, test) -> TestResult:
    """``test()``'s t and p, or, where the samples have no spread (most often: two policies
    that took the same decisions, difference 0 in every episode) and t is undefined, t = 0
    and p = 1 for a zero difference (no evidence) or p = 0 for any other (certain), rather
    than NaN."""
    if constant:
        return TestResult(name, 0.0, 1.0 if mean_difference == 0.0 else 0.0, mean_difference)
    with warnings.catch_warnings():
        # scipy warns of precision loss when the values are nearly all equal; t and p stay
        # finite and are what they are
        warnings.simplefilter("ignore", RuntimeWarning)
        result = test()
    return TestResult(name, float(result.statistic), float(result.pvalue), mean_difference)


# Overlapping windows of one log are not independent: two windows of S seconds that start a
# stride apart share S - stride seconds of the same path, and so most of their error. The
# tests below treat each robot's windows as a time series cut into blocks of consecutive
# windows, and the blocks as the independent units (the method of non-overlapping batch
# means of simulation output analysis, in its cluster-robust form for blocks of unequal
# size): the mean over all windows, its variance from the blocks' residual sums, and a t
# reference with (blocks - 1) degrees of freedom, which keeps the test honest when the
# blocks are few. It needs no random numbers, so the same windows give the same p-value.
# A block holds BLOCK_SPAN_FACTOR x the windows whose span meets one window's. Measured on
# synthetic overlapping windows (60 s windows every 15 s of white noise, 5 robots of 900 s,
# 400 null data sets; tests/test_stats.py): the rejection rate at alpha = 0.05 is 0.085 with
# a factor of 2, 0.070 with 3, 0.075 with 4; the naive paired t-test's is 0.30.
BLOCK_SPAN_FACTOR = 3


def windows_per_block(horizon: float, stride: float) -> int:
    """Consecutive windows per block: ``BLOCK_SPAN_FACTOR`` x ceil(horizon / stride), the
    windows whose span meets one window's. Windows overlap only across a block's edge, so the
    covariance between neighbouring blocks, which the test leaves out, is small beside a
    block's own variance (with blocks of just ceil(horizon / stride) windows it would be
    ~ 30% of it, and the test would over-reject)."""
    if not (horizon > 0 and stride > 0):
        raise ValueError(f"horizon and stride must be > 0, got {horizon!r}, {stride!r}")
    return BLOCK_SPAN_FACTOR * max(1, math.ceil(horizon / stride - 1e-9))


def time_blocks(robots, indices, per_block: int) -> np.ndarray:
    """Block label of each window: windows of one robot, ``per_block`` consecutive window
    indices to a block; blocks never span two robots (robots are independent logs)."""
    robots = np.asarray(robots, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    keys = np.stack([robots, indices // per_block], axis=1)
    _, labels = np.unique(keys, axis=0, return_inverse=True)
    return labels.reshape(-1)


def _block_mean_and_sem(values: np.ndarray, blocks: np.ndarray) -> tuple[float, float, int]:
    """The mean over every value, its cluster-robust standard error with the blocks as
    clusters (K/(K-1) sum_k (S_k - n_k mean)^2 / N^2), and the number of blocks K."""
    mean = float(values.mean())
    labels, inverse = np.unique(blocks, return_inverse=True)
    count = labels.size
    if count < 2:
        return mean, float("nan"), count
    residual = np.bincount(inverse.reshape(-1), weights=values - mean, minlength=count)
    variance = count / (count - 1) * float(np.sum(residual**2)) / values.size**2
    return mean, math.sqrt(variance), count


def block_summary(values, blocks) -> Summary:
    """Mean, sample std and a 95% CI of the mean that respects the blocks (t with K - 1
    degrees of freedom on the blocks' standard error)."""
    values = np.asarray(values, dtype=float)
    blocks = np.asarray(blocks)
    if values.size == 0:
        return Summary(float("nan"), float("nan"), (float("nan"), float("nan")), 0)
    mean, sem, count = _block_mean_and_sem(values, blocks)
    std = float(values.std(ddof=1)) if values.size > 1 else float("nan")
    if not math.isfinite(sem):
        return Summary(mean, std, (float("nan"), float("nan")), values.size)
    if sem == 0.0:
        return Summary(mean, std, (mean, mean), values.size)
    return Summary(mean, std, t_interval(count - 1, mean, sem), values.size)


def block_test(first, second, blocks) -> TestResult:
    """Paired test of first - second over windows grouped in ``blocks`` (see above): t =
    mean difference / its block standard error, two-sided p from t with K - 1 df."""
    first, second = np.asarray(first, float), np.asarray(second, float)
    difference = first - second
    mean, sem, count = _block_mean_and_sem(difference, np.asarray(blocks))
    if not math.isfinite(sem):
        statistic, p_value = float("nan"), float("nan")
    elif sem == 0.0:
        statistic = 0.0 if mean == 0.0 else math.copysign(math.inf, mean)
        p_value = 1.0 if mean == 0.0 else 0.0
    else:
        statistic = mean / sem
        p_value = t_two_sided_p(statistic, count - 1)
    return TestResult(f"block t-test ({count} blocks)", float(statistic), p_value, mean)
