"""The filter options fitted to the real logs (issue 16): the robust update and the landmark
initialisation's noise scale, in the numpy, exact and C engines.

Their defaults keep every engine's results bit for bit (the golden C copy and the golden
vectors of `make test-firmware` check the rendered code and its outputs); here: what each
option does, against its definition, and the C against the exact engine with both on.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from lmsel.config import Config, load
from lmsel.errors import ConfigError
from lmsel.slam import UkfSlam

ROOT = Path(__file__).parent.parent
EXCERPT = ROOT / "tests" / "data" / "mrclam-excerpt"
ROBUST = {"filter.robust_probability": 0.9, "filter.init_noise_scale": 2.0}


def _filter(config: Config) -> UkfSlam:
    slam = UkfSlam.from_config(config)
    slam.add_landmark(0, 5.0, 0.3)
    slam.add_landmark(1, 6.0, -0.4)
    slam.predict(0.5, 0.05, 0.5)
    return slam


def test_the_defaults_are_off_and_leave_the_spec_without_their_constants():
    from lmsel.exact.spec import firmware_spec
    from lmsel.features import FeatureSpec
    from lmsel.tasks import make_task

    f = Config().filter
    assert f.robust_probability == 0.0 and math.isinf(f.robust_threshold)
    assert f.init_noise_scale == 1.0
    config = Config()
    task = make_task(config)
    spec = firmware_spec(config, task, FeatureSpec.for_scenario(4, config, task), None, "float")
    assert not spec.has_robust and not spec.has_init_noise_scale
    assert not {"ROBUST_THRESHOLD", "INIT_RANGE_STD", "INIT_BEARING_STD"} & set(spec.constants())


@pytest.mark.parametrize(
    "field, value",
    [("robust_probability", 1.0), ("robust_probability", -0.1), ("robust_probability", math.nan),
     ("init_noise_scale", 0.0), ("init_noise_scale", -1.0), ("init_noise_scale", math.inf)],
)  # fmt: skip
def test_bad_values_are_one_error_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=f"filter.{field}: must"):
        Config().with_overrides(**{f"filter.{field}": value})


def test_an_observation_within_the_threshold_is_fused_bit_for_bit_as_without():
    plain, robust = _filter(Config()), _filter(Config().with_overrides(**ROBUST))
    robust.mean[:], robust.cov[:] = plain.mean, plain.cov  # the same prior, whatever placed it
    z = plain.mean[3:5] - plain.mean[:2]
    rng, bearing = float(np.hypot(*z)), float(np.arctan2(z[1], z[0]) - plain.mean[2])
    plain.update([0], [rng + 0.01], [bearing])
    robust.update([0], [rng + 0.01], [bearing])
    assert robust.n_inflated == 0
    assert np.array_equal(plain.mean, robust.mean) and np.array_equal(plain.cov, robust.cov)


def test_an_outlier_is_fused_with_its_noise_scaled_by_huber_weight():
    """One observation 2 m off: the robust update equals the plain update with R scaled by
    sqrt(q / k^2), q its squared Mahalanobis distance under the unscaled R; it pulls less."""
    config = Config().with_overrides(**{"filter.robust_probability": 0.9})
    robust, plain = _filter(config), _filter(Config())
    z = robust.mean[3:5] - robust.mean[:2]
    rng, bearing = float(np.hypot(*z)) + 2.0, float(np.arctan2(z[1], z[0]) - robust.mean[2])
    # q from a probe: the plain filter's innovation of this observation
    probe = _filter(Config())
    captured = {}
    original = probe._update_batch

    def spy(ids, zz, gate=True):
        from lmsel.slam import models
        from lmsel.slam.linalg import cholesky_lower
        from lmsel.slam.unscented import sigma_points, weights

        sub = np.array([0, 1, 2, 3, 4])
        lower = cholesky_lower(probe.cov[sub[:, None], sub], "")
        points = sigma_points(probe.mean[sub], lower, probe.spread)
        wm, wc = weights(5, probe.spread, probe.beta)
        mean, dev = probe._mean_and_deviations(
            models.range_bearing(points, 1), wm, slice(1, None, 2)
        )
        s = (dev.T * wc) @ dev + np.diag(probe._observation_variances[:2])
        r = zz - mean
        captured["q"] = float(r @ np.linalg.solve(s, r))
        return original(ids, zz, gate)

    probe._update_batch = spy
    probe.update([0], [rng], [bearing])
    scale = math.sqrt(captured["q"] / config.filter.robust_threshold)
    assert scale > 1.5
    before = plain.mean.copy()
    plain._observation_variances = plain._observation_variances * scale
    plain.update([0], [rng], [bearing])
    robust.update([0], [rng], [bearing])
    assert robust.n_inflated == 1
    assert np.allclose(robust.mean, plain.mean, rtol=0, atol=1e-12)
    assert np.allclose(robust.cov, plain.cov, rtol=0, atol=1e-12)
    unweighted = _filter(Config())
    unweighted.update([0], [rng], [bearing])
    pull = np.linalg.norm(robust.mean[:2] - before[:2])
    assert 0 < pull < np.linalg.norm(unweighted.mean[:2] - before[:2])


def test_the_initialisation_noise_scale_widens_a_new_landmark_by_the_sensor_part():
    """Placing with the noise times s is placing with a sensor whose noise is s times as
    large: the same numbers, and a larger landmark covariance."""
    from dataclasses import replace

    scaled = UkfSlam.from_config(Config().with_overrides(**{"filter.init_noise_scale": 3.0}))
    wide = UkfSlam.from_config(Config())
    wide.noise = replace(
        wide.noise, range_noise=wide.noise.range_noise * 3.0,
        bearing_noise=wide.noise.bearing_noise * 3.0,
    )  # fmt: skip
    plain = UkfSlam.from_config(Config())
    for slam in (scaled, wide, plain):
        slam.add_landmark(0, 5.0, 0.3)
    assert np.array_equal(scaled.mean, wide.mean) and np.array_equal(scaled.cov, wide.cov)
    assert np.linalg.det(scaled.cov[3:5, 3:5]) > 4 * np.linalg.det(plain.cov[3:5, 3:5])


def _counting_inflations(monkeypatch) -> list[int]:
    """Count the observations the exact engine's robust update inflates (it runs in lock step
    with the C, so these are the C's too)."""
    from lmsel.exact.firmware import FirmwareModel

    fired = [0]
    original = FirmwareModel.inflate_outliers

    def counting(self, innovation, residual, count):
        before = innovation.diagonal().copy()
        original(self, innovation, residual, count)
        fired[0] += int(np.count_nonzero(innovation.diagonal()[0::2] != before[0::2]))

    monkeypatch.setattr(FirmwareModel, "inflate_outliers", counting)
    return fired


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_c_and_model_agree_with_the_robust_update_and_scaled_initialisation(
    scalar, tmp_path, capsys, monkeypatch
):
    """Closed-loop episodes in lock step (every state byte after every step) with the gate,
    the robust update and the initialisation scale on, a drift the filter does not model (so
    that distant observations occur); the robust update fired in them."""
    from lmsel.cli import main

    toml = tmp_path / "robust.toml"
    toml.write_text(
        "[filter]\ngate_probability = 0.999\nrobust_probability = 0.3\ninit_noise_scale = 2.0\n"
        "process_noise_scale = 1.0\n[robot]\ndrift = 0.1\n"
    )
    fired = _counting_inflations(monkeypatch)
    argv = ["verify", "--config", str(toml), "--episodes", "3", "--seed", "0",
            "--scalar", scalar, "--capacity", "5"]  # fmt: skip
    assert main(argv) == 0
    assert "bit" in capsys.readouterr().out
    assert fired[0] > 0


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_the_shipped_fit_replays_real_segments_bit_for_bit(scalar, capsys):
    from lmsel.cli import main

    argv = ["verify", "--data", str(EXCERPT), "--capacity", "3", "--scalar", scalar,
            "--segment-seconds", "10"]  # fmt: skip
    assert main(argv) == 0
    assert "bit-identical on real data" in capsys.readouterr().out


