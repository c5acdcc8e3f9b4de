"""Student's t interval of a mean and its two-sided tail, as scipy.stats computes them, from
scipy.special: the same operations in the same order, so the same bits
(tests/test_evaluation.py), without importing scipy.stats (about a second). One place for
the statistics of every layer: evaluation's summaries and tests, and compression's guard.
"""

from __future__ import annotations

import numpy as np
from scipy import special

CONFIDENCE = 0.95


def t_interval(df, loc, scale) -> tuple[float, float]:
    """``scipy.stats.t.interval(CONFIDENCE, df, loc=loc, scale=scale)``, the same operations
    in the same order (its quantiles are ``stdtrit(df, q) * scale + loc``, q the two tails);
    for scale > 0 and finite df >= 1."""
    alpha = np.asarray(CONFIDENCE)
    low, high = (1.0 - alpha) / 2, (1.0 + alpha) / 2
    scale, loc = np.asarray(scale, dtype=float), np.asarray(loc, dtype=float)
    return (
        float(special.stdtrit(df, low) * scale + loc),
        float(special.stdtrit(df, high) * scale + loc),
    )


def t_two_sided_p(statistic: float, df) -> float:
    """``2 * scipy.stats.t.sf(abs(statistic), df)`` (its sf is ``stdtr(df, -x)``)."""
    return float(2.0 * special.stdtr(df, -abs(statistic)))
