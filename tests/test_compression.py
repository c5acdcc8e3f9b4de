import json
import subprocess
import sys

import numpy as np
import pytest
from terminal import stderr_on_a_terminal

from lmsel.cli import main
from lmsel.compression.compress import compress
from lmsel.compression.mlp_policy import CompressedPolicyError, load_compressed
from lmsel.compression.network import forward
from lmsel.compression.search import SearchSettings
from lmsel.compression.weighting import UNIFORM
from lmsel.config import Config
from lmsel.learning.training import TrainingSpec, train


@pytest.fixture(scope="module")
def compressed(tmp_path_factory):
    config = Config().with_overrides(
        **{"learning.episodes": 15, "learning.calibration_episodes": 4}
    )
    root = tmp_path_factory.mktemp("c")
    train(TrainingSpec(config, "single-goal", 3, 2, root / "knn"), quiet=True)
    paths = compress(root / "knn", root / "mlp", rollouts=12, jobs=1, **TINY)
    return root, paths


# The distillation alone, with the paper's uniform weights: the search and the guard run
# numpy-engine episodes here, so they are tested on the c engine (test_compression_search).
TINY = {"search": SearchSettings(generations=0), "guard_episodes": 0, "weighting": UNIFORM}


def test_compress_writes_one_exact_file_per_run(compressed):
    _, paths = compressed
    assert [p.name for p in paths] == ["run-00.json", "run-01.json"]
    record = json.loads(paths[0].read_text())
    assert record["architecture"]["parameters"] == 19
    assert record["features"]["count"] == 4 and record["threshold"] == 0.5
    assert record["source"]["manifest"]["run"] == 0
    policy = load_compressed(paths[0])
    # float.hex is exact: the text gives back the very same doubles
    hexes = [float.fromhex(v) for row in record["parameters"]["w1"] for v in row]
    assert np.array_equal(policy.theta[:12], hexes)
    training = record["training"]
    assert training["algorithm"] == "iRprop+" and training["decisions"] > 0
    assert 0.0 <= training["train_accuracy"] <= 1.0
    assert "agreement_with_ours" in training["cross_check"] or "skipped" in training["cross_check"]


