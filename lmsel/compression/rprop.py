"""iRprop+ (Igel and Huesken, 2000), full batch.

Per parameter i with step size Delta_i (initially Delta_0) and the previous gradient g'_i:

* g'_i g_i > 0: Delta_i = min(eta+ Delta_i, Delta_max); step -sign(g_i) Delta_i;
* g'_i g_i < 0: Delta_i = max(eta- Delta_i, Delta_min); if the loss went up since the last
  epoch, undo this parameter's previous step (weight backtracking); then set g_i = 0, so that
  the next epoch takes the third branch;
* g'_i g_i = 0: step -sign(g_i) Delta_i.

Defaults are the paper's: eta+ = 1.2, eta- = 0.5, Delta_0 = 0.1, Delta_min = 1e-6,
Delta_max = 50. Stopping rule: at most ``max_epochs`` epochs, or earlier once the loss has
improved by less than ``tolerance`` (relative) over ``patience`` consecutive epochs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RpropSettings:
    eta_plus: float = 1.2
    eta_minus: float = 0.5
    delta_0: float = 0.1
    delta_min: float = 1e-6
    delta_max: float = 50.0
    max_epochs: int = 2000
    tolerance: float = 1e-9
    patience: int = 50


@dataclass
class RpropResult:
    theta: np.ndarray
    loss: float
    epochs: int
    history: list[float]


def irprop_plus(
    objective: Callable[[np.ndarray], tuple[float, np.ndarray]],
    theta: np.ndarray,
    settings: RpropSettings = RpropSettings(),
) -> RpropResult:
    theta = np.array(theta, dtype=float)
    delta = np.full_like(theta, settings.delta_0)
    previous_gradient = np.zeros_like(theta)
    previous_step = np.zeros_like(theta)
    previous_loss = np.inf
    loss, gradient = objective(theta)
    history = [loss]
    best_recent = loss
    stale = 0
    epochs = 0
    while epochs < settings.max_epochs:
        epochs += 1
        product = previous_gradient * gradient
        grow, shrink = product > 0, product < 0
        delta[grow] = np.minimum(delta[grow] * settings.eta_plus, settings.delta_max)
        delta[shrink] = np.maximum(delta[shrink] * settings.eta_minus, settings.delta_min)
        step = -np.sign(gradient) * delta
        if loss > previous_loss:
            step[shrink] = -previous_step[shrink]  # backtrack the parameters that overshot
        else:
            step[shrink] = 0.0
        gradient = gradient.copy()
        gradient[shrink] = 0.0
        theta += step
        previous_gradient, previous_step, previous_loss = gradient, step, loss
        loss, gradient = objective(theta)
        history.append(loss)
        if loss < best_recent * (1.0 - settings.tolerance) - settings.tolerance:
            best_recent, stale = loss, 0
        else:
            stale += 1
            if stale >= settings.patience:
                break
    return RpropResult(theta=theta, loss=loss, epochs=epochs, history=history)
