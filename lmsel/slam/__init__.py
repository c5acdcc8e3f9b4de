"""Layer 2, estimation: the fixed-capacity UKF-SLAM filter."""

from lmsel.slam.linalg import FilterDivergedError
from lmsel.slam.ukf_slam import NoiseModel, UkfSlam

__all__ = ["FilterDivergedError", "NoiseModel", "UkfSlam"]
