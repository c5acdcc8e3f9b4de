# First, before anything loads numpy: one BLAS thread per process, as the command line runs
# (lmsel.cli._threads); two threads per xdist worker on two cores only contend.
import lmsel.cli._threads  # noqa: F401, I001

import pytest

from lmsel.config import Config


@pytest.fixture
def config() -> Config:
    return Config()


def quiet(config: Config, **extra) -> Config:
    """The default config with no motion or sensor noise and no drift (plus overrides)."""
    overrides = {
        "robot.speed_noise": 0.0,
        "robot.turn_noise_per_metre": 0.0,
        "robot.turn_noise": 0.0,
        "robot.drift": 0.0,
    }
    overrides.update(extra)
    return config.with_overrides(**overrides)


def pytest_addoption(parser):
    parser.addoption(
        "--update-golden",
        action="store_true",
        help="rewrite tests/golden/ from the current templates instead of comparing",
    )
