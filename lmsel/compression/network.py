r"""The d-3-1 sigmoid network of the paper (sec. 5.4): 19 parameters for d = 4.

.. math::
    h = \sigma(W_1 x + b_1), \qquad y = \sigma(w_2 \cdot h + b_2), \qquad
    \text{accept} \iff y \ge 1/2

Parameters travel as one flat vector, in this order: W1 (3 x d, row-major), b1 (3), w2 (3),
b2 (1); 3 d + 7 of them.

Loss: the mean binary cross-entropy of y against the logged action t (1 = accept),
optionally with a weight w_i per decision (lmsel.compression.weighting; mean 1, so that
uniform weights are the plain mean),

.. math::
    E = -\frac{1}{n} \sum_i w_i \left[ t_i \ln y_i + (1 - t_i) \ln (1 - y_i) \right],

computed from the pre-activation z of the output as softplus(z) - t z, which stays finite
when y saturates. Its gradient at the output is simply w (y - t) / n.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HIDDEN = 3


def parameter_count(inputs: int) -> int:
    return HIDDEN * inputs + HIDDEN + HIDDEN + 1


@dataclass(frozen=True)
class Parts:
    w1: np.ndarray  # (3, d)
    b1: np.ndarray  # (3,)
    w2: np.ndarray  # (3,)
    b2: float


def unpack(theta: np.ndarray, inputs: int) -> Parts:
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (parameter_count(inputs),):
        raise ValueError(f"expected {parameter_count(inputs)} parameters, got {theta.shape}")
    cut = HIDDEN * inputs
    return Parts(
        theta[:cut].reshape(HIDDEN, inputs),
        theta[cut : cut + HIDDEN],
        theta[cut + HIDDEN : cut + 2 * HIDDEN],
        float(theta[-1]),
    )


def sigmoid(z):
    return 0.5 * (1.0 + np.tanh(0.5 * z))  # overflow-free logistic


def forward(theta: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Network output y in (0, 1) for inputs x of shape (n, d)."""
    x = np.atleast_2d(x)
    p = unpack(theta, x.shape[1])
    hidden = sigmoid(x @ p.w1.T + p.b1)
    return sigmoid(hidden @ p.w2 + p.b2)


def loss_and_gradient(
    theta: np.ndarray, x: np.ndarray, t: np.ndarray, weights: np.ndarray | None = None
) -> tuple[float, np.ndarray]:
    """Mean (weighted) cross-entropy and its gradient with respect to the flat parameters."""
    return CrossEntropy(x, t, weights)(theta)


def reference_loss_and_gradient(theta, x, t, weights=None) -> tuple[float, np.ndarray]:
    """The loss as the textbook expressions, each temporary allocated afresh: what
    :class:`CrossEntropy` must equal bit for bit (tests), and is measured against
    (``benchmarks/bench_compression_fit.py``)."""
    n, d = x.shape
    p = unpack(theta, d)
    hidden = sigmoid(x @ p.w1.T + p.b1)
    z = hidden @ p.w2 + p.b2
    if weights is None:
        loss = float(np.mean(np.logaddexp(0.0, z) - t * z))
        dz = (sigmoid(z) - t) / n
    else:
        loss = float(np.mean((np.logaddexp(0.0, z) - t * z) * weights))
        dz = (sigmoid(z) - t) * weights / n
    dh = np.outer(dz, p.w2) * hidden * (1.0 - hidden)
    parts = ((dh.T @ x).ravel(), dh.sum(axis=0), hidden.T @ dz, [dz.sum()])
    return loss, np.concatenate(parts)


class CrossEntropy:
    """The loss of :func:`loss_and_gradient` over fixed data, for many parameter vectors.

    A fit evaluates it thousands of times on the same ~10^5 logged decisions. Its (n, 3)
    and (n,) intermediates are allocated once and written in place (``out=``), with the
    same operations in the same order as the plain expressions

        hidden = sigmoid(x @ w1.T + b1);  z = hidden @ w2 + b2
        E = mean(softplus(z) - t z);      dz = (sigmoid(z) - t) / n
        dh = outer(dz, w2) * hidden * (1 - hidden)

    so the results are bit-identical, while a fit no longer maps and faults in fresh pages
    for every temporary. One restart over 40,000 decisions: 2.28 million page faults and
    3.6 s system time before, 2,000 and 0.1 s now; in a Dask worker, where the faults were
    3.6 million, 12-14 s of CPU became 7.5 s (README, "Compression on Dask").
    """

    def __init__(self, x: np.ndarray, t: np.ndarray, weights: np.ndarray | None = None):
        self.x = np.atleast_2d(np.asarray(x, dtype=float))
        self.t = np.asarray(t, dtype=float)
        # None keeps the unweighted operations exactly (earlier fits stay bit-identical)
        self.weights = None if weights is None else np.asarray(weights, dtype=float)
        n = self.x.shape[0]
        self._hidden = np.empty((n, HIDDEN))
        self._dh = np.empty((n, HIDDEN))
        self._complement = np.empty((n, HIDDEN))  # 1 - hidden
        self._z = np.empty(n)
        self._dz = np.empty(n)
        self._work = np.empty(n)

    @staticmethod
    def _sigmoid_into(z: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``sigmoid(z)`` written into ``out`` (which may be ``z``), operation by operation."""
        np.multiply(0.5, z, out=out)
        np.tanh(out, out=out)
        np.add(1.0, out, out=out)
        return np.multiply(0.5, out, out=out)

    def __call__(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        x, t = self.x, self.t
        n, d = x.shape
        p = unpack(theta, d)
        hidden, z, dz, work, dh = self._hidden, self._z, self._dz, self._work, self._dh
        np.matmul(x, p.w1.T, out=hidden)
        np.add(hidden, p.b1, out=hidden)
        self._sigmoid_into(hidden, hidden)  # (n, 3)
        np.matmul(hidden, p.w2, out=z)
        np.add(z, p.b2, out=z)  # (n,)
        np.logaddexp(0.0, z, out=work)
        np.multiply(t, z, out=dz)
        np.subtract(work, dz, out=work)
        if self.weights is not None:
            np.multiply(work, self.weights, out=work)
        loss = float(np.mean(work))
        self._sigmoid_into(z, dz)
        np.subtract(dz, t, out=dz)
        if self.weights is not None:
            np.multiply(dz, self.weights, out=dz)
        np.divide(dz, n, out=dz)  # dE/dz
        g_w2 = hidden.T @ dz
        g_b2 = dz.sum()
        np.multiply(dz[:, None], p.w2[None, :], out=dh)  # outer(dz, w2)
        np.multiply(dh, hidden, out=dh)
        np.subtract(1.0, hidden, out=self._complement)
        np.multiply(dh, self._complement, out=dh)  # (n, 3)
        g_w1 = dh.T @ x
        g_b1 = dh.sum(axis=0)
        return loss, np.concatenate((g_w1.ravel(), g_b1, g_w2, [g_b2]))
