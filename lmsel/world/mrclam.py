"""The UTIAS MRCLAM logs as the streams the filter consumes: odometry, observations, truth.

One run folder holds ``Barcodes.dat``, ``Landmark_Groundtruth.dat`` and, per robot N,
``RobotN_Odometry.dat``, ``RobotN_Measurement.dat`` and ``RobotN_Groundtruth.dat`` (each
plain or ``.gz``; four ``#`` header lines; whitespace-separated columns). What the loader
does, and why:

* The measurement file's header says "Subject #" for column 2, but it holds the *barcode*;
  the run's own ``Barcodes.dat`` maps barcodes to subjects (the mapping differs between runs).
* Subjects 1-5 are the robots: sightings of another robot are dropped and counted, and so are
  barcodes that ``Barcodes.dat`` does not know (clutter). The 15 landmarks (subjects 6-20)
  become identities 0-14 in subject order.
* Odometry rows with a timestamp equal to the previous row's are dropped and counted (the
  first reading is kept); rows out of time order are an error, since the files are logs.
* Several measurements may share a timestamp (one camera frame): they stay together, in file
  order.
* Ground truth is interpolated linearly in x and y and along the unwrapped heading, so that
  a pose can be read at any measurement or odometry time.

A missing, unreadable or malformed file raises :class:`DataError` naming the file and, where
one is to blame, the data row (one line, exit 2 in the CLI). Beyond the format, values are
held to what a log of this kind can hold (:data:`BOUNDS`): identities and barcodes are whole
numbers; ranges are > 0; bearings lie in [-pi, pi]; odometry speeds and ground-truth
coordinates are within physical bounds; times are seconds (not ns or us) and odometry and
ground truth have no gap of more than a minute; a file with no data row (header only, or empty) is
refused, since a run without odometry, landmarks or measurements has nothing to replay.
"""

from __future__ import annotations

import gzip
import io
import math
import os
import stat
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lmsel.errors import UserError
from lmsel.io import check_folder, describe_mode

ROBOTS = range(1, 6)
FIRST_LANDMARK_SUBJECT = 6

# What a value of an MRCLAM-like log may be (the UTIAS robots move at < 0.1 m/s and turn at
# < 0.6 rad/s; their camera sees 1-9 m; the arena is ~ 10 m across).
BOUNDS = {
    "speed": 5.0,  # |v| m/s
    "turn_rate": 10.0,  # |omega| rad/s
    "range": 100.0,  # m, 0 < range <= this
    "bearing": math.pi,  # |bearing| rad
    "position": 1e4,  # |x|, |y| m, ground truth and landmarks
    "heading": 4.0 * math.pi,  # |theta| rad
    "identity": 2**31 - 1,  # subjects and barcodes: int32, as the firmware's id map
    # |t| s: Unix seconds until the year 5138. Beyond it a double's step exceeds 15 us, and
    # times in ns or us (1e15-1e18) are the wrong unit; at 1e18 a 20 s step no longer moves
    # the clock, so a replay cut into segments never ended.
    "time": 1e11,
    # s without odometry or ground truth (Dataset 7: at most 1.4 s and 0.32 s): the robot's
    # motion, or the truth the error is measured against, is unknown in between. Measurements
    # may pause longer (170 s there): nothing is in view.
    "gap": 60.0,
}


class DataError(UserError):
    """A dataset file is missing, unreadable or malformed."""


def _find(folder: Path, stem: str) -> Path:
    """The file ``stem`` of ``folder``, or else its ``stem.gz``. A name that is there but no
    regular file (a folder, a FIFO, /dev/zero) is refused as what it is, not as missing."""
    for name in (stem, stem + ".gz"):
        path = folder / name
        try:
            mode = os.stat(path).st_mode
        except FileNotFoundError:
            if os.path.islink(path):
                raise DataError(f"{path}: is a broken link") from None
            continue
        except OSError as exc:
            raise DataError(f"{path}: cannot read it ({exc.strerror})") from None
        if not stat.S_ISREG(mode):
            raise DataError(f"{path}: {describe_mode(mode)}, expected a data file")
        if name == stem and os.path.lexists(folder / (stem + ".gz")):
            _same_as_gzip(path, folder / (stem + ".gz"))
        return path
    raise DataError(f"{folder / stem}: no such file (nor {stem}.gz)")


