"""Small dense linear algebra through LAPACK directly.

numpy.linalg spends several microseconds per call on checks that matter little for the
3x3 to 7x7 matrices of the filter; scipy's thin LAPACK wrappers cost about 1 us.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

from lmsel.errors import InputError


@cache
def _lapack():
    """scipy's LAPACK wrappers, imported at the first call: whoever imports the filter
    without running it (a training on the c engine) does not pay scipy.linalg's import."""
    from scipy.linalg import lapack

    return lapack


class FilterDivergedError(InputError):
    """A covariance stopped being positive definite (Cholesky failed). With a sound filter
    that is the config's doing: noise far beyond what the filter's arithmetic holds."""

    def __init__(self, problem: str):
        super().__init__(
            f"the filter diverged ({problem}); the config's noise settings ([filter], "
            "[sensor] and [robot]) are beyond what it can track"
        )
        self.problem = problem

    def __reduce__(self):
        # rebuilt from its problem, not its message, when a worker process sends it back
        return type(self), (self.problem,)


def cholesky_lower(matrix: np.ndarray, what: str) -> np.ndarray:
    """L with L L^T = matrix; raises FilterDivergedError naming ``what`` otherwise."""
    lower, info = _lapack().dpotrf(matrix, lower=1, clean=1)
    # A NaN or Inf anywhere in the input reaches the last diagonal entry of the factor.
    if info != 0 or not math.isfinite(lower[-1, -1]):
        raise FilterDivergedError(f"{what} is not positive definite")
    return lower


def solve_lower(lower: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """x with L x = rhs."""
    return _lapack().dtrtrs(lower, rhs, lower=1)[0]


def solve_lower_transposed(lower: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """x with L^T x = rhs."""
    return _lapack().dtrtrs(lower, rhs, lower=1, trans=1)[0]
