"""Where reproduction pieces run, and what else runs in the same process afterwards."""

from lmsel.config import Config
from lmsel.learning.training import TrainingSpec, train
from lmsel.reproduce.backends import LokyBackend


def test_a_joblib_parallel_after_the_loky_backend_works(tmp_path):
    """The backend and joblib's Parallel share loky's one reusable pool: the backend must
    create it as joblib does, or a later parallel training fails (it did, in the test run)."""
    backend = LokyBackend(2)
    backend.submit("no such kind", {}, {}, "key").exception()  # the pool is up
    config = Config().with_overrides(**{"learning.episodes": 3, "learning.calibration_episodes": 2})
    paths = train(TrainingSpec(config, "single-goal", 1, 2, tmp_path), jobs=2, quiet=True)
    assert all(path.exists() for path in paths)
