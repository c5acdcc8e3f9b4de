"""The hindsight oracle (issue 15): the scripted replay it is built on, the fortified rollout
never worse than its base on any episode, the same bits on the exact and c engines, and its
one-line errors."""

import numpy as np
import pytest

from lmsel.cli import main
from lmsel.evaluation.evaluate import evaluate
from lmsel.native.engine import FirmwareRunner
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors import MFirstSelector
from lmsel.selectors.heuristics import EquidistantSelector
from lmsel.selectors.oracle import HindsightOracle, ScriptedSelector
from lmsel.tasks import episode_function, make_task


def small(config):
    return config.with_overrides(**{"world.n_landmarks": 20, "filter.capacity": 3})


def seeds(count):
    return [episode_seed(7, Purpose.EVALUATION, i) for i in range(count)]


def test_an_empty_script_is_the_base_and_a_script_overrides_the_first_answers(config):
    config = small(config)
    task = make_task(config, "single-goal")
    scripted = ScriptedSelector(MFirstSelector())
    episode = episode_function(config, task, scripted)
    base = episode_function(config, task, MFirstSelector())
    seed = seeds(1)[0]
    assert episode(seed).error == base(seed).error
    scripted.script = (False, False)
    result = episode(seed)
    assert list(result.accepted[:2]) == [False, False]
    assert result.accepted[2:].all()  # then M-first again
    assert result.n_integrated == config.filter.capacity


@pytest.mark.parametrize("base", [MFirstSelector, EquidistantSelector])
def test_the_oracle_is_never_worse_than_its_base_on_its_own_episode(config, base):
    config = small(config)
    task = make_task(config, "single-goal")
    oracle = HindsightOracle(base()).own_episodes(config, task)
    plain = episode_function(config, task, base())
    improved = 0
    for seed in seeds(6):
        mine, theirs = oracle(seed), plain(seed)
        assert mine.error <= theirs.error
        improved += mine.error < theirs.error
    assert improved > 0  # hindsight found something: the test can tell an oracle from its base
    assert oracle.episodes_run > 6  # one per decision besides the base's


def test_the_oracle_takes_the_same_bits_on_the_exact_and_c_engines(config):
    config = small(config)
    task = make_task(config, "single-goal")
    results = []
    for engine in ("exact", "c"):
        oracle = HindsightOracle(MFirstSelector())
        run = episode_function(config, task, oracle, FirmwareRunner(engine, "double"))
        results.append([run(seed) for seed in seeds(2)])
    for a, b in zip(*results, strict=True):
        assert a.error == b.error
        assert np.array_equal(a.accepted, b.accepted)


def test_oracle_over_a_base_is_a_policy_name(config):
    config = small(config)
    group = evaluate(config, "single-goal", "oracle", 3, seed=7)
    base = evaluate(config, "single-goal", "m-first", 3, seed=7)
    assert group.label == "oracle" and not group.learned
    assert (group.members[0].errors <= base.members[0].errors).all()


@pytest.mark.parametrize(
    ("policy", "engine", "message"),
    [
        ("oracle:bse=m-first", "numpy", "the oracle takes base=POLICY"),
        ("oracle:base=", "numpy", "the oracle takes base=POLICY"),
        ("oracle:base=oracle", "numpy", "cannot be an oracle"),
        ("oracle:base=equidistant", "c", "base must be m-first or a k-NN policy"),
        ("oracle:base=evict-oldest:stale=4", "numpy", "a base that evicts landmarks"),
    ],
)
def test_bad_oracle_policies_are_one_line_errors(policy, engine, message, capsys):
    code = main(["evaluate", "--policy", policy, "--episodes", "1", "--engine", engine])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err
