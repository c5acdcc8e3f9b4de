"""lmsel export against its target: the policy's training config, the generated types' sizes,
the sensor-id map."""

from dataclasses import replace

import pytest
from replay_check import run_replay

from lmsel.cli import main
from lmsel.config import Config
from lmsel.native.request import spec_from_request, with_id_map


def _export(tmp_path, capsys, *options):
    out = tmp_path / "fw"
    status = main(["export", "--out", str(out), *options])
    return status, capsys.readouterr().err.strip(), out


@pytest.mark.parametrize(
    ("toml", "options", "field"),
    [
        ("", ["--capacity", "8"], "filter.capacity = 10"),
        ("", ["--landmarks", "40"], "world.n_landmarks = 50"),
        ("", ["--task", "round-trip"], "task.name = 'single-goal'"),
        ("[robot]\ndt = 0.05\n", [], "robot.dt = 0.5"),
        ("[sensor]\nfov = 1.5707963267948966\n", [], "sensor.fov = 6.28"),
    ],
)
def test_a_policy_trained_for_another_target_is_refused_naming_the_field(
    tmp_path, capsys, toml, options, field
):
    if toml:
        config = tmp_path / "target.toml"
        config.write_text(toml)
        options = [*options, "--config", str(config)]
    status, err, out = _export(tmp_path, capsys, *options)
    assert status == 2 and err.count("\n") == 0, err
    assert err.startswith("lmsel: error: --policy ") and field in err
    assert "lmsel train " in err and "lmsel compress " in err and "--allow-mismatch" in err
    assert not out.exists()
    status, err, out = _export(tmp_path, capsys, *options, "--allow-mismatch")
    assert status == 0 and (out / "lmsel.c").exists()


@pytest.mark.parametrize(
    "overrides",
    [{}, {"world.goal": (40.0, 15.0)}, {"world.goal": (30.0, 20.0), "task.name": "round-trip"}],
)
def test_the_firmware_normalises_features_as_evaluate_does_on_every_target(overrides):
    """The bounds of an exported policy are those `lmsel evaluate` gives the same file in the
    same scenario (selector_of), on its own target and on one --allow-mismatch lets through
    (d_est's bound scales with the route): what was evaluated is what the robot runs."""
    from lmsel.compression.mlp_policy import load_compressed, selector_of
    from lmsel.native.request import reference_policy_path
    from lmsel.tasks import make_task

    config = Config().with_overrides(**overrides)
    spec = spec_from_request(config, None, "double")
    evaluated = selector_of("p", load_compressed(reference_policy_path()), config,
                            make_task(config)).features  # fmt: skip
    assert (spec.features.names, spec.features.low, spec.features.high) == (
        evaluated.names,
        evaluated.low,
        evaluated.high,
    )
    trained = load_compressed(reference_policy_path()).features
    assert (spec.features.high != trained.high) == bool(overrides)  # the test has a contrast


@pytest.mark.parametrize(
    "toml",
    [
        "[filter]\ninitial_position_std = 1e-20\n",
        "[filter]\ninitial_heading_std = 1e-20\n",
        "[robot]\nturn_noise = 0.0\n",
    ],
)
def test_tiny_initial_and_process_noise_still_export(tmp_path, capsys, toml):
    """Only the observation variances must be normal numbers in the scalar type: a subnormal
    initial variance or no process noise filters (the refusal once took them too)."""
    config = tmp_path / "target.toml"
    config.write_text(toml)
    status, err, out = _export(tmp_path, capsys, "--config", str(config), "--allow-mismatch")
    assert status == 0 and (out / "lmsel.c").exists(), err


@pytest.mark.parametrize("prefix", ["pthreadless", "posix2", "inet6x", "atomics", "motor"])
def test_prefixes_beside_the_reserved_beginnings_are_free(prefix):
    """pthread_, posix_, inet6_ and atomic_ are reserved beginnings; a prefix that only
    shares their letters gives no reserved name (its names begin PREFIX_)."""
    from lmsel.codegen.generate import check_prefix

    assert check_prefix(prefix) == prefix


def test_a_policy_for_another_sensor_range_is_refused_even_with_allow_mismatch(tmp_path, capsys):
    """d_l is normalised by the sensor's reach: the firmware cannot compute the policy's d_l."""
    config = tmp_path / "target.toml"
    config.write_text("[sensor]\nmax_range = 6.0\n")
    for extra in ([], ["--allow-mismatch"]):
        status, err, _ = _export(tmp_path, capsys, "--config", str(config), *extra)
        assert status == 2 and err.count("\n") == 0 and "d_l" in err, err


def test_the_shipped_policies_match_their_targets(tmp_path, capsys):
    assert _export(tmp_path, capsys)[0] == 0
    real = ["--config", "lmsel/data/mrclam.toml", "--policy", "lmsel/data/mrclam_policy.json"]
    status, err, _ = _export(tmp_path, capsys, *real, "--task", "round-trip", "--capacity", "5")
    assert status == 0, err


