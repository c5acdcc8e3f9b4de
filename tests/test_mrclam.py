"""The MRCLAM loader, on an excerpt cut from the real logs (scripts/cut_mrclam_excerpt.py)."""

import gzip
import itertools
import shutil
from pathlib import Path

import numpy as np
import pytest

from lmsel.world.mrclam import DataError, load_robot, load_run

EXCERPT = Path(__file__).parent / "data" / "mrclam-excerpt"
FULL = Path(__file__).parent.parent.parent / "shared" / "data" / "mrclam" / "Dataset7"


def raw_rows(name: str) -> list[list[str]]:
    path = EXCERPT / name
    text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
    return [line.split() for line in text.splitlines() if line and not line.startswith("#")]


def barcode_map() -> dict[str, int]:
    return {barcode: int(subject) for subject, barcode in raw_rows("Barcodes.dat")}


def test_barcodes_become_landmark_identities_and_the_rest_is_counted():
    log = load_robot(EXCERPT, 3)
    mapping = barcode_map()
    rows = raw_rows("Robot3_Measurement.dat.gz")
    subjects = [mapping.get(row[1]) for row in rows]
    assert log.dropped["unknown_barcodes"] == sum(s is None for s in subjects) > 0
    assert log.dropped["robot_sightings"] == sum(s is not None and s <= 5 for s in subjects) > 0
    kept = [(row, s) for row, s in zip(rows, subjects, strict=True) if s is not None and s > 5]
    assert len(log.times) == len(kept)
    for i, (row, subject) in enumerate(kept):
        assert log.subjects[log.landmark_ids[i]] == subject
        assert (log.times[i], log.ranges[i], log.bearings[i]) == tuple(
            map(float, (row[0], row[2], row[3]))
        )
    assert set(log.landmark_ids.tolist()) <= set(range(15))


def test_duplicate_odometry_times_are_dropped_and_counted():
    log = load_robot(EXCERPT, 3)
    times = [float(row[0]) for row in raw_rows("Robot3_Odometry.dat.gz")]
    duplicates = sum(b == a for a, b in itertools.pairwise(times))
    assert log.dropped["duplicate_odometry_times"] == duplicates > 0
    assert len(log.odometry) == len(times) - duplicates
    assert (np.diff(log.odometry[:, 0]) > 0).all()


def test_ground_truth_is_interpolated_along_the_shorter_arc():
    log = load_robot(EXCERPT, 3)
    gt = log.groundtruth
    at_samples = log.pose_at(gt[:, 0])
    assert np.allclose(at_samples[:, :2], gt[:, 1:3], rtol=0, atol=1e-12)
    assert np.allclose(np.cos(at_samples[:, 2] - gt[:, 3]), 1.0)
    middle = log.pose_at(0.5 * (gt[:-1, 0] + gt[1:, 0]))
    step = np.angle(np.exp(1j * (gt[1:, 3] - gt[:-1, 3])))
    offset = np.angle(np.exp(1j * (middle[:, 2] - gt[:-1, 3])))
    # the midpoint of two epoch times is itself rounded (~1e-7 s), hence the tolerance
    assert np.allclose(offset, 0.5 * step, atol=1e-6)
    assert np.all((middle[:, 2] >= -np.pi) & (middle[:, 2] < np.pi))


def test_plain_and_gzip_files_read_alike(tmp_path):
    shutil.copytree(EXCERPT, tmp_path / "run")
    packed = tmp_path / "run" / "Robot3_Measurement.dat.gz"
    (tmp_path / "run" / "Robot3_Measurement.dat").write_bytes(gzip.decompress(packed.read_bytes()))
    packed.unlink()
    a, b = load_robot(EXCERPT, 3), load_robot(tmp_path / "run", 3)
    assert np.array_equal(a.times, b.times) and np.array_equal(a.landmark_ids, b.landmark_ids)


