"""Statistics for comparing policies; every test is scipy.stats'."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy import stats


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
    low, high = stats.t.interval(0.95, count - 1, loc=mean, scale=sem)
    return Summary(mean, std, (float(low), float(high)), count)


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
    """Paired t-test on the same episodes (common random numbers).

    Two policies that differ by the same amount in every episode (most often: they took the
    same decisions, difference 0) leave t undefined; then a zero difference is no evidence
    (t = 0, p = 1) and any other is certain (t = 0, p = 0), rather than NaN."""
    first, second = np.asarray(first, float), np.asarray(second, float)
    difference = first - second
    mean = float(np.mean(difference))
    if difference.size >= 2 and np.ptp(difference) == 0.0:
        return TestResult("paired t-test", 0.0, 1.0 if mean == 0.0 else 0.0, mean)
    with warnings.catch_warnings():
        # scipy warns of precision loss when the differences are nearly all equal; t and p
        # stay finite and are what they are
        warnings.simplefilter("ignore", RuntimeWarning)
        result = stats.ttest_rel(first, second)
    return TestResult("paired t-test", float(result.statistic), float(result.pvalue), mean)


def one_sample_test(values, reference: float) -> TestResult:
    """One-sample t-test of ``values`` against a fixed ``reference`` (e.g. runs vs a heuristic)."""
    values = np.asarray(values, float)
    result = stats.ttest_1samp(values, reference)
    return TestResult(
        "one-sample t-test",
        float(result.statistic),
        float(result.pvalue),
        float(values.mean() - reference),
    )


def two_sample_test(first, second) -> TestResult:
    """Welch's two-sample t-test (independent samples, unequal variances)."""
    first, second = np.asarray(first, float), np.asarray(second, float)
    result = stats.ttest_ind(first, second, equal_var=False)
    return TestResult(
        "Welch two-sample t-test",
        float(result.statistic),
        float(result.pvalue),
        float(first.mean() - second.mean()),
    )