def _same_as_gzip(plain: Path, packed: Path) -> None:
    """Both ``X.dat`` and ``X.dat.gz``: the plain one is read, which is right only if it is
    the other unpacked (``gunzip -k`` leaves both); two different logs of one name are
    refused, naming both, rather than one of them read in silence."""
    import gzip
    import zlib

    differ = DataError(f"{plain} and {packed.name} are both there and differ: lmsel would read "
                       f"only {plain.name}; remove the one that is not the log")  # fmt: skip
    try:
        with open(plain, "rb") as left, gzip.open(packed, "rb") as right:
            while True:
                chunk = left.read(1 << 20)
                if right.read(len(chunk) or 1) != chunk:
                    raise differ
                if not chunk:
                    return
    except (OSError, EOFError, zlib.error):  # an unreadable .gz is no copy of the plain file
        raise differ from None


def _ascii_text(path: Path, raw: bytes) -> str:
    """The file as text: a comment line may hold any bytes (a name with an accent; it is
    dropped), a data row only ASCII, else a DataError naming its line."""
    try:
        return raw.decode("ascii")
    except UnicodeDecodeError:
        pass
    kept = []
    for number, line in enumerate(raw.split(b"\n"), start=1):
        data, comment, _ = line.partition(b"#")
        if not data.isascii():
            byte = next(b for b in data if b > 127)
            raise DataError(
                f"{path}: line {number}: byte 0x{byte:02x} is not ASCII (a data row holds numbers)"
            )
        kept.append(data + comment)
    return b"\n".join(kept).decode("ascii")


def read_table(path: Path, columns: int) -> np.ndarray:
    """A whitespace-separated numeric table with '#' comments, (rows, columns) float64."""
    try:
        raw = path.read_bytes()
        if path.suffix == ".gz":
            raw = gzip.decompress(raw)
    except (OSError, EOFError, zlib.error) as exc:  # BadGzipFile: OSError
        raise DataError(f"{path}: cannot read ({exc})") from None
    except MemoryError:  # a gzip bomb
        raise DataError(f"{path}: too large to decompress into memory") from None
    text = _ascii_text(path, raw)
    if not any(line.split("#", 1)[0].strip() for line in text.splitlines()):
        return np.empty((0, columns))  # header only (np.loadtxt would warn)
    try:
        table = np.loadtxt(io.StringIO(text), comments="#", ndmin=2)
    except ValueError as exc:
        where = _malformed(text, columns) or str(exc).splitlines()[0]
        raise DataError(f"{path}: malformed, {where}") from None
    if table.size == 0:
        return np.empty((0, columns))
    if table.shape[1] != columns:
        raise DataError(f"{path}: expected {columns} columns, found {table.shape[1]}")
    if not np.isfinite(table).all():
        row = int(np.flatnonzero(~np.isfinite(table).all(axis=1))[0])
        raise DataError(f"{path}: non-finite value in data row {row + 1}")
    return table