def test_a_plain_file_beside_its_gzip_is_read_only_if_it_is_the_same_log(tmp_path):
    """gunzip -k leaves X.dat beside X.dat.gz: the same bytes load; a plain file that is
    another log (cut short here) is refused naming both, not read in silence."""
    shutil.copytree(EXCERPT, tmp_path / "run")
    packed = tmp_path / "run" / "Robot3_Odometry.dat.gz"
    plain = tmp_path / "run" / "Robot3_Odometry.dat"
    unpacked = gzip.decompress(packed.read_bytes())
    plain.write_bytes(unpacked)
    assert np.array_equal(load_robot(tmp_path / "run", 3).times, load_robot(EXCERPT, 3).times)
    for other in (unpacked[: len(unpacked) // 2], unpacked + b"\n", b""):
        plain.write_bytes(other)
        with pytest.raises(DataError, match=r"Robot3_Odometry\.dat and Robot3_Odometry\.dat\.gz"):
            load_robot(tmp_path / "run", 3)


def test_a_comment_may_hold_any_bytes(tmp_path):
    """A comment is dropped, so a name with an accent in a header (or after a row) is no
    reason to refuse the file; before, any byte beyond ASCII did."""
    edited = _corrupt(tmp_path, "Robot3_Measurement.dat.gz",
                      lambda t: "# recorded by Jos\u00e9 \u2013 UTIAS\n" + t.replace(
                          "\n", " # caf\u00e9\n", 3))  # fmt: skip
    a, b = load_robot(EXCERPT, 3), load_robot(edited, 3)
    assert np.array_equal(a.times, b.times) and np.array_equal(a.landmark_ids, b.landmark_ids)


def _corrupt(tmp_path: Path, name: str, edit) -> Path:
    run = tmp_path / "run"
    shutil.copytree(EXCERPT, run)
    path = run / name
    text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
    text = edit(text)
    if path.suffix == ".gz":
        path.write_bytes(gzip.compress(text.encode()))
    else:
        path.write_text(text)
    return run


@pytest.mark.parametrize(
    ("name", "edit", "message"),
    [
        ("Robot3_Measurement.dat.gz", lambda t: t + "1248446240.000 61 abc 0.1\n", "malformed"),
        ("Robot3_Odometry.dat.gz", lambda t: t + "1 2\n", "malformed"),
        ("Robot3_Groundtruth.dat.gz", lambda t: t + "1 2 3 nan\n", "non-finite"),
        ("Robot3_Odometry.dat.gz", lambda t: t + "1000 0 0\n", "time goes backwards"),
        ("Barcodes.dat", lambda t: t + "21 5\n", "listed twice"),
    ],
)
def test_a_bad_file_is_one_line_naming_it(tmp_path, name, edit, message):
    run = _corrupt(tmp_path, name, edit)
    with pytest.raises(DataError) as error:
        load_robot(run, 3)
    text = str(error.value)
    assert name in text and message in text and "\n" not in text


def test_a_missing_file_is_named(tmp_path):
    run = tmp_path / "run"
    shutil.copytree(EXCERPT, run)
    (run / "Robot3_Groundtruth.dat.gz").unlink()
    with pytest.raises(DataError, match=r"Robot3_Groundtruth\.dat: no such file"):
        load_robot(run, 3)
    with pytest.raises(DataError, match="no RobotN_Odometry"):
        load_run(tmp_path)


@pytest.mark.skipif(not FULL.is_dir(), reason="the full Dataset 7 is not on this machine")
def test_the_full_run_matches_its_published_counts():
    """The counts the dataset's README publishes (landmark obs, robot obs, unknown barcodes)."""
    published = {1: (2578, 650, 0), 2: (3818, 700, 0), 3: (4425, 965, 9), 4: (1822, 555, 0),
                 5: (3424, 1336, 0)}  # fmt: skip
    for log in load_run(FULL):
        landmark, robots, unknown = published[log.robot]
        assert len(log.times) == landmark
        assert log.dropped["robot_sightings"] == robots
        assert log.dropped["unknown_barcodes"] == unknown
