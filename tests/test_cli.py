import json
import re
import subprocess
import sys

import pytest

from lmsel.cli import main
from lmsel.config import FEATURE_SETS, TASKS
from lmsel.engines import ENGINES, SCALARS
from lmsel.selectors.registry import HEURISTICS


def run_cli(*args):
    """Run the installed entry point in a subprocess, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "lmsel", *args], capture_output=True, text=True, timeout=300
    )


def test_evaluate_json(capsys):
    assert (
        main(["evaluate", "--policy", "m-first", "--episodes", "3", "--seed", "4", "--json"]) == 0
    )
    record = json.loads(capsys.readouterr().out)
    assert record["policy"] == "m-first" and record["episodes"] == 3 and record["seed"] == 4
    assert len(record["ci95"]) == 2 and record["failures"] == 0


def test_one_episode_has_no_spread_and_says_so(capsys):
    argv = ["evaluate", "--policy", "m-first", "--episodes", "1", "--landmarks", "20"]
    assert main([*argv, "--capacity", "3"]) == 0
    out = capsys.readouterr().out
    assert "1 episode," in out and "nan" not in out
    assert out.splitlines()[-1].split()[3:5] == ["n/a", "n/a"]  # std and CI
    assert main([*argv, "--capacity", "3", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["std"] is None and record["ci95"] == [None, None]


def test_evaluate_several_policies_gives_paired_tests(capsys, tmp_path):
    out = tmp_path / "r.json"
    code = main(
        ["evaluate", "--policy", "none,equidistant", "--episodes", "3", "--json", "--out", str(out)]
    )
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    assert json.loads(out.read_text()) == printed
    assert [r["policy"] for r in printed["results"]] == ["none", "equidistant"]
    assert printed["tests"][0]["test"] == "paired t-test"


def test_a_policy_path_with_a_comma_is_one_policy(capsys, tmp_path):
    """--policy split every value at its commas, so runs/lr=0.1,k=50.json was two names."""
    import shutil

    from lmsel.cli.common import shipped

    policy = tmp_path / "lr=0.1,k=50.json"
    shutil.copy(shipped("reference_policy.json"), policy)
    argv = ["evaluate", "--episodes", "2", "--landmarks", "20", "--capacity", "3", "--json"]
    assert main([*argv, "--policy", str(policy), "--policy", "m-first,none"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert [r["policy"] for r in record["results"]] == ["lr=0.1,k=50.json", "m-first", "none"]


def test_simulate_writes_a_png_that_records_config_seed_and_version(tmp_path):
    from PIL import Image

    picture = tmp_path / "ep.png"
    code = main(
        [
            "simulate",
            "--task",
            "round-trip",
            "--policy",
            "equidistant",
            "--seed",
            "2",
            "--plot",
            str(picture),
        ]
    )
    assert code == 0
    info = Image.open(picture).info
    assert json.loads(info["config"])["task"]["name"] == "round-trip"
    assert info["seed"] == "2" and info["version"]


def test_simulate_of_a_training_of_several_runs_says_which_it_plays(tmp_path, capsys):
    toml = tmp_path / "tiny.toml"
    toml.write_text("[learning]\nepisodes = 2\ncalibration_episodes = 2\n")
    sizes = ["--landmarks", "12", "--capacity", "3", "--config", str(toml)]
    out = tmp_path / "t"
    assert main(["train", *sizes, "--runs", "2", "--quiet", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["simulate", *sizes, "--policy", str(out)]) == 0
    assert "/ run-00 (the first of 2 runs; name a run's folder" in capsys.readouterr().out
    assert main(["simulate", *sizes, "--policy", str(out / "run-01")]) == 0
    assert "/ run-01: error" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["evaluate", "--policy", "m-first", "--capacity", "0"], "filter.capacity: must be >= 1"),
        (["evaluate", "--policy", "m-first", "--capacity", "80"], "filter.capacity: must be <="),
        (["evaluate", "--policy", "telepathy"], "unknown policy 'telepathy'"),
        (["evaluate", "--policy", "none", "--config", "/nonexistent.toml"], "no such config file"),
        (["evaluate", "--policy", "none", "--episodes", "0"], "must be a positive integer"),
        (["simulate", "--seed", "-3"], "must be a non-negative integer"),
        (
            ["export", "--target", "rust", "--out", "/tmp/lmsel-no"],
            "unknown target 'rust' (known: c)",
        ),
        (["train", "--features", "3", "--out", "/tmp/lmsel-no"], "--features"),
    ],
)
def test_user_mistakes_give_one_line_and_exit_2(args, message):
    result = run_cli(*args)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_a_bad_config_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensor]\nrange_noise = -1.0\n")
    result = run_cli("evaluate", "--policy", "none", "--config", str(bad))
    assert result.returncode == 2
    assert (
        result.stderr.strip() == f"lmsel: error: {bad}: sensor.range_noise: must be > 0, got -1.0"
    )


def test_a_failed_run_leaves_an_existing_output_untouched(tmp_path):
    out = tmp_path / "keep.json"
    out.write_text('{"precious": true}\n')
    result = run_cli(
        "evaluate", "--policy", "m-first,nonsense", "--episodes", "2", "--out", str(out)
    )
    assert result.returncode == 2
    assert out.read_text() == '{"precious": true}\n'
    assert list(tmp_path.iterdir()) == [out]  # no temporary file left behind


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    from lmsel.io import atomic_write

    target = tmp_path / "x.txt"
    target.write_text("old")

    def explode(tmp):
        tmp.write_text("half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        atomic_write(target, explode)
    assert target.read_text() == "old" and list(tmp_path.iterdir()) == [target]


def _help(capsys, command: str) -> str:
    """``lmsel COMMAND --help`` as one line: wrapped lines joined, hyphen breaks mended."""
    with pytest.raises(SystemExit) as exit_info:
        main([command, "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    return re.sub(r"\s+", " ", re.sub(r"-\n\s+", "-", text))


def _option_help(text: str, option: str) -> str:
    """The help paragraph of one option (its choices and text), from a _help() text."""
    options = text.split(" options: ", 1)[1]
    return options.split(f" {option} ", 1)[1].split(" --", 1)[0]


# Which registries each command's help names; a name added to one must show up by itself.
REGISTRIES = {
    "evaluate": {"--policy": HEURISTICS, "--engine": ENGINES, "--scalar": SCALARS, "--task": TASKS},
    "train": {
        "--features": FEATURE_SETS,
        "--engine": ENGINES,
        "--scalar": SCALARS,
        "--task": TASKS,
    },
    "simulate": {"--policy": HEURISTICS, "--task": TASKS},
    "realdata": {"--policy": HEURISTICS},
}


@pytest.mark.parametrize("command", sorted(REGISTRIES))
def test_help_lists_every_registered_name(capsys, command):
    text = _help(capsys, command)
    for option, registry in REGISTRIES[command].items():
        listed = set(re.findall(r"[\w-]+", _option_help(text, option)))
        missing = [name for name in registry if str(name) not in listed]
        assert not missing, f"lmsel {command} --help: {option} does not list {missing}"


def test_a_value_wider_than_its_column_keeps_a_space_before_the_next():
    from lmsel.cli.output import Column, row

    columns = (Column("policy", "<6"), Column("M", ">3"), Column("mean", ">8", ".3f"))
    assert row(columns, ("m-first", 100, 12345678.25)) == "m-first 100 12345678.250"
    assert row(columns, ("a", 5, 1.0)) == "a       5   1.000"  # narrow values as before


def test_verify_says_when_no_decision_compared_the_selector(capsys):
    """With one landmark the episodes rarely sight it; verify's bit-identical verdict then
    never reached the selector, and it says so exactly when that happened."""
    argv = ["verify", "--landmarks", "1", "--capacity", "1", "--episodes", "2"]
    assert main([*argv, "--forget-episodes", "1"]) == 0
    out = capsys.readouterr().out
    decisions = int(re.search(r"steps, (\d+) decisions", out).group(1))
    assert ("the selector was not compared" in out) == (decisions == 0)
