"""Landmark layouts."""

from __future__ import annotations

import numpy as np

from lmsel.config import WorldConfig


def draw_landmarks(world: WorldConfig, rng: np.random.Generator) -> np.ndarray:
    """N landmarks uniform over the arena, as an (N, 2) array; landmark j has identity j."""
    unit = rng.random((world.n_landmarks, 2))
    return unit * np.array([world.width, world.height])
