"""Issue 18: value-aware distillation, CMA-ES search, the guard, and old files."""

import json
from pathlib import Path

import numpy as np
import pytest

from lmsel.compression.compress import compress, fit_network, paired_difference, verdict
from lmsel.compression.mlp_policy import MlpPolicy, load_compressed
from lmsel.compression.network import (
    forward,
    loss_and_gradient,
    reference_loss_and_gradient,
)
from lmsel.compression.rprop import RpropSettings
from lmsel.compression.search import SearchSettings, cma_search
from lmsel.compression.weighting import UNIFORM, VALUE_GAP, decision_weights
from lmsel.config import Config, from_mapping
from lmsel.features import FeatureSpec
from lmsel.learning.training import TrainingSpec, train
from lmsel.native.engine import FirmwareRunner
from lmsel.native.search_runner import SearchRunner
from lmsel.seeding import Purpose, episode_seed
from lmsel.tasks import episode_function, make_task

OLD_FILE = Path(__file__).parent / "data" / "compressed-format-1.json"
# Errors of test episodes 0-2 (seed 0) of OLD_FILE, computed by the code before issue 18.
# The c engine's bits are the firmware's own arithmetic, the same on every machine. The numpy
# engine's last bits are its BLAS and LAPACK's: in a fresh environment (numpy 2.4.6, scipy
# 1.17.1, 2026-12-18) the first error came out 4.1e-13 (relative) from the recorded one, with
# the test's code unchanged; so they are compared to a relative 1e-9.
OLD_ERRORS = {
    "numpy": ["0x1.3a84540712aa9p-1", "0x1.e799bd003c39bp-2", "0x1.a2af3a65e2b9cp-1"],
    "c-float": ["0x1.3a886ed38ffbdp-1", "0x1.e799be1f7ae31p-2", "0x1.a2ac61873dd2ep-1"],
}
BIT_EXACT = {"numpy": False, "c-float": True}
FAST_FIT = RpropSettings(max_epochs=300)


def dominated_log():
    """One state seen 20 times: 19 rejects that hardly matter (value gap 0.01) and one accept
    that decides the episode (gap 10); plus a few clear points elsewhere."""
    shared = np.full((20, 4), 0.5)
    actions = np.zeros(20, dtype=bool)
    actions[0] = True
    values = np.zeros((20, 2))
    values[:, 1] = -0.01  # reject slightly better...
    values[0] = (0.0, 10.0)  # ...except once, where accepting is worth far more
    clear = np.array([[0.1, 0.1, 0.1, 0.1], [0.9, 0.9, 0.9, 0.9]])
    states = np.vstack([shared, clear])
    actions = np.concatenate([actions, [True, False]])
    values = np.vstack([values, [[0.0, 1.0], [1.0, 0.0]]])
    return states, actions, values


def test_value_gap_weights_follow_the_gap_with_mean_one():
    _, _, values = dominated_log()
    weights = decision_weights(VALUE_GAP, values)
    assert weights.mean() == pytest.approx(1.0)
    assert weights[0] == pytest.approx(1000 * weights[1])
    assert np.array_equal(decision_weights(UNIFORM, values), np.ones(len(values)))
    # all ties (every decision taken by the coin): nothing to weight by
    assert np.array_equal(decision_weights(VALUE_GAP, np.zeros((5, 2))), np.ones(5))
    with pytest.raises(ValueError, match="unknown weighting"):
        decision_weights("loudest", values)


def test_the_weighted_fit_keeps_the_decision_that_dominates_the_return():
    states, actions, values = dominated_log()
    shared = states[:1]
    plain, _ = fit_network(states, actions, 0, 0, restarts=1, settings=FAST_FIT)
    weighted, details = fit_network(
        states,
        actions,
        0,
        0,
        restarts=1,
        settings=FAST_FIT,
        weights=decision_weights(VALUE_GAP, values),
    )
    assert forward(plain, shared)[0] < 0.5  # the majority label: reject
    assert forward(weighted, shared)[0] >= 0.5  # the one that matters: accept
    assert details["loss"].endswith("weighted")


def test_the_weighted_loss_is_its_reference_and_unit_weights_change_nothing():
    rng = np.random.default_rng(3)
    x, t, w = rng.random((30, 4)), (rng.random(30) < 0.5).astype(float), rng.random(30) * 2
    theta = rng.normal(size=19)
    loss, gradient = loss_and_gradient(theta, x, t, w)
    ref_loss, ref_gradient = reference_loss_and_gradient(theta, x, t, w)
    assert loss == ref_loss and np.array_equal(gradient, ref_gradient)
    plain = loss_and_gradient(theta, x, t)
    ones = loss_and_gradient(theta, x, t, np.ones(30))
    assert plain[0] == ones[0] and np.array_equal(plain[1], ones[1])


def test_cma_search_improves_a_deliberately_bad_start():
    """A tiny problem: the network's squared error against labels of a separable set, from
    good parameters with the output layer negated (every answer wrong)."""
    rng = np.random.default_rng(5)
    x = rng.random((60, 4))
    labels = x[:, 0] + x[:, 1] > 1.0
    good = np.zeros(19)
    good[[0, 1]], good[12] = 8.0, -8.0  # hidden unit 0 fires where x0 + x1 > 1
    good[15], good[18] = 12.0, -6.0
    assert np.mean((forward(good, x) >= 0.5) == labels) > 0.95
    bad = good.copy()
    bad[15:] = -bad[15:]

    def squared_error(theta):
        return float(np.mean((forward(theta, x) - labels) ** 2))

    settings = SearchSettings(generations=30, population=10, episodes=1, sigma=1.0)
    result = cma_search(squared_error, bad, settings, np.random.SeedSequence(9))
    assert result.start_value > 0.7
    assert result.value < 0.2
    assert np.mean((forward(result.theta, x) >= 0.5) == labels) > 0.8
    assert result.evaluations == settings.evaluations
    assert result.history == sorted(result.history, reverse=True)  # best so far never rises
    again = cma_search(squared_error, bad, settings, np.random.SeedSequence(9))
    assert np.array_equal(again.theta, result.theta) and again.history == result.history