def test_compress_shows_its_episodes_on_a_terminal_and_writes_the_same(compressed, tmp_path):
    """The bar counts every episode compress runs (decision logs, search candidates, the
    guard's three policies), from both workers; the files equal a quiet compression's."""
    root, _ = compressed
    budget = ("--rollouts", "4", "--search-generations", "1", "--search-episodes", "2")
    command = [sys.executable, "-m", "lmsel", "compress", str(root / "knn"), *budget]
    command += ["--guard-episodes", "3"]
    status, text = stderr_on_a_terminal([*command, "--out", str(tmp_path / "a"), "--jobs", "2"])
    assert status == 0, text
    total = 2 * (4 + (1 + SearchSettings().population) * 2 + 3 * 3)
    assert "compress: 100%" in text and f"{total}/{total}" in text, text
    done = subprocess.run([*command, "--out", str(tmp_path / "b"), "--quiet"], capture_output=True)
    assert done.returncode == 0 and done.stderr == b""
    for name in ("run-00.json", "run-01.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_an_interrupted_compress_leaves_no_file(compressed, tmp_path, monkeypatch):
    """Files appear together at the end (io.staged_folder): a compress stopped after its
    first run (here a KeyboardInterrupt in the second; SIGTERM is handled like it) leaves no
    run-00.json that a later --policy would read as a one-run policy, and no hidden folder."""
    import lmsel.compression.compress as module

    real = module.compress_run

    def stopping(run_dir, out_path, *args, **kwargs):
        if run_dir.name == "run-01":
            raise KeyboardInterrupt
        return real(run_dir, out_path, *args, **kwargs)

    monkeypatch.setattr(module, "compress_run", stopping)
    out = tmp_path / "mlp"
    with pytest.raises(KeyboardInterrupt):
        compress(compressed[0] / "knn", out, rollouts=12, jobs=1, **TINY)
    assert not out.exists()
    out.mkdir()  # a folder the user made stays, empty
    with pytest.raises(KeyboardInterrupt):
        compress(compressed[0] / "knn", out, rollouts=12, jobs=1, **TINY)
    assert out.is_dir() and not list(out.iterdir())


def test_compression_is_deterministic(compressed, tmp_path):
    root, paths = compressed
    again = compress(root / "knn" / "run-00", tmp_path, rollouts=12, **TINY)
    assert (
        json.loads(again[0].read_text())["parameters"]
        == json.loads(paths[0].read_text())["parameters"]
    )


def test_a_compressed_policy_is_a_selector(compressed, capsys):
    root, paths = compressed
    assert (
        main(["evaluate", "--policy", f"{paths[0]},{root / 'mlp'}", "--episodes", "3", "--json"])
        == 0
    )
    single, directory = json.loads(capsys.readouterr().out)["results"]
    assert single["kind"] == "learned" and single["runs"] == 1
    assert directory["runs"] == 2 and len(directory["per_run"]) == 2


def tamper(path, edit):
    record = json.loads(path.read_text())
    edit(record)
    path.write_text(json.dumps(record))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda r: r["parameters"]["w1"][0].__setitem__(0, float("nan").hex()), "NaN or Inf"),
        (lambda r: r["parameters"]["b1"].__setitem__(1, 0.25), "must be float.hex strings"),
        (lambda r: r["parameters"]["w2"].__setitem__(0, "0xnope"), "is not a float.hex number"),
        (lambda r: r["parameters"].__setitem__("w1", [["0x1p0"] * 4] * 2), "w1 must be 3 rows"),
        (lambda r: r.__setitem__("format_version", 7), "format version 7 is not supported"),
        (lambda r: r.__setitem__("format", "onnx"), "not an lmsel compressed policy"),
        (lambda r: r["features"].__setitem__("count", 3), "'features.count' must be 4"),
    ],
)
def test_bad_compressed_files_are_refused_in_one_line(compressed, tmp_path, edit, message):
    _, paths = compressed
    bad = tmp_path / "run-00.json"
    bad.write_text(paths[0].read_text())
    tamper(bad, edit)
    with pytest.raises(CompressedPolicyError) as info:
        load_compressed(bad)
    assert message in str(info.value) and str(bad) in str(info.value)


def test_malformed_json_exits_2_in_the_cli(tmp_path):
    bad = tmp_path / "policy.json"
    bad.write_text('{"format": "lmsel-mlp-policy", ')
    result = subprocess.run(
        [sys.executable, "-m", "lmsel", "evaluate", "--policy", str(bad), "--episodes", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "not valid JSON" in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_the_selector_accepts_exactly_when_the_output_reaches_one_half(compressed):
    from lmsel.compression.mlp_policy import MlpPolicy
    from lmsel.features import FeatureSpec
    from lmsel.seeding import Purpose, episode_seed
    from lmsel.tasks import make_task, run_episode

    _, paths = compressed
    policy = load_compressed(paths[0])
    config = Config()
    task = make_task(config)
    selector = MlpPolicy("p", policy.theta, FeatureSpec.for_scenario(4, config, task), record=True)
    states, actions = [], []
    for i in range(5):
        run_episode(config, task, selector, episode_seed(0, Purpose.CALIBRATION, i))
        states += selector.states
        actions += selector.actions
    y = forward(policy.theta, np.array(states))
    assert ((0 < y) & (y < 1)).all()
    assert np.array_equal(np.array(actions), y >= 0.5)


def test_the_compress_command(compressed, tmp_path, capsys):
    root, _ = compressed
    assert (
        main(
            [
                *("compress", str(root / "knn"), "--out", str(tmp_path / "out")),
                *("--rollouts", "4", "--search-generations", "1", "--search-episodes", "2"),
                *("--guard-episodes", "3"),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert printed.count("decisions, value-gap weights, accuracy") == 2
    assert "guard: 3 decision-log episodes per run" in printed
    table = printed[printed.index("searched - k-NN") :].splitlines()
    assert [line.split()[0] for line in table[1:3]] == ["run-00", "run-01"]
    assert table[3].startswith("the network lost in ") and table[3].endswith("of 2 run(s)")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["run-00.json", "run-01.json"]
    assert main(["compress", str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    assert "no trained runs" in capsys.readouterr().err