def test_sizes_beyond_the_limits_are_refused_in_one_line(tmp_path, capsys):
    """From the command line the configuration's limits (N, M <= 1,000) refuse first."""
    for options in (["--landmarks", "40000"], ["--landmarks", "30000", "--capacity", "20000"]):
        status, err, out = _export(tmp_path, capsys, *options, "--allow-mismatch")
        assert status == 2 and err.count("\n") == 0 and "world.n_landmarks" in err, err
        assert not out.exists()


@pytest.mark.parametrize(
    ("sizes", "words"),
    [
        ({"n_landmarks": 40000}, "int16_t"),
        ({"n_landmarks": 40000, "capacity": 20000}, "int16_t"),
        ({"n_landmarks": 30000, "capacity": 20000}, "at most M = 16383"),
    ],
)
def test_sizes_the_generated_types_cannot_hold_are_refused(sizes, words):
    """Behind the limits, the spec refuses what the C's types cannot hold (were the limits
    raised): a configuration built past validation, as only code can."""
    from dataclasses import replace

    from lmsel.exact.spec import ExportError, firmware_spec
    from lmsel.features import FeatureSpec
    from lmsel.tasks import make_task

    config = Config()
    world = replace(config.world, n_landmarks=sizes["n_landmarks"])
    filt = replace(config.filter, capacity=sizes.get("capacity", config.filter.capacity))
    config = replace(config, world=world, filter=filt)
    task = make_task(config)
    with pytest.raises(ExportError, match=words):
        firmware_spec(config, task, FeatureSpec.for_scenario(4, config, task))


def test_the_id_map_maps_sensor_ids_to_landmark_indices_in_c_and_model(tmp_path, capsys):
    from lmsel.exact.firmware import FirmwareModel
    from lmsel.native.firmware import CFirmware

    ids = [1000 - 7 * i for i in range(50)]  # descending, far from 0..N-1
    path = tmp_path / "ids.txt"
    path.write_text("\n".join(map(str, ids)))
    spec = with_id_map(spec_from_request(Config(), None, "float"), str(path))
    model, c = FirmwareModel(spec), CFirmware(spec)
    probes = [*ids, -1, 0, 49, 999, 1001, 2**31 - 1, -(2**31)]
    for sensor_id in probes:
        expected = ids.index(sensor_id) if sensor_id in ids else -1
        assert model.landmark_index(sensor_id) == expected
        assert c.lib.lmsel_landmark_index(sensor_id) == expected
    plain = spec_from_request(Config(), None, "float")
    assert CFirmware(plain).lib.lmsel_landmark_index(49) == 49
    assert CFirmware(plain).lib.lmsel_landmark_index(50) == -1
    for bad, words in [
        ("1 2 3", "3 sensor ids"),
        ("1 x", "'x' is not an integer"),
        ("1 " * 50, "distinct"),
    ]:
        path.write_text(bad)
        status, err, _ = _export(tmp_path, capsys, "--id-map", str(path))
        assert status == 2 and err.count("\n") == 0 and words in err, err


def test_an_id_map_keeps_the_replacement_network(tmp_path):
    """with_id_map rebuilds the spec: everything but the map must be the request's."""
    from importlib import resources

    policy = str(resources.files("lmsel.data") / "replacing_policy.json")
    config = replace(Config(), filter=replace(Config().filter, capacity=5))
    spec = spec_from_request(config, policy, "float")
    path = tmp_path / "ids.txt"
    path.write_text(" ".join(str(1000 + i) for i in range(config.world.n_landmarks)))
    mapped = with_id_map(spec, str(path))
    assert spec.replacement is not None and mapped.replacement == spec.replacement
    assert (mapped.theta, mapped.features, mapped.heuristic) == (
        spec.theta,
        spec.features,
        spec.heuristic,
    )
    assert mapped.id_map == tuple(range(1000, 1000 + config.world.n_landmarks))


def test_a_second_export_removes_what_the_first_wrote_and_it_does_not(tmp_path, capsys):
    """Exported with --with-check, then again with another prefix and no check: the first
    one's lmsel.* sources and check/ would stay beside the new ones, and the new
    CMakeLists.txt built the stale check against the new prefix (the link failed). Only the
    files the earlier export's manifest names go; a file of the user's stays."""
    status, err, out = _export(tmp_path, capsys, "--with-check", "--selector", "m-first")
    assert status == 0, err
    (out / "notes.txt").write_text("mine")
    (out / "examples" / "mine.c").write_text("/* mine */")
    status, err, _ = _export(tmp_path, capsys, "--selector", "m-first", "--prefix", "left_wheel")
    assert status == 0, err
    names = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()}
    assert "left_wheel.h" in names and "CMakeLists.txt" in names
    assert not any(name.startswith(("lmsel", "check/", "arduino/lmsel/")) for name in names)
    assert not (out / "check").exists()
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "examples" / "mine.c").read_text() == "/* mine */"


def test_with_check_adds_a_replay_that_runs_bit_identical_on_the_host(tmp_path, capsys):
    status, err, out = _export(tmp_path, capsys, "--with-check", "--capacity", "10")
    assert status == 0, err
    check = out / "check"
    assert {p.name for p in check.iterdir()} == {"replay.c", "golden_vectors.h", "golden_vectors.c"}
    assert "## Check the bits on your own board" in (out / "README.md").read_text()
    binary = tmp_path / "replay"
    result = run_replay(out, binary)
    assert result.returncode == 0 and "bit-identical" in result.stdout, result.stdout
    status, _, plain = _export(tmp_path / "plain", capsys)
    assert not (plain / "check").exists()
    assert "Check the bits" not in (plain / "README.md").read_text()


