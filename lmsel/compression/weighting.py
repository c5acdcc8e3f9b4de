"""How much each logged decision counts in the distillation (issue 18).

The cross-entropy of the plain fit treats every logged decision alike. Under a capacity they
are not alike: where the k-NN's two action values are nearly equal, either answer costs
little; where they differ widely (typically a missed accept early on, which wastes a slot for
good), the wrong answer costs the episode. The k-NN knows both values at every logged state,
so each decision can be weighted by the gap between them.

Weights have mean 1 over the log, so uniform weights are the unweighted mean cross-entropy.
"""

from __future__ import annotations

import numpy as np

UNIFORM = "uniform"
VALUE_GAP = "value-gap"
WEIGHTINGS = {
    UNIFORM: "every logged decision alike (the paper's fit)",
    VALUE_GAP: "each decision by |Q(s, accept) - Q(s, reject)| of the k-NN that made it",
}
# Chosen by measurement on decision-log episodes, never test episodes: over 6 runs the
# value-gap networks beat their k-NN by 0.253 m on average against 0.238 m for uniform
# weights, and did better in 5 of the 6 (README, "Compression that never loses";
# results/compression-small/weighting.json, made by scripts/choose_weighting.py).
DEFAULT_WEIGHTING = VALUE_GAP


def decision_weights(weighting: str, values: np.ndarray) -> np.ndarray:
    """Weights (n,) with mean 1 for logged decisions whose k-NN values are ``values`` (n, 2):
    Q(s, reject), Q(s, accept). A log whose value gaps are all zero (every decision a tie,
    taken by the M / N_visible coin) has nothing to weight by and gets uniform weights."""
    if weighting not in WEIGHTINGS:
        raise ValueError(f"unknown weighting {weighting!r}; known: {', '.join(WEIGHTINGS)}")
    values = np.asarray(values, dtype=float).reshape(-1, 2)
    n = values.shape[0]
    if weighting == UNIFORM:
        return np.ones(n)
    gap = np.abs(values[:, 1] - values[:, 0])
    total = gap.sum()
    if not np.isfinite(total) or total <= 0.0:
        return np.ones(n)
    return gap * (n / total)
