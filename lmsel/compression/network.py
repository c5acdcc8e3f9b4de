r"""The d-3-1 sigmoid network of the paper (sec. 5.4): 19 parameters for d = 4.

.. math::
    h = \sigma(W_1 x + b_1), \qquad y = \sigma(w_2 \cdot h + b_2), \qquad
    \text{accept} \iff y \ge 1/2

Parameters travel as one flat vector, in this order: W1 (3 x d, row-major), b1 (3), w2 (3),
b2 (1); 3 d + 7 of them.

Loss: the mean binary cross-entropy of y against the logged action t (1 = accept),

.. math::
    E = -\frac{1}{n} \sum_i \left[ t_i \ln y_i + (1 - t_i) \ln (1 - y_i) \right],

computed from the pre-activation z of the output as softplus(z) - t z, which stays finite
when y saturates. Its gradient at the output is simply (y - t) / n.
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


def loss_and_gradient(theta: np.ndarray, x: np.ndarray, t: np.ndarray) -> tuple[float, np.ndarray]:
    """Mean cross-entropy and its gradient with respect to the flat parameter vector."""
    x = np.atleast_2d(x)
    t = np.asarray(t, dtype=float)
    n, d = x.shape
    p = unpack(theta, d)
    hidden = sigmoid(x @ p.w1.T + p.b1)  # (n, 3)
    z = hidden @ p.w2 + p.b2  # (n,)
    loss = float(np.mean(np.logaddexp(0.0, z) - t * z))
    dz = (sigmoid(z) - t) / n  # dE/dz
    g_w2 = hidden.T @ dz
    g_b2 = dz.sum()
    dh = np.outer(dz, p.w2) * hidden * (1.0 - hidden)  # (n, 3)
    g_w1 = dh.T @ x
    g_b1 = dh.sum(axis=0)
    return loss, np.concatenate((g_w1.ravel(), g_b1, g_w2, [g_b2]))
