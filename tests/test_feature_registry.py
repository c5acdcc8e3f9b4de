"""The feature registry: every feature declared once, with implementations in all engines."""

import jinja2
import pytest
from lmsel.codegen.generate import environment

from lmsel import features as registry
from lmsel.config import Config
from lmsel.errors import ConfigError
from lmsel.exact import features as exact_features
from lmsel.features import FEATURE_SETS, FEATURES, FeatureSpec
from lmsel.tasks import make_task


def c_macros():
    return environment().get_template("features.c.j2").module


@pytest.mark.parametrize("name", [name for name in FEATURES if registry.in_firmware(name)])
def test_every_firmware_feature_has_its_three_implementations(name):
    feature = FEATURES[name]
    assert feature.name == name and feature.definition
    assert callable(feature.value)
    assert callable(getattr(exact_features, feature.exact)), "no exact-engine implementation"
    module = c_macros()
    assert isinstance(getattr(module, feature.c, None), jinja2.runtime.Macro), "no C macro"
    assert feature.c in module.reads, "the C macro does not say what it reads"


def test_a_numpy_only_feature_is_refused_by_the_firmware_in_one_line():
    """g_ant (the anticipatory score) is declared for the numpy engine only: no exact
    function, no C macro; an export of a policy that reads it is one line."""
    from lmsel.exact.spec import ExportError, firmware_spec

    assert not registry.in_firmware("g_ant")
    config = Config()
    task = make_task(config, "single-goal")
    spec = FeatureSpec.for_scenario("4g", config, task)
    with pytest.raises(ExportError, match="'g_ant' is computed on the numpy engine only"):
        firmware_spec(config, task, spec)


def test_sets_are_names_of_registered_features():
    for key, names in FEATURE_SETS.items():
        assert len(set(names)) == len(names) and set(names) <= set(FEATURES)
        assert registry.set_label(key) == (f"{key}-D" if isinstance(key, int) else key)
    assert set(registry.PAPER_SETS) <= set(FEATURE_SETS)


def test_a_spec_is_built_from_a_key_or_from_names_alike():
    config = Config()
    task = make_task(config)
    by_key = FeatureSpec.for_scenario(4, config, task)
    by_names = FeatureSpec.for_scenario(("d_est", "m", "phi", "d_l"), config, task)
    assert by_key == by_names and by_key.names == FEATURE_SETS[4]
    assert FeatureSpec.from_dict(by_key.to_dict()) == by_key
    other = FeatureSpec.for_scenario(("d_l", "m"), config, task)  # any order, any subset
    assert other.high == (2 * config.sensor.max_range, 1.0) and other.index("m") == 1
    for bad in (("m", "m"), ("m", "speed"), ()):
        with pytest.raises(ConfigError):
            FeatureSpec.for_scenario(bad, config, task)


def test_only_the_entropy_needs_the_firmware_log():
    assert [f.name for f in FEATURES.values() if f.needs_log] == ["H"]
    config = Config()
    task = make_task(config)
    assert FeatureSpec.for_scenario(5, config, task).needs_log
    assert not FeatureSpec.for_scenario(4, config, task).needs_log


@pytest.mark.parametrize(
    "names", [("H", "d_l", "d_est"), ("phi", "m"), ("m",), ("b_max", "d_est", "m")]
)
def test_any_set_of_names_runs_bit_identically_in_the_exact_model_and_the_c(names):
    """Sets that are not the paper's prefixes, in any order: the exact model and the compiled
    C agree on every byte of every step, with a network whose decisions read every input."""
    import numpy as np

    from lmsel.compression.network import parameter_count
    from lmsel.exact.spec import firmware_spec
    from lmsel.native.verify import verify

    config = Config().with_overrides(**{"filter.capacity": 4})
    task = make_task(config)
    features = FeatureSpec.for_scenario(names, config, task)
    theta = np.random.default_rng(np.random.SeedSequence(7)).normal(
        size=parameter_count(len(names))
    )
    for scalar in ("float", "double"):
        spec = firmware_spec(config, task, features, theta, scalar, policy_name="random")
        report = verify(spec, episodes=1, seed=5)
        assert report.decisions > 0
