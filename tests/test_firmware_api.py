"""The robot-driven API: accessors equal to the model, and the exported example, built as C and
as C++, warning-free, running to exit status 0."""

import shutil
import subprocess

import numpy as np
import pytest
from lmsel.codegen.generate import write

from lmsel.config import Config
from lmsel.exact.firmware import FirmwareModel
from lmsel.native.firmware import CFirmware
from lmsel.native.request import spec_from_request

STRICT = ["-Wall", "-Wextra", "-Wpedantic", "-Wdouble-promotion", "-Wfloat-conversion",
          "-Wshadow", "-Werror", "-O1"]  # fmt: skip


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_the_accessors_read_what_the_model_reads(scalar):
    spec = spec_from_request(Config(), None, scalar)
    model, c = FirmwareModel(spec), CFirmware(spec)
    ffi, lib = c.ffi, c.lib
    for engine in (model, c):
        assert engine.init_at(3.0, 4.0, 0.5) == 0
    rng = np.random.default_rng(3)
    for call in range(12):
        for engine in (model, c):
            assert engine.predict(0.5, 0.1, 0.05 + 0.01 * call) == 0
        ids = sorted(rng.choice(spec.n_ids, size=4, replace=False).tolist())
        ranges, bearings = rng.uniform(1, 10, 4), rng.uniform(-3, 3, 4)
        for engine in (model, c):
            assert engine.observe(ids, ranges, bearings, (20.0, 4.0), True).status == 0
    pose, cov = ffi.new("lmsel_scalar[3]"), ffi.new("lmsel_scalar[3][3]")
    assert lib.lmsel_pose(c.state, pose) == 0 and lib.lmsel_pose_covariance(c.state, cov) == 0
    dtype = spec.numerics.dtype
    assert np.array(list(pose), dtype=dtype).tobytes() == model.pose().tobytes()
    got = np.array([list(row) for row in cov], dtype=dtype)
    assert got.tobytes() == model.pose_covariance().tobytes() and (got == got.T).all()
    ids, xy = ffi.new("int32_t[]", spec.capacity), ffi.new("lmsel_scalar[][2]", spec.capacity)
    count = lib.lmsel_landmarks(c.state, ids, xy)
    want_ids, want_xy = model.landmarks()
    assert count == len(want_ids) > 0 and list(ids)[:count] == want_ids
    assert np.array([list(xy[i]) for i in range(count)], dtype=dtype).tobytes() == (
        want_xy.tobytes()
    )
    assert lib.lmsel_landmarks(c.state, ffi.NULL, ffi.NULL) == count
    assert lib.lmsel_pose(ffi.NULL, pose) == 1


def test_the_exported_example_builds_as_c_and_cxx_and_runs(tmp_path):
    if not shutil.which("g++"):
        pytest.skip("no g++")
    spec = spec_from_request(Config(), None, "float")
    write(spec, tmp_path, package=True)
    robot, library = tmp_path / "examples" / "robot.c", tmp_path / "lmsel.c"
    objects = tmp_path / "lmsel.o"
    subprocess.run(["gcc", "-std=c99", *STRICT, "-c", str(library), "-o", str(objects)], check=True)
    for compiler, language in (("gcc", ["-std=c99"]), ("g++", ["-std=c++11", "-x", "c++"])):
        binary = tmp_path / f"robot-{compiler}"
        subprocess.run(
            [compiler, *language, *STRICT, f"-I{tmp_path}", str(robot), "-x", "none",
             str(objects), "-lm", "-o", str(binary)],
            check=True,
        )  # fmt: skip
        result = subprocess.run([str(binary)], capture_output=True, text=True)
        assert result.returncode == 0, result.stdout
        assert "0 failed calls" in result.stdout and "landmarks of 10" in result.stdout


@pytest.mark.parametrize(
    "overrides",
    [{}, {"sensor.range_noise": 1e-4, "sensor.bearing_noise": 1e-4}],
    ids=["default", "precise-sensor"],
)
def test_a_float_build_with_the_landmark_walk_holds_a_long_run(tmp_path, overrides):
    """The float example failed with ERR_DIVERGED from period 133,690 of its circle on the
    default configuration (double: never in 10^6), and from period 98 with a 0.1 mm range
    noise: the map became more certain than float can hold. filter.landmark_noise = 1e-4
    m/sqrt(s) bounds that; 150,000 periods (2 hours at 20 Hz) then run without a failed
    call, and stay within 0.1 m of the truth."""
    config = Config().with_overrides(**overrides, **{"filter.landmark_noise": 1e-4})
    write(spec_from_request(config, None, "float"), tmp_path, package=True)
    robot = (tmp_path / "examples" / "robot.c").read_text()
    assert "#define PERIODS 1200\n" in robot
    long_run = tmp_path / "robot_long.c"
    long_run.write_text(robot.replace("#define PERIODS 1200\n", "#define PERIODS 150000\n"))
    binary = tmp_path / "robot_long"
    subprocess.run(["gcc", "-std=c99", "-O2", f"-I{tmp_path}", str(long_run),
                    str(tmp_path / "lmsel.c"), "-lm", "-o", str(binary)], check=True)  # fmt: skip
    result = subprocess.run([str(binary)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and "0 failed calls" in result.stdout, result.stdout
    worst = float(result.stdout.split("worst error ")[1].split()[0])
    assert worst < 0.1, result.stdout


def test_an_exception_in_a_python_decision_is_raised_after_the_call_not_swallowed(capfd):
    """cffi prints an exception raised in a callback and returns 0: a Ctrl-C or SIGTERM that
    arrived in a Python decision on the c engine (the oracle over a k-NN, the gym) was a
    45-line traceback, and the command went on to exit 0. The exception is now raised once
    the C returns, and the C is told to reject until then, without calling back again."""
    import numpy as np

    from lmsel.native.engine import FusedEngine

    spec = spec_from_request(Config(), None, "float")
    calls = []

    def interrupted(landmark, features, *uniforms):
        calls.append(landmark)
        raise KeyboardInterrupt

    firmware = CFirmware(spec, decide=interrupted)
    with pytest.raises(KeyboardInterrupt):
        firmware.step([3, 4, 5], [2.0, 3.0, 4.0], [0.1, 0.2, 0.3])
    assert len(calls) == 1 and firmware.pending is None
    calls.clear()
    engine = FusedEngine(spec, decide=interrupted)
    with pytest.raises(KeyboardInterrupt):  # the whole episode in C: raised when it returns
        engine.run(np.random.SeedSequence(0))
    assert len(calls) == 1
    assert "Exception ignored" not in capfd.readouterr().err
