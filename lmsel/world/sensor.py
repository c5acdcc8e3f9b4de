"""Range-bearing sensor with known identities, limited reach and field of view."""

from __future__ import annotations

import numpy as np

from lmsel.angles import wrap
from lmsel.config import SensorConfig


def sense(
    sensor: SensorConfig,
    x: float,
    y: float,
    theta: float,
    landmarks: np.ndarray,
    noise: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Observe every detectable landmark from the true pose.

    ``noise`` is an (N, 2) block of standard normals for this step, one row per landmark, so
    landmark j sees the same noise at step t whatever the policy did before (common random
    numbers). A landmark is detected when its *measured* range lies in [min_range, max_range]
    and its true bearing inside the field of view, so no negative range is ever reported.

    Returns (ids, ranges, bearings), ids ascending.
    """
    dx = landmarks[:, 0] - x
    dy = landmarks[:, 1] - y
    measured_range = np.hypot(dx, dy) + sensor.range_noise * noise[:, 0]
    detected = (measured_range >= sensor.min_range) & (measured_range <= sensor.max_range)
    ids = detected.nonzero()[0]
    true_bearing = wrap(np.arctan2(dy[ids], dx[ids]) - theta)
    if sensor.fov < 2.0 * np.pi:
        inside = np.abs(true_bearing) <= 0.5 * sensor.fov
        ids, true_bearing = ids[inside], true_bearing[inside]
    bearings = wrap(true_bearing + sensor.bearing_noise * noise[ids, 1])
    return ids, measured_range[ids], bearings