def test_the_shipped_real_data_config_is_the_measured_one_with_the_fitted_noise():
    """lmsel/data/mrclam.toml = configs/mrclam.toml (scripts/measure_mrclam.py's) + the fit."""
    shipped, measured = load(ROOT / "lmsel/data/mrclam.toml"), load(ROOT / "configs/mrclam.toml")
    assert shipped.filter.observation_noise_scale > measured.filter.observation_noise_scale
    fit = {"filter.observation_noise_scale": shipped.filter.observation_noise_scale}
    assert measured.with_overrides(**fit) == shipped


def test_golden_vectors_of_a_real_window_where_the_robust_update_fires_replay_in_c(
    tmp_path, capsys, monkeypatch
):
    """The real-data firmware check (the gate, the robust update and the initialisation scale
    on): export it with its check, record the golden vectors on the real excerpt (lmsel verify
    --data --golden), and replay them in the standalone C harness, with no Python."""
    from replay_check import run_replay as run_harness

    from lmsel.cli import main

    toml = ROOT / "configs" / "mrclam-firmware-check.toml"  # `make test-firmware`'s, too
    assert load(toml).filter.robust_probability > 0 and load(toml).filter.init_noise_scale != 1
    real = ["--config", str(toml), "--policy", str(ROOT / "lmsel/data/mrclam_policy.json"),
            "--task", "round-trip", "--capacity", "5"]  # fmt: skip
    out = tmp_path / "fw"
    assert main(["export", "--target", "c", *real, "--with-check", "--out", str(out)]) == 0
    fired = _counting_inflations(monkeypatch)
    golden = out / "check" / "golden_vectors.c"
    argv = ["verify", "--data", str(EXCERPT), *real, "--segment-seconds", "10",
            "--golden", str(golden)]  # fmt: skip
    assert main(argv) == 0
    assert "bit-identical on real data" in capsys.readouterr().out
    assert fired[0] > 0
    assert "LMSEL_ROBUST_THRESHOLD" in (out / "lmsel_config.h").read_text()
    assert "LMSEL_INIT_RANGE_STD" in (out / "lmsel_config.h").read_text()
    done = run_harness(out, tmp_path / "replay")
    assert done.returncode == 0 and "bit-identical" in done.stdout, done.stdout + done.stderr
