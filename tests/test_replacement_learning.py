"""The learned replacing policy (issue 17, item 2): its decisions, its training (deterministic,
resumable), its policy file (format version 3) and the commands that take it."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_policy_files import resave_arrays, rewrite_manifest

from lmsel.cli import main
from lmsel.config import Config
from lmsel.features import REPLACEMENT_FEATURES, FeatureSpec
from lmsel.learning import training
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.policy_file import PolicyFileError, load_policy
from lmsel.learning.qfunction import KnnQ
from lmsel.learning.replacing_policy import (
    EVICT_PROBABILITY,
    ReplacingKnnPolicy,
    farthest_behind,
)
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors.replacement import behind_of
from lmsel.tasks import make_task, run_episode
from lmsel.tasks.selection import Evict

CAPACITY = 3  # a filter that fills early, so that most decisions are replacement decisions


def _config(**extra) -> Config:
    return Config().with_overrides(
        **{"filter.capacity": CAPACITY, "learning.replacement": "behind",
           "learning.calibration_episodes": 5, **extra}
    )  # fmt: skip


class _Spy(ReplacingKnnPolicy):
    """Notes what each decision saw: full or not, and the candidate it would evict."""

    def decide(self, context):
        full = context.estimator.is_full
        candidate = farthest_behind(context) if full else None
        answer = super().decide(context)
        self.seen.append((full, candidate, answer, context.uniforms[2]))
        return answer

    def reset(self, info):
        super().reset(info)
        self.seen = []


def _policy(config, task, q_replace=None, cls=ReplacingKnnPolicy, record=False):
    features = FeatureSpec.for_scenario(4, config, task)
    replace = FeatureSpec.for_scenario(REPLACEMENT_FEATURES, config, task)
    q_replace = KnnQ(4, r_prior=-1.0) if q_replace is None else q_replace
    return cls("learned", KnnQ(4, r_prior=-1.0), features, 20.0, q_replace, replace,
               record=record)  # fmt: skip


def test_free_slots_are_the_accept_only_policy_and_a_full_filter_asks_the_second_q():
    config = _config()
    task = make_task(config, "single-goal")
    spy = _policy(config, task, cls=_Spy, record=True)
    seed = episode_seed(3, Purpose.EVALUATION, 0)
    result = run_episode(config, task, spy, seed)
    full = [s for s in spy.seen if s[0]]
    assert full and len(full) < len(spy.seen)
    # an empty replacement Q ties everywhere: eq. 14's fair coin evicts farthest_behind's
    for _, candidate, answer, chi_2 in full:
        assert answer == (Evict(candidate) if chi_2 < EVICT_PROBABILITY else False)
    assert result.n_evicted == sum(isinstance(s[2], Evict) for s in spy.seen)
    assert spy.replacing == [s[0] for s in spy.seen]
    assert len(spy.replace_states) == len(full) and len(spy.states) == len(spy.seen) - len(full)
    # until the filter is full, the same decisions as the accept-only policy of the same Q
    plain = KnnPolicy("plain", spy.q, spy.features, 20.0)
    answers = []
    plain_decide = plain.decide
    plain.decide = lambda c: answers.append(plain_decide(c)) or answers[-1]
    run_episode(config, task, plain, seed)
    first = [s[2] for s in spy.seen[: len(spy.seen) - len(full)]]
    assert answers[: len(first)] == first


def test_the_candidate_is_the_one_farthest_behind_which_b_max_reports():
    config = _config()
    task = make_task(config, "single-goal")
    policy = _policy(config, task)
    seen = []
    original = policy.decide

    def decide(context):
        if context.estimator.is_full:
            behind = behind_of(context)
            seen.append((farthest_behind(context), context.estimator.slot_ids[np.argmax(behind)],
                         policy.replace_features.raw(context)[-1], behind.max()))  # fmt: skip
        return original(context)

    policy.decide = decide
    run_episode(config, task, policy, episode_seed(3, Purpose.EVALUATION, 1))
    assert seen
    for candidate, farthest, b_max, most in seen:
        assert candidate == farthest and b_max == most


def test_learn_sends_each_kind_of_decision_to_its_own_q_with_its_own_returns():
    config = _config()
    task = make_task(config, "single-goal")
    policy = _policy(config, task, record=True)
    result = run_episode(config, task, policy, episode_seed(3, Purpose.TRAINING, 0))
    policy.learn(result.returns)
    replacing = np.array(policy.replacing)
    assert policy.q.total == (~replacing).sum() and policy.q_replace.total == replacing.sum()
    arrays = policy.q_replace.to_arrays()
    assert np.array_equal(arrays["returns"], result.returns[replacing])
    assert np.array_equal(
        arrays["actions"], np.array(policy.replace_actions, dtype=arrays["actions"].dtype)
    )


def _train(out: Path, episodes: int = 12, resume: bool = False, **extra) -> Path:
    config = _config(**{"learning.episodes": episodes, **extra})
    spec = training.TrainingSpec(config, "single-goal", 5, 1, out)
    return training.train(spec, resume=resume, quiet=True)[0]


def test_training_is_deterministic_and_writes_a_version_3_policy(tmp_path):
    first, second = _train(tmp_path / "a"), _train(tmp_path / "b")
    for name in ("policy.npz", "training_errors.npy"):
        assert (first.parent / name).read_bytes() == (second.parent / name).read_bytes()
    loaded = load_policy(first)
    manifest = loaded.manifest
    assert manifest["format_version"] == 3
    assert manifest["replacement"]["proposer"] == "behind"
    assert manifest["replacement"]["features"]["names"] == list(REPLACEMENT_FEATURES)
    assert loaded.replacement is not None and loaded.replacement.q.total > 0
    assert sum(manifest["replacement"]["points"].values()) == loaded.replacement.q.total


def test_an_accept_only_training_still_writes_version_2(tmp_path):
    path = _train(tmp_path / "a", episodes=3, **{"learning.replacement": "none"})
    loaded = load_policy(path)
    assert loaded.manifest["format_version"] == 2 and loaded.replacement is None
    assert "replacement" not in loaded.manifest


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    return _train(tmp_path_factory.mktemp("replacing") / "train", episodes=12).parent


def test_evaluate_resolves_it_as_a_replacing_policy_that_evicts(trained, tmp_path, capsys):
    out = tmp_path / "evaluation.json"
    assert main(["evaluate", "--capacity", str(CAPACITY), "--policy", f"{trained},m-first",
                 "--episodes", "2", "--out", str(out)]) == 0  # fmt: skip
    results = {r["policy"]: r for r in json.loads(out.read_text())["results"]}
    assert results["m-first"]["mean_evicted"] == 0.0
    evicted = results[trained.name]["mean_evicted"]
    assert evicted > 0  # reported in the table too, for the replacing policy only
    printed = capsys.readouterr().out
    assert f"replacements {trained.name}: {evicted:.2f} landmarks evicted per episode" in printed
    assert "replacements m-first" not in printed
    from lmsel.evaluation.policies import resolve

    config = _config()
    selector = resolve(str(trained), config, "single-goal", 0).members[0][1]
    assert isinstance(selector, ReplacingKnnPolicy) and selector.epsilon == 0.0
    task = make_task(config, "single-goal")
    results = [run_episode(config, task, selector, episode_seed(0, Purpose.EVALUATION, i))
               for i in range(4)]  # fmt: skip
    assert sum(r.n_evicted for r in results) > 0


def test_the_firmware_engines_refuse_it_in_one_line(trained, capsys):
    argv = ["evaluate", "--engine", "c", "--episodes", "1", "--capacity", str(CAPACITY),
            "--policy", str(trained)]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "replaces landmarks" in err


@pytest.fixture(scope="module")
def compressed(trained) -> Path:
    out = trained.parent / "net"
    assert main(["compress", str(trained.parent), "--out", str(out), "--engine", "numpy",
                 "--rollouts", "3", "--search-generations", "1", "--search-episodes", "2",
                 "--guard-episodes", "2"]) == 0  # fmt: skip
    return out / "run-00.json"


def test_compression_gives_two_networks_that_replace(compressed, trained, capsys):
    from lmsel.compression.mlp_policy import ReplacingMlpPolicy, load_compressed
    from lmsel.evaluation.policies import resolve

    policy = load_compressed(compressed)
    assert policy.manifest["format_version"] == 2
    assert policy.theta.shape == (19,) and policy.replacement.theta.shape == (19,)
    assert policy.replacement.features.names == REPLACEMENT_FEATURES
    training = policy.manifest["training"]
    assert training["replacement"]["decisions"] > 0
    assert training["search"]["evaluations"] > 1 and "guard" in training
    config = _config()
    selector = resolve(str(compressed), config, "single-goal", 0).members[0][1]
    assert isinstance(selector, ReplacingMlpPolicy)
    task = make_task(config, "single-goal")
    assert any(run_episode(config, task, selector, episode_seed(0, Purpose.EVALUATION, i))
               .n_evicted for i in range(4))  # fmt: skip


def test_the_compressed_form_exports_verifies_and_runs_on_every_engine(
    compressed, tmp_path, capsys
):
    """Its two networks go into the firmware: exported with the replacement built in, the
    model and the C agree byte for byte (lmsel verify), and the exact and c engines give the
    numpy engine's decisions and evictions, the c engine the exact engine's bits."""
    from lmsel.evaluation.policies import resolve
    from lmsel.native.engine import FirmwareRunner
    from lmsel.tasks import episode_function

    out = tmp_path / "fw"
    assert main(["export", "--target", "c", "--policy", str(compressed), "--capacity",
                 str(CAPACITY), "--allow-mismatch", "--out", str(out)]) == 0  # fmt: skip
    assert "#define LMSEL_REPLACES 1" in (out / "lmsel_config.h").read_text()
    assert "evicted_id[LMSEL_N_IDS]" in (out / "lmsel.h").read_text()
    capsys.readouterr()
    assert main(["verify", "--policy", str(compressed), "--capacity", str(CAPACITY),
                 "--episodes", "3", "--forget-episodes", "1"]) == 0  # fmt: skip
    config = _config()
    task = make_task(config, "single-goal")
    selector = resolve(str(compressed), config, "single-goal", 0).members[0][1]
    functions = {
        "numpy": episode_function(config, task, selector),
        **{engine: episode_function(config, task, selector, FirmwareRunner(engine, "double"))
           for engine in ("exact", "c")},
    }  # fmt: skip
    evicted = 0
    for i in range(4):
        seed = episode_seed(0, Purpose.EVALUATION, i)
        numpy_run, exact, c = (functions[name](seed) for name in ("numpy", "exact", "c"))
        assert c.error == exact.error and c.n_evicted == exact.n_evicted
        assert c.decision_ids.tolist() == exact.decision_ids.tolist()
        assert exact.decision_ids.tolist() == numpy_run.decision_ids.tolist()
        assert exact.accepted.tolist() == numpy_run.accepted.tolist()
        assert exact.n_evicted == numpy_run.n_evicted
        assert exact.n_integrated == numpy_run.n_integrated
        assert exact.error == pytest.approx(numpy_run.error, rel=1e-9)
        evicted += exact.n_evicted
    assert evicted > 0


def test_compress_refuses_a_replacing_policy_on_the_firmware_engines(trained, tmp_path, capsys):
    argv = ["compress", str(trained.parent), "--out", str(tmp_path / "c"), "--rollouts", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "compressed on the numpy engine" in err
    assert not (tmp_path / "c").exists()  # refused before --out is made


def test_a_compress_refused_while_running_leaves_no_empty_out(trained, tmp_path, monkeypatch):
    from lmsel.compression import compress as module
    from lmsel.errors import UserError

    def no_decision(*args, **kwargs):
        raise UserError("the policy made no decision")

    monkeypatch.setattr(module, "compress_run", no_decision)
    out = tmp_path / "new"
    with pytest.raises(UserError):
        module.compress(trained.parent, out, rollouts=1)
    assert not out.exists()
    kept = tmp_path / "kept"  # a folder the user made is the user's, even empty
    kept.mkdir()
    with pytest.raises(UserError):
        module.compress(trained.parent, kept, rollouts=1)
    assert kept.is_dir()


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda r: r.update(format_version=1), "'replacement' needs format version 2"),
        (lambda r: r["replacement"].update(proposer="ahead"), "replacement.proposer"),
        (lambda r: r["replacement"]["parameters"].update(b2="0.5"), "replacement.b2"),
        (lambda r: r["replacement"].pop("features"), "'replacement' must be a table"),
    ],
)
def test_a_damaged_compressed_replacing_policy_is_one_line(compressed, tmp_path, edit, message):
    from lmsel.compression.mlp_policy import CompressedPolicyError, load_compressed

    record = json.loads(compressed.read_text())
    edit(record)
    path = tmp_path / "run-00.json"
    path.write_text(json.dumps(record))
    with pytest.raises(CompressedPolicyError, match=message):
        load_compressed(path)


def test_train_refuses_replacement_on_the_firmwares_engines(tmp_path, capsys):
    # (on logs it learns on the numpy engine: tests/test_log_training.py)
    assert main(["train", "--replacement", "behind", "--engine", "c", "--episodes", "1",
                 "--runs", "1", "--out", str(tmp_path / "t")]) == 2  # fmt: skip
    assert "numpy engine only" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


def _copy(trained: Path, tmp_path: Path) -> Path:
    import shutil

    shutil.copytree(trained, tmp_path / "run-00")
    return tmp_path / "run-00"


@pytest.mark.parametrize(
    "corrupt, message",
    [
        (lambda d: rewrite_manifest(d, format_version=2), "needs format version 3"),
        (lambda d: rewrite_manifest(d, replacement={"proposer": "oldest"}), "must be a table"),
        (lambda d: rewrite_manifest(d, replacement={**_table(d), "proposer": "ahead"}),
         "replacement.proposer' must be one of behind"),
        (lambda d: rewrite_manifest(d, replacement={**_table(d), "points": {"reject": 1}}),
         "replacement.points"),
        (lambda d: resave_arrays(d, replace_actions=np.full(_size(d), 2)), "replace_actions"),
        (lambda d: resave_arrays(d, replace_points=np.zeros((_size(d), 3))), "replace_points"),
    ],
)  # fmt: skip
def test_a_damaged_replacing_policy_is_one_line(trained, tmp_path, corrupt, message):
    run = _copy(trained, tmp_path)
    corrupt(run)
    with pytest.raises(PolicyFileError, match=message):
        load_policy(run)


def _table(run: Path) -> dict:
    return json.loads((run / "policy.json").read_text())["replacement"]


def _size(run: Path) -> int:
    return sum(_table(run)["points"].values())


def test_an_accept_only_file_that_claims_a_replacing_training_is_refused(trained, tmp_path):
    run = _copy(trained, tmp_path)
    manifest = json.loads((run / "policy.json").read_text())
    del manifest["replacement"]
    (run / "policy.json").write_text(json.dumps(manifest))
    rewrite_manifest(run, format_version=2)
    with pytest.raises(PolicyFileError, match="learned replacement, but the file holds no"):
        load_policy(run)


def test_sigkill_and_resume_on_the_command_line_is_bit_identical(tmp_path):
    args = ["train", "--replacement", "behind", "--capacity", str(CAPACITY), "--episodes", "30",
            "--runs", "1", "--seed", "2", "--checkpoint-every", "4", "--quiet"]  # fmt: skip
    whole = tmp_path / "whole"
    assert main([*args, "--out", str(whole)]) == 0
    cut = tmp_path / "cut"
    command = [sys.executable, "-m", "lmsel", *args, "--out", str(cut)]
    process = subprocess.Popen(command)
    checkpoint = cut / "run-00" / "checkpoint.npz"
    deadline = time.monotonic() + 120
    while not checkpoint.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    if process.poll() is None:
        process.send_signal(signal.SIGKILL)
    process.wait()
    assert checkpoint.exists() and not (cut / "run-00" / "policy.json").exists()
    assert main([*args, "--out", str(cut), "--resume"]) == 0
    for name in ("policy.npz", "training_errors.npy"):
        assert (cut / "run-00" / name).read_bytes() == (whole / "run-00" / name).read_bytes()