def test_two_prefixed_exports_link_into_one_image_and_a_unity_build_sees_no_private_macro(
    tmp_path, capsys
):
    import subprocess

    for prefix, extra in (("left", ["--with-check"]), ("right", ["--capacity", "5"])):
        status, err, _ = _export(tmp_path / prefix, capsys, "--prefix", prefix,
                                 "--allow-mismatch", *extra)  # fmt: skip
        assert status == 0, err
    left, right = tmp_path / "left" / "fw", tmp_path / "right" / "fw"
    assert (left / "left.h").exists() and not (left / "lmsel.h").exists()
    main_c = tmp_path / "main.c"
    main_c.write_text(
        '#include "left.h"\n#include "right.h"\n'
        "static left_state a;\nstatic right_state b;\n"
        "int main(void)\n{\n"
        "    return (left_init(&a) == LEFT_OK && right_init(&b) == RIGHT_OK\n"
        "            && LEFT_CAPACITY == 10 && RIGHT_CAPACITY == 5) ? 0 : 1;\n}\n"
    )
    unity = tmp_path / "unity.c"  # lmsel.c included with code that has its own T, ZERO, PIDX
    unity.write_text(
        '#include "left.c"\ntypedef int T;\nstatic const T ZERO = 0;\n'
        "static int PIDX(int i) { return i + ZERO; }\nint unity_probe(void) { return PIDX(1); }\n"
    )
    strict = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", f"-I{left}", f"-I{right}"]
    binary = tmp_path / "both"
    subprocess.run(["gcc", *strict, str(main_c), str(unity), str(right / "right.c"), "-lm",
                    "-o", str(binary)], check=True)  # fmt: skip
    assert subprocess.run([str(binary)]).returncode == 0
    check = left / "check"  # the prefixed export's own check still replays
    replay = tmp_path / "replay"
    subprocess.run(["gcc", *strict, f"-I{check}", str(check / "replay.c"),
                    str(check / "golden_vectors.c"), str(left / "left.c"), "-lm", "-o",
                    str(replay)], check=True)  # fmt: skip
    assert "bit-identical" in subprocess.run([str(replay)], capture_output=True, text=True).stdout
    status, err, _ = _export(tmp_path / "bad", capsys, "--prefix", "Bad-Name")
    assert status == 2 and err.startswith("lmsel: error: --prefix") and err.count("\n") == 0


def test_a_sigterm_while_an_export_writes_leaves_the_new_tree_whole(tmp_path, monkeypatch):
    """SIGTERM arriving while the files are written (here: at the third) waits until the
    tree and its manifest are written: before, an export over an earlier one was left with
    6 of 11 fingerprinted files the old firmware's. The command still exits 143."""
    import json
    import os
    import signal

    import lmsel.io as generate_io

    out = tmp_path / "fw"
    assert main(["export", "--out", str(out)]) == 0
    old = (out / "lmsel.h").read_text()
    real, count = generate_io.text_writer, []

    def writer_that_signals(text):
        write = real(text)

        def counted(tmp):
            count.append(tmp)
            if len(count) == 3:
                os.kill(os.getpid(), signal.SIGTERM)
            write(tmp)

        return counted

    monkeypatch.setattr(generate_io, "text_writer", writer_that_signals)
    assert main(["export", "--selector", "m-first", "--out", str(out)]) == 143
    assert (out / "lmsel.h").read_text() != old and len(count) > 3
    monkeypatch.setattr(generate_io, "text_writer", real)
    assert main(["export", "--selector", "m-first", "--out", str(tmp_path / "whole")]) == 0
    listed = json.loads((out / ".lmsel-export.json").read_text())["files"]
    assert len(listed) == len(count) - 1  # every file, then the manifest
    for name in listed:
        assert (out / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name


def test_the_learning_settings_make_no_other_firmware_but_the_features_do():
    """The generated code reads no learning setting: a training's episodes, k or epsilon gave
    every new --episodes its own fingerprint, and so its own compile (~3 s) before the first
    episode. The feature set, which the firmware computes, still tells firmwares apart."""
    from lmsel.exact.spec import firmware_spec
    from lmsel.features import FeatureSpec
    from lmsel.native.build import cdef
    from lmsel.tasks import make_task

    def spec(**overrides):
        config = Config().with_overrides(**overrides)
        task = make_task(config)
        features = FeatureSpec.for_scenario(config.learning.features, config, task)
        return firmware_spec(config, task, features, None, "float")

    base = spec()
    trained = spec(**{"learning.episodes": 23, "learning.k": 70, "learning.epsilon": 0.5})
    assert trained.fingerprint() == base.fingerprint()
    assert cdef(trained) == cdef(base)
    other = spec(**{"learning.features": 2})
    assert other.fingerprint() != base.fingerprint()
