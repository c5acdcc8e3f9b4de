"""Process noise is a density: the uncertainty gathered per second does not depend on dt,
and at the default dt (NOISE_PERIOD) every engine computes exactly what it did per step."""

import numpy as np
import pytest

from lmsel.config import NOISE_PERIOD, Config
from lmsel.exact.firmware import FirmwareModel
from lmsel.native.firmware import CFirmware
from lmsel.native.request import spec_from_request
from lmsel.slam.ukf_slam import NoiseModel, UkfSlam


def _drive(predict, rate_hz: float, seconds: float = 10.0) -> None:
    for _ in range(round(seconds * rate_hz)):
        predict(1.0, 0.1, 1.0 / rate_hz)


def test_the_default_period_is_the_default_dt_where_the_factor_is_exactly_one():
    assert Config().robot.dt == NOISE_PERIOD
    noise = NoiseModel.from_config(Config())
    v, w = 0.7, -0.3
    assert noise.control_std(v, w, NOISE_PERIOD) == (
        noise.speed_noise * abs(v),
        noise.turn_noise_per_metre * abs(v) + noise.turn_noise * abs(w),
    )


def test_numpy_position_variance_per_second_does_not_depend_on_the_rate():
    variances = {}
    for rate in (2.0, 20.0):
        noise = NoiseModel.from_config(Config())
        f = UkfSlam(1, noise, (0.0, 0.0, 0.0), (0.01, 0.01, 0.005), update_batch=1)
        _drive(f.predict, rate)
        variances[rate] = f.cov[0, 0] + f.cov[1, 1]
    # before: 1.48e-2 at 2 Hz against 1.69e-3 at 20 Hz (per-step noise)
    assert variances[20.0] == pytest.approx(variances[2.0], rel=0.15), variances


@pytest.mark.parametrize("engine", [FirmwareModel, CFirmware])
def test_firmware_position_variance_per_second_does_not_depend_on_the_rate(engine):
    spec = spec_from_request(Config(), None, "float")
    variances = {}
    for rate in (2.0, 20.0):
        fw = engine(spec)
        _drive(fw.predict, rate)
        cov = np.frombuffer(fw.snapshot()["cov"], dtype=np.float32)
        variances[rate] = float(cov[0] + cov[2])
    assert variances[20.0] == pytest.approx(variances[2.0], rel=0.15), variances
