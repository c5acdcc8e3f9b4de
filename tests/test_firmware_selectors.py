"""The firmware's heuristic selectors: the C against its twins in lmsel.exact.selectors, built
in (export --selector) and ready-made (lmsel_decide_heuristic), and the heuristics on the
exact and c engines."""

import numpy as np
import pytest
from replay_check import run_replay

from lmsel.cli import main
from lmsel.config import Config
from lmsel.exact.firmware import FirmwareModel
from lmsel.exact.selectors import (
    HEURISTIC_KINDS,
    FirmwareHeuristic,
    HeuristicSelector,
    SelectorKind,
    splitmix64,
)
from lmsel.exact.spec import heuristic_spec
from lmsel.native.build import build
from lmsel.native.engine import FirmwareRunner
from lmsel.native.request import spec_from_request
from lmsel.native.verify import verify
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors.registry import build_selector, effective_config
from lmsel.tasks import make_task, run_episode

SMALL = {"world.n_landmarks": 20, "filter.capacity": 5}


def _spec(name: str, scalar: str, probability: float = 0.4, **overrides):
    config = Config().with_overrides(**overrides)
    task = make_task(config)
    spacing = task.first_leg_length / config.filter.capacity
    heuristic = FirmwareHeuristic(name, spacing, probability, seed=2026)
    return heuristic_spec(config, task, heuristic, scalar, built_in=True)


def test_splitmix64_is_the_published_generator():
    # Vigna's splitmix64 from state 0: the first outputs every implementation reproduces
    state, first = splitmix64(0)
    _, second = splitmix64(state)
    assert (first, second) == (0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4)


@pytest.mark.parametrize("scalar", ["float", "double"])
@pytest.mark.parametrize("name", ["none", "m-first", "equidistant", "random"])
def test_a_built_in_heuristic_runs_in_lock_step_with_the_model(name, scalar):
    """Every step's outputs and state bytes (the generator's included), then the compiled
    episode loop's decisions and state hashes: verify() raises on the first difference."""
    report = verify(_spec(name, scalar), episodes=2, seed=3)
    accepted, decisions = report.accepted, report.decisions
    assert decisions > 0
    expected = {"none": accepted == 0, "m-first": accepted == 2 * 10}
    assert expected.get(name, 0 < accepted < decisions)


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_the_ready_made_selector_draws_and_decides_as_its_twin(scalar):
    """lmsel_selector_init + lmsel_decide_heuristic on a network build, every kind, against
    HeuristicSelector over a changing state: the generator's stream and each decision."""
    native = build(spec_from_request(Config(), None, scalar))
    ffi, lib = native.ffi, native.lib
    state = ffi.new("lmsel_state *")
    lib.lmsel_init(state)
    model = FirmwareModel(native.spec)
    num = native.spec.numerics
    decide = ffi.addressof(lib, "lmsel_decide_heuristic")
    features = ffi.new("lmsel_scalar[]", native.spec.feature_count)
    rng = np.random.default_rng(5)
    for kind in HEURISTIC_KINDS:
        selector = ffi.new("lmsel_selector *")
        spacing, probability, seed = 4.4, 0.3, int(rng.integers(2**63))
        assert lib.lmsel_selector_init(selector, int(kind), state, spacing, probability, seed) == 0
        twin = HeuristicSelector(kind, model, spacing, probability, seed)
        for call in range(400):
            travelled, landmarks = num.T(rng.uniform(0, 50)), int(rng.integers(0, 11))
            state.travelled, state.n_landmarks = float(travelled), landmarks
            model.travelled, model.n_landmarks = travelled, landmarks
            got = decide(selector, call % 50, features)
            assert bool(got) == twin.decide(call % 50), (kind, call)
            assert selector.rng == twin.rng
    # the per-landmark coins replace the generator
    coins = np.random.default_rng(6).random(50)
    selector = ffi.new("lmsel_selector *")
    lib.lmsel_selector_init(selector, int(SelectorKind.RANDOM), state, 1.0, 0.5, 9)
    selector.coins = ffi.cast("double *", ffi.from_buffer(coins))
    twin = HeuristicSelector(SelectorKind.RANDOM, model, 1.0, 0.5, 9, coins=coins)
    answers = [bool(decide(selector, j, features)) for j in range(50)]
    assert answers == [twin.decide(j) for j in range(50)] == list(num.T(coins) < num.T(0.5))
    assert selector.rng == 9  # untouched
    assert lib.lmsel_selector_init(selector, int(SelectorKind.NETWORK), state, 1.0, 0.5, 9) != 0
    assert lib.lmsel_selector_init(selector, 2, ffi.NULL, 1.0, 0.5, 9) != 0