def test_verdicts_of_the_guard():
    assert verdict(paired_difference(np.array([1.0, 1.1, 1.2]), np.zeros(3))) == "lost"
    assert verdict(paired_difference(np.zeros(3), np.array([1.0, 1.1, 1.2]))) == "better"
    assert verdict(paired_difference(np.array([1.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.5]))) == "tie"


def old_policy():
    policy = load_compressed(OLD_FILE)
    config = from_mapping(policy.manifest["source"]["manifest"]["training_config"])
    task = make_task(config, "single-goal")
    features = FeatureSpec.for_scenario(policy.features.names, config, task)
    return policy, config, task, features


def test_a_compressed_file_from_before_the_search_loads_and_evaluates_the_same():
    policy, config, task, features = old_policy()
    assert "search" not in policy.manifest["training"]  # written before issue 18
    selector = MlpPolicy("old", policy.theta, features)
    for name, runner in (("numpy", None), ("c-float", FirmwareRunner("c", "float"))):
        episode = episode_function(config, task, selector, runner)
        errors = [episode(episode_seed(0, Purpose.EVALUATION, i)).error for i in range(3)]
        expected = [float.fromhex(e) for e in OLD_ERRORS[name]]
        if BIT_EXACT[name]:
            assert [e.hex() for e in errors] == OLD_ERRORS[name], name
        else:
            assert np.allclose(errors, expected, rtol=1e-9, atol=0.0), name


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_the_search_runner_gives_the_compiled_networks_episodes(scalar):
    """The search runs every candidate on one build whose network tables are set at run
    time, or (a recording network) decides in the callback with the firmware's network
    arithmetic; both must give the episodes of the network compiled in, bit for bit (step
    hashes included), candidates interleaved on the one build."""
    policy, config, task, features = old_policy()
    rng = np.random.default_rng(2)
    candidates = [policy.theta, *(policy.theta + rng.normal(scale=0.3, size=19) for _ in "ab")]
    fast = [SearchRunner("c", scalar)(config, task, MlpPolicy("n", c, features))
            for c in candidates]  # fmt: skip
    assert all(type(f).__name__ == "_SearchEpisodes" for f in fast)
    assert len({id(f.engine.lib) for f in fast}) == 1  # one build for every candidate
    for i in range(3):
        seed = episode_seed(0, Purpose.DECISION_LOG, i)
        for candidate, searched in zip(candidates, fast, strict=True):
            network = MlpPolicy("n", candidate, features)
            expected, expected_hashes = FirmwareRunner("c", scalar)(
                config, task, network
            ).engine.run(seed, hashes=True)
            recording = MlpPolicy("n", candidate, features, record=True)
            results = [searched(seed), SearchRunner("c", scalar)(config, task, recording)(seed)]
            # the tables stay this candidate's until the next one's episode: its step hashes
            _, hashes = searched.engine.run(seed, hashes=True)
            assert np.array_equal(hashes, expected_hashes)
            for result in results:
                assert result.error == expected.error and result.steps == expected.steps
                assert np.array_equal(result.accepted, expected.accepted)
                assert np.array_equal(result.decision_ids, expected.decision_ids)
            # a recording network logs every decision the firmware made, on its features
            assert recording.actions == list(expected.accepted)
            assert len(recording.states) == expected.accepted.size


@pytest.fixture(scope="module")
def knn_runs(tmp_path_factory):
    config = Config().with_overrides(
        **{"learning.episodes": 12, "learning.calibration_episodes": 4, "filter.capacity": 5}
    )
    root = tmp_path_factory.mktemp("knn")
    runner = FirmwareRunner("c", "float")
    train(TrainingSpec(config, "round-trip", 4, 2, root / "knn", runner), quiet=True)
    return root / "knn"


TINY_SEARCH = SearchSettings(generations=2, population=4, episodes=3)


def test_the_search_is_bit_identical_across_jobs(knn_runs, tmp_path):
    runner = SearchRunner("c", "float")
    options = {"search": TINY_SEARCH, "guard_episodes": 4, "runner": runner}
    one = compress(knn_runs, tmp_path / "one", rollouts=6, jobs=1, **options)
    two = compress(knn_runs, tmp_path / "two", rollouts=6, jobs=2, **options)
    assert [p.read_bytes() for p in one] == [p.read_bytes() for p in two]
    record = json.loads(one[0].read_text())
    training = record["training"]
    search = training["search"]
    assert search["evaluations"] == TINY_SEARCH.evaluations == 9
    assert search["settings"]["episodes"] == 3
    assert search["final_error"] <= search["start_error"]
    assert search["best_by_generation"][0] == search["start_error"]
    assert training["weighting"] == "value-gap"
    assert set(training["guard"]) >= {"knn_mean", "distilled", "searched", "episodes"}
    assert training["guard"]["searched"]["verdict"] in ("lost", "tie", "better")
    # the distilled network is kept, exactly, beside the searched one
    distilled = training["distilled_parameters"]
    assert all(float.fromhex(v).hex() == v for v in distilled["b1"])
    assert load_compressed(one[0]).theta.shape == (19,)
