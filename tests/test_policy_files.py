import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lmsel.config import Config
from lmsel.features import FeatureSpec
from lmsel.learning.policy_file import PolicyFileError, load_policy, save_policy, sha256_of
from lmsel.learning.qfunction import KnnQ
from lmsel.tasks import make_task


@pytest.fixture
def run_dir(tmp_path) -> Path:
    rng = np.random.default_rng(0)
    q = KnnQ(4, r_prior=-1.5)
    q.insert(rng.random((200, 4)), rng.random(200) < 0.5, rng.normal(size=200))
    config = Config()
    spec = FeatureSpec.for_scenario(4, config, make_task(config))
    save_policy(tmp_path / "run-00", q, spec, {"task": "single-goal", "seed": 0, "run": 0})
    return tmp_path / "run-00"


def rewrite_manifest(run_dir: Path, **changes) -> None:
    """Change manifest fields and fix its digest, so that only the content is wrong."""
    from lmsel.learning.policy_file import INTEGRITY, manifest_digest

    path = run_dir / "policy.json"
    manifest = json.loads(path.read_text())
    manifest.update(changes)
    manifest[INTEGRITY] = manifest_digest(manifest)
    path.write_text(json.dumps(manifest))


def resave_arrays(run_dir: Path, **changes) -> None:
    """Replace arrays and fix the checksum, so that only the content is wrong."""
    npz = run_dir / "policy.npz"
    with np.load(npz, allow_pickle=False) as data:
        arrays = {name: np.array(data[name]) for name in data.files}
    arrays.update(changes)
    with open(npz, "wb") as handle:
        np.savez(handle, **arrays)
    manifest = json.loads((run_dir / "policy.json").read_text())
    rewrite_manifest(run_dir, arrays={**manifest["arrays"], "sha256": sha256_of(npz)})


def test_round_trip(run_dir):
    loaded = load_policy(run_dir)
    again = load_policy(run_dir / "policy.json")
    states = np.random.default_rng(1).random((20, 4))
    assert np.array_equal(loaded.q.query(states), again.q.query(states))
    assert loaded.features.count == 4 and loaded.q.r_prior == -1.5
    assert loaded.manifest["format_version"] == 2


def poisoned(d: Path, name: str) -> np.ndarray:
    with np.load(d / "policy.npz", allow_pickle=False) as data:
        array = np.array(data[name])
    array.flat[0] = np.nan
    return array


def corrupt_truncated(d):
    npz = d / "policy.npz"
    npz.write_bytes(npz.read_bytes()[:300])


def corrupt_truncated_with_matching_checksum(d):
    corrupt_truncated(d)
    manifest = json.loads((d / "policy.json").read_text())
    rewrite_manifest(d, arrays={**manifest["arrays"], "sha256": sha256_of(d / "policy.npz")})


def corrupt_flipped_byte(d):
    npz = d / "policy.npz"
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 0xFF
    npz.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "corrupt, message",
    [
        (corrupt_truncated, "does not match the SHA-256"),
        (corrupt_truncated_with_matching_checksum, "not a readable .npz"),
        (corrupt_flipped_byte, "does not match the SHA-256"),
        (lambda d: rewrite_manifest(d, format_version=4), "format version 4 is not supported"),
        (lambda d: rewrite_manifest(d, format="something-else"), "not an lmsel k-NN policy"),
        (lambda d: rewrite_manifest(d, radius=float("nan")), "'radius' must be a finite number"),
        (
            lambda d: rewrite_manifest(
                d,
                features={
                    "count": 5,
                    "names": ["d_est", "m", "phi", "d_l", "H"],
                    "low": [0] * 5,
                    "high": [1] * 5,
                },
            ),
            ", 4), expected (n, 5)",
        ),
        (
            lambda d: rewrite_manifest(d, features={"count": 3}),
            "'features.names' must be distinct names",
        ),
        (lambda d: resave_arrays(d, points=poisoned(d, "points")), "hold NaN or Inf"),
        (lambda d: resave_arrays(d, returns=np.zeros(3)), "returns (3,) and actions (200,)"),
        (lambda d: resave_arrays(d, actions=np.full(200, 7)), "actions must be 0 (reject) or 1"),
        (
            lambda d: resave_arrays(d, points=np.array([{"evil": 1}], dtype=object)),
            "not a readable .npz",
        ),
        (lambda d: resave_arrays(d, static_count=np.array(10**6)), "static_count is inconsistent"),
        (lambda d: (d / "policy.json").write_text("{ not json"), "not valid JSON"),
        (lambda d: (d / "policy.npz").unlink(), "array file named by the manifest is missing"),
        (lambda d: (d / "policy.json").unlink(), "no such file"),
    ],
)
def test_bad_policy_files_give_one_line_naming_the_file(run_dir, corrupt, message):
    corrupt(run_dir)
    with pytest.raises(PolicyFileError) as info:
        load_policy(run_dir)
    text = str(info.value)
    assert message in text
    assert str(run_dir) in text and "\n" not in text


def test_bad_policy_in_the_cli_exits_2_without_traceback(run_dir):
    corrupt_flipped_byte(run_dir)
    result = subprocess.run(
        [sys.executable, "-m", "lmsel", "evaluate", "--policy", str(run_dir), "--episodes", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("lmsel: error: ") and "policy.npz" in line


def test_files_are_never_pickle(run_dir):
    with np.load(run_dir / "policy.npz", allow_pickle=False) as data:
        assert all(data[name].dtype != object for name in data.files)
    json.loads((run_dir / "policy.json").read_text())