@pytest.mark.parametrize("scalar", ["float", "double"])
@pytest.mark.parametrize("name", ["none", "all", "m-first", "equidistant", "random"])
def test_heuristics_give_bit_identical_episodes_on_the_exact_and_c_engines(name, scalar):
    config = Config().with_overrides(**SMALL)
    selector = build_selector(name, config, "single-goal", 0)
    config = effective_config(selector, config)
    task = make_task(config)
    exact = FirmwareRunner("exact", scalar)(config, task, selector)
    compiled = FirmwareRunner("c", scalar)(config, task, selector)
    for index in range(2):
        seed = episode_seed(0, Purpose.EVALUATION, index)
        a, b = exact(seed), compiled(seed)
        assert (a.steps, a.error.hex()) == (b.steps, b.error.hex())
        assert a.decision_ids.tolist() == b.decision_ids.tolist()
        assert a.accepted.tolist() == b.accepted.tolist()
        assert a.returns.tobytes() == b.returns.tobytes()
        if scalar == "double":  # the same coins and rules as the research engine
            n = run_episode(config, task, selector, seed)
            assert a.decision_ids.tolist() == n.decision_ids.tolist()
            assert a.accepted.tolist() == n.accepted.tolist()


def test_a_heuristic_firmware_exports_verifies_and_replays_on_the_host(tmp_path, capsys):
    out = tmp_path / "fw"
    assert main(["export", "--selector", "random", "--random-seed", "11", "--with-check",
                 "--out", str(out)]) == 0  # fmt: skip
    assert "selector random" in capsys.readouterr().out
    config_h = (out / "lmsel_config.h").read_text()
    assert "#define LMSEL_SELECTOR LMSEL_SELECTOR_RANDOM" in config_h
    assert "#define LMSEL_RANDOM_SEED 0x000000000000000bull" in config_h
    assert "#define LMSEL_HAS_NETWORK 0" in config_h
    binary = tmp_path / "replay"
    result = run_replay(out, binary)
    assert result.returncode == 0 and "bit-identical" in result.stdout, result.stdout
    golden = tmp_path / "golden.c"
    assert main(["verify", "--selector", "equidistant", "--scalar", "double", "--episodes", "2",
                 "--golden", str(golden)]) == 0  # fmt: skip
    assert "bit-identical: 2 episodes" in capsys.readouterr().out and golden.exists()


def test_all_is_m_first_with_the_capacity_raised_to_n(tmp_path, capsys):
    out = tmp_path / "fw"
    assert main(["export", "--selector", "all", "--landmarks", "20", "--out", str(out)]) == 0
    config_h = (out / "lmsel_config.h").read_text()
    assert "#define LMSEL_CAPACITY 20" in config_h
    assert "#define LMSEL_SELECTOR LMSEL_SELECTOR_M_FIRST" in config_h


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--selector", "information-gain"], "--selector 'information-gain': the firmware ships"),
        (["--selector", "m-first", "--policy", "p.json"], "builds in one selector"),
        (["--random-seed", "4"], "--random-seed: only applies with --selector random"),
        (["--selector", "none", "--random-seed", "4"], "--random-seed: only applies"),
    ],
)
def test_bad_selector_choices_are_one_line_errors(tmp_path, capsys, arguments, message):
    for command in (["export", "--out", str(tmp_path / "fw")], ["verify", "--episodes", "1"]):
        assert main([*command, *arguments]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
