"""The canonical k-NN Q-value, computed by brute force: the oracle of the Q-function tests.

Written from the definition alone (lmsel.learning.qfunction's docstring), with no search
structure and in the definition's own terms: the in-radius points of the action ordered by
(squared distance, insertion index), the k first, widened to every point as near as the k-th
when the (k + 1)-th is tied with it, and the mean of their returns as a sequential sum in
insertion order.
"""

import math

import numpy as np

from lmsel.learning.qfunction import _largest_square_within


def squared_distances(points: np.ndarray, state: np.ndarray) -> np.ndarray:
    """(n,): the sequential sum over d of (state_d - p_d)^2, one numpy add per dimension."""
    total = np.zeros(len(points))
    for d in range(points.shape[1]):
        diff = state[d] - points[:, d]
        total = total + diff * diff
    return total


def canonical_q(points, actions, returns, state, action, k, k_min, radius, r_prior) -> float:
    """Q(state, action) over all stored points (insertion order), by the definition."""
    state = np.asarray(state, dtype=float)
    points = np.asarray(points, dtype=float).reshape(len(returns), state.size)
    mine = np.flatnonzero(np.asarray(actions, dtype=bool) == bool(action))
    squared = squared_distances(points[mine], state)
    limit = _largest_square_within(radius)
    inside = sorted((float(d2), int(i)) for d2, i in zip(squared, mine, strict=True) if d2 <= limit)
    if len(inside) > k and inside[k][0] == inside[k - 1][0]:
        chosen = [entry for entry in inside if entry[0] <= inside[k - 1][0]]
    else:
        chosen = inside[:k]
    found = len(chosen)
    if found < k_min:
        return float(r_prior)
    total = 0.0
    for _, i in sorted(chosen, key=lambda entry: entry[1]):
        total = total + float(returns[i])
    if not found:
        with np.errstate(invalid="ignore"):
            return float(np.float64(total) / np.float64(0))
    return total / found


def canonical_pair(arrays: dict, state, k, k_min, radius, r_prior) -> tuple[float, float]:
    """(Q(s, reject), Q(s, accept)) of the points of ``to_arrays()``."""
    return tuple(
        canonical_q(
            arrays["points"],
            arrays["actions"],
            arrays["returns"],
            state,
            a,
            k,
            k_min,
            radius,
            r_prior,
        )
        for a in (0, 1)
    )


def bits(values) -> list[str]:
    """float.hex of each value (a NaN by its raw bytes, so that its sign shows)."""
    out = []
    for v in values:
        v = float(v)
        out.append(np.float64(v).tobytes().hex() if math.isnan(v) else v.hex())
    return out
