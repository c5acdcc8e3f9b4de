"""Small dense linear algebra through LAPACK directly.

numpy.linalg spends several microseconds per call on checks that matter little for the
3x3 to 7x7 matrices of the filter; scipy's thin LAPACK wrappers cost about 1 us.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from lmsel.errors import InputError


class FilterDivergedError(InputError):
    """A covariance stopped being positive definite (Cholesky failed)."""


def cholesky_lower(matrix: np.ndarray, what: str) -> np.ndarray:
    """L with L L^T = matrix; raises FilterDivergedError naming ``what`` otherwise."""
    lower, info = lapack.dpotrf(matrix, lower=1, clean=1)
    # A NaN or Inf anywhere in the input reaches the last diagonal entry of the factor.
    if info != 0 or not math.isfinite(lower[-1, -1]):
        raise FilterDivergedError(f"{what} is not positive definite")
    return lower


def solve_lower(lower: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """x with L x = rhs."""
    return lapack.dtrtrs(lower, rhs, lower=1)[0]


def solve_lower_transposed(lower: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """x with L^T x = rhs."""
    return lapack.dtrtrs(lower, rhs, lower=1, trans=1)[0]