def _malformed(text: str, columns: int) -> str | None:
    """Where a table numpy refused goes wrong, in this module's terms (data rows counted
    from 1, comments and blank lines skipped, and the file's line), or None."""
    row = 0
    for line_number, line in enumerate(text.splitlines(), start=1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        row += 1
        where = f"data row {row} (line {line_number})"
        if len(fields) != columns:
            return f"{where}: {len(fields)} values, expected {columns}"
        for value in fields:
            try:
                float(value.replace("_", "x"))  # Python reads 0_1 as 1.0; numpy does not
            except ValueError:
                return f"{where}: {value[:20]!r} is not a number"
    return None


def _need_rows(path: Path, table: np.ndarray, what: str, minimum: int = 1) -> None:
    if table.shape[0] < minimum:
        found = "no data row" if table.shape[0] == 0 else f"only {table.shape[0]} data row"
        raise DataError(f"{path}: {found} (a run needs at least {minimum} {what})")


def _check_whole(path: Path, values: np.ndarray, what: str) -> None:
    """Identities and barcodes are whole numbers: 61.7 is a typo, not subject 61."""
    bad = np.flatnonzero(values != np.round(values))
    if bad.size:
        raise DataError(
            f"{path}: data row {int(bad[0]) + 1}: {what} must be a whole number, "
            f"got {float(values[bad[0]])!r}"
        )


def _check_bound(path: Path, values: np.ndarray, what: str, bound: float, low=None) -> None:
    """Every |value| <= bound (and > low, if given); else the first offending data row."""
    bad = np.abs(values) > bound
    if low is not None:
        bad |= values <= low
    if bad.ndim == 2:
        bad = bad.any(axis=1)
    rows = np.flatnonzero(bad)
    if rows.size:
        domain = f"in ({low:g}, {bound:g}]" if low is not None else f"within +-{bound:g}"
        got = np.asarray(values[rows[0]]).tolist()
        raise DataError(f"{path}: data row {int(rows[0]) + 1}: {what} must be {domain}, got {got}")


def _check_times(path: Path, times: np.ndarray, gaps: bool = False) -> None:
    """Times within BOUNDS["time"], never going backwards, and (``gaps``) never more than
    BOUNDS["gap"] apart."""
    _check_bound(path, times, "the time [s]", BOUNDS["time"])
    steps = np.diff(times)
    backwards = np.flatnonzero(steps < 0)
    if backwards.size:
        raise DataError(f"{path}: time goes backwards at data row {int(backwards[0]) + 2}")
    wide = np.flatnonzero(steps > BOUNDS["gap"]) if gaps else ()
    if len(wide):
        row = int(wide[0]) + 2
        raise DataError(
            f"{path}: data row {row}: {float(steps[wide[0]]):g} s after the row before, more "
            f"than {BOUNDS['gap']:g} s in which the log says nothing"
        )


@dataclass
class RobotLog:
    """One robot's run, in the filter's terms."""

    robot: int
    odometry: np.ndarray  # (K, 3): time, v [m/s], omega [rad/s]; strictly increasing times
    times: np.ndarray  # (J,) measurement times, non-decreasing
    landmark_ids: np.ndarray  # (J,) identity 0..14 (subject - 6)
    ranges: np.ndarray  # (J,) m
    bearings: np.ndarray  # (J,) rad, robot frame, counter-clockwise positive
    groundtruth: np.ndarray  # (G, 4): time, x, y, theta (Vicon)
    landmarks: np.ndarray  # (15, 2) true positions, by identity
    subjects: np.ndarray  # (15,) subject number of each identity
    dropped: dict[str, int] = field(default_factory=dict)
    source: str = ""  # the run folder it was read from, for messages

    def pose_at(self, t) -> np.ndarray:
        """Interpolated true pose(s) at time(s) t: (..., 3), heading wrapped to [-pi, pi)."""
        gt = self.groundtruth
        t = np.asarray(t, dtype=float)
        x = np.interp(t, gt[:, 0], gt[:, 1])
        y = np.interp(t, gt[:, 0], gt[:, 2])
        heading = np.interp(t, gt[:, 0], np.unwrap(gt[:, 3]))
        heading = heading - 2.0 * math.pi * np.floor((heading + math.pi) / (2.0 * math.pi))
        return np.stack([x, y, heading], axis=-1)

    def largest_gap(self) -> float:
        """The longest stretch without a landmark observation, in seconds."""
        return float(np.max(np.diff(self.times))) if self.times.size > 1 else math.inf


def load_landmarks(folder: Path) -> tuple[dict[int, int], np.ndarray, np.ndarray]:
    """(barcode -> subject, landmark positions (15, 2), landmark subjects (15,))."""
    folder = Path(folder)
    barcodes_path = _find(folder, "Barcodes.dat")
    barcodes = read_table(barcodes_path, 2)
    _need_rows(barcodes_path, barcodes, "barcode")
    _check_whole(barcodes_path, barcodes[:, 0], "the subject")
    _check_whole(barcodes_path, barcodes[:, 1], "the barcode")
    _check_bound(barcodes_path, barcodes[:, 0], "the subject", BOUNDS["identity"], low=0.0)
    _check_bound(barcodes_path, barcodes[:, 1], "the barcode", BOUNDS["identity"])
    to_subject = {int(b): int(s) for s, b in barcodes}
    if len(to_subject) != len(barcodes):
        raise DataError(f"{barcodes_path}: a barcode is listed twice")
    truth_path = _find(folder, "Landmark_Groundtruth.dat")
    truth = read_table(truth_path, 5)
    _need_rows(truth_path, truth, "landmark")
    _check_whole(truth_path, truth[:, 0], "the subject")
    _check_bound(truth_path, truth[:, 0], "the subject", BOUNDS["identity"])
    _check_bound(truth_path, truth[:, 1:3], "a landmark position [m]", BOUNDS["position"])
    order = np.argsort(truth[:, 0], kind="stable")
    truth = truth[order]
    subjects = truth[:, 0].astype(int)
    if subjects.size == 0 or subjects.min() < FIRST_LANDMARK_SUBJECT:
        raise DataError(f"{truth_path}: landmark subjects must be >= {FIRST_LANDMARK_SUBJECT}")
    expected = np.arange(FIRST_LANDMARK_SUBJECT, FIRST_LANDMARK_SUBJECT + subjects.size)
    if not np.array_equal(subjects, expected):
        raise DataError(f"{truth_path}: landmark subjects must be consecutive from 6")
    return to_subject, truth[:, 1:3].copy(), subjects


def load_robot(folder: str | Path, robot: int) -> RobotLog:
    """Read one robot of a run folder."""
    folder = Path(folder)
    check_folder(folder, str(folder), "a run folder", DataError)
    if robot not in ROBOTS:
        raise DataError(f"robot must be one of {list(ROBOTS)}, got {robot!r}")
    to_subject, positions, subjects = load_landmarks(folder)
    dropped: dict[str, int] = {}

    odometry_path = _find(folder, f"Robot{robot}_Odometry.dat")
    odometry = read_table(odometry_path, 3)
    _need_rows(odometry_path, odometry, "odometry readings", 2)
    _check_times(odometry_path, odometry[:, 0], gaps=True)
    _check_bound(odometry_path, odometry[:, 1], "the speed [m/s]", BOUNDS["speed"])
    _check_bound(odometry_path, odometry[:, 2], "the turn rate [rad/s]", BOUNDS["turn_rate"])
    keep = np.concatenate(([True], np.diff(odometry[:, 0]) > 0))
    dropped["duplicate_odometry_times"] = int(np.count_nonzero(~keep))
    odometry = odometry[keep]

    measurement_path = _find(folder, f"Robot{robot}_Measurement.dat")
    measurements = read_table(measurement_path, 4)
    _need_rows(measurement_path, measurements, "measurement")
    _check_times(measurement_path, measurements[:, 0])
    _check_whole(measurement_path, measurements[:, 1], "the barcode")
    _check_bound(measurement_path, measurements[:, 2], "the range [m]", BOUNDS["range"], low=0.0)
    _check_bound(measurement_path, measurements[:, 3], "the bearing [rad]", BOUNDS["bearing"])
    subject = np.array([to_subject.get(int(b), -1) for b in measurements[:, 1]], dtype=int)
    unknown = subject < 0
    robot_sighting = (subject >= 1) & (subject < FIRST_LANDMARK_SUBJECT)
    dropped["unknown_barcodes"] = int(np.count_nonzero(unknown))
    dropped["robot_sightings"] = int(np.count_nonzero(robot_sighting))
    landmark_rows = ~(unknown | robot_sighting)
    measurements, subject = measurements[landmark_rows], subject[landmark_rows]
    if measurements.shape[0] == 0:
        raise DataError(
            f"{measurement_path}: no sighting of a landmark ({dropped['unknown_barcodes']} "
            f"unknown barcodes, {dropped['robot_sightings']} robot sightings dropped)"
        )
    not_listed = subject > subjects[-1]
    if not_listed.any():  # Barcodes.dat names a landmark that the ground truth lacks
        first = int(np.flatnonzero(not_listed)[0])
        raise DataError(
            f"{_find(folder, 'Landmark_Groundtruth.dat')}: lists landmarks {subjects[0]} to "
            f"{subjects[-1]}, but {measurement_path.name} sights subject {subject[first]} "
            f"(barcode {int(measurements[first, 1])} in Barcodes.dat), which is no robot; is "
            "the file cut short?"
        )

    truth_path = _find(folder, f"Robot{robot}_Groundtruth.dat")
    groundtruth = read_table(truth_path, 4)
    if groundtruth.shape[0] < 2:
        raise DataError(f"{truth_path}: fewer than two ground-truth samples")
    _check_times(truth_path, groundtruth[:, 0], gaps=True)
    _check_bound(truth_path, groundtruth[:, 1:3], "a position [m]", BOUNDS["position"])
    _check_bound(truth_path, groundtruth[:, 3], "the heading [rad]", BOUNDS["heading"])
    return RobotLog(
        robot=robot,
        odometry=odometry,
        times=measurements[:, 0].copy(),
        landmark_ids=subject - FIRST_LANDMARK_SUBJECT,
        ranges=measurements[:, 2].copy(),
        bearings=measurements[:, 3].copy(),
        groundtruth=groundtruth,
        landmarks=positions,
        subjects=subjects,
        dropped=dropped,
        source=str(folder),
    )


def load_run(folder: str | Path, robots=None) -> list[RobotLog]:
    """Every robot of a run folder that has its three files (``robots``: only those, each of
    which must be there; a DataError naming --robots otherwise)."""
    folder = Path(folder)
    check_folder(folder, str(folder), "a run folder", DataError)
    present = []
    for robot in ROBOTS:
        stem = f"Robot{robot}_Odometry.dat"
        # there in any form: one that is no file is then refused as what it is
        if any(os.path.lexists(folder / name) for name in (stem, stem + ".gz")):
            present.append(robot)
    if not present:
        raise DataError(f"{folder}: no RobotN_Odometry.dat files")
    if robots is not None:
        missing = [r for r in robots if r not in present]
        if missing:
            raise DataError(
                f"--robots: robot {missing[0]} is not in {folder} (it holds robots "
                f"{', '.join(str(r) for r in present)})"
            )
        present = sorted(set(robots))
    return [load_robot(folder, robot) for robot in present]
