"""Policy files: arrays in ``policy.npz`` plus a JSON manifest ``policy.json``; never pickle.

A training directory holds ``training.json`` (the invocation) and one ``run-XX/`` per run, each
with ``policy.npz`` and ``policy.json``. The manifest records the format version, the feature
set with its normalisation bounds, k, k_min, the radius, R_prior, N_visible, the training
config, the seed, the run, the lmsel version, and the SHA-256 of ``policy.npz``: a truncated or
modified array file is refused, not half-read.

Format version 2 (written since lmsel's hardening) adds ``manifest_sha256``: the SHA-256 of
the manifest's own canonical JSON without that field, so that an edited number (``k`` 50 -> 7,
a bound, the task) is refused like an edited array. Version 1 files are still read; their
fields are validated one by one (types, domains, agreement with each other, with the
training config and with the arrays) and unknown fields are refused, but an edit that keeps
them consistent cannot be detected in a version 1 file.

Format version 3 is a replacing policy (issue 17, ``learning.replacement``): the manifest's
``replacement`` table names the proposer, the replacement decision's feature set and its
point counts, and ``policy.npz`` holds that Q-function's arrays beside the accept decision's,
each name prefixed ``replace_``. Accept-only policies are written as version 2, as before, so
an lmsel that reads only 1 and 2 refuses a replacing policy by its version instead of
evaluating it without its replacements.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from lmsel import __version__
from lmsel.config import KNN_RADIUS_LIMIT
from lmsel.errors import UserError, shown
from lmsel.features import FeatureSpec
from lmsel.io import atomic_write, describe_mode, finite_number, read_npz, write_json
from lmsel.learning.qfunction import KnnQ

FORMAT = "lmsel-knn-policy"
FORMAT_VERSION = 2
REPLACING_VERSION = 3  # what a replacing policy is written as
READS = (1, 2, 3)  # the format versions this lmsel reads
ARRAYS = ("points", "actions", "returns", "static_count")
# |value| of a point's coordinate or a return: far beyond any feature (normalised) or episode
# error in metres, and small enough that squared distances and sums of returns stay finite
# (returns of 1e308 passed every check, then overflowed in the query with warnings)
VALUE_BOUND = 1e100
INTEGRITY = "manifest_sha256"
# What a policy trained on logs records of its windows (lmsel.learning.log_training)
LOG_FIELDS = ("data", "robots", "horizon_seconds", "stride_seconds", "windows")
# Every field a manifest may hold: what save_policy writes and what training adds to it.
FIELDS = {
    "format", "format_version", "lmsel_version", "features", "k", "k_min", "radius",
    "r_prior", "rebuild_fraction", "points", "arrays_layout", "arrays", INTEGRITY,
    "task", "seed", "run", "episodes", "epsilon", "n_visible", "training_error_last_100",
    "engine", "training_config", "replacement", "start_from", *LOG_FIELDS,
}  # fmt: skip
REPLACE_PREFIX = "replace_"  # the replacement decision's arrays in policy.npz
REPLACEMENT_FIELDS = {"proposer", "features", "points"}


class PolicyFileError(UserError):
    """A policy file is missing, malformed, of another version, or does not match itself."""


@dataclass
class Replacement:
    """A replacing policy's second decision: its proposer, Q-function and feature set."""

    proposer: str
    q: KnnQ
    features: FeatureSpec


@dataclass
class LoadedPolicy:
    name: str
    q: KnnQ
    features: FeatureSpec
    manifest: dict
    replacement: Replacement | None = None


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _point_counts(actions: np.ndarray) -> dict[str, int]:
    return {
        action: int(np.count_nonzero(actions == code))
        for code, action in enumerate(("reject", "accept"))
    }


def save_policy(run_dir: Path, q, features: FeatureSpec, manifest: dict,
                replacement: tuple | None = None) -> Path:  # fmt: skip
    """Write policy.npz then policy.json (atomically each); returns the manifest's path.
    ``q`` is a KnnQ or its C twin (both have the parameters and ``to_arrays``);
    ``replacement`` = (proposer, Q-function, FeatureSpec) of a replacing policy, whose
    points of action 1 are the evictions."""
    run_dir.mkdir(parents=True, exist_ok=True)
    arrays = q.to_arrays()
    extra = {}
    if replacement is not None:
        proposer, q_replace, replace_features = replacement
        replace_arrays = q_replace.to_arrays()
        arrays.update({REPLACE_PREFIX + name: a for name, a in replace_arrays.items()})
        extra["replacement"] = {
            "proposer": proposer,
            "features": replace_features.to_dict(),
            "points": _point_counts(replace_arrays["actions"]),
        }
    npz = run_dir / "policy.npz"
    atomic_write(npz, lambda tmp: _savez(tmp, arrays))
    full = {
        "format": FORMAT,
        "format_version": REPLACING_VERSION if replacement is not None else FORMAT_VERSION,
        "lmsel_version": __version__,
        "features": features.to_dict(),
        "k": q.k,
        "k_min": q.k_min,
        "radius": q.radius,
        "r_prior": q.r_prior,
        "rebuild_fraction": q.rebuild_fraction,
        "points": _point_counts(arrays["actions"]),
        "arrays_layout": "points (n, d), actions (n,) 0/1, returns (n,), static_count: "
        "insertion order; the first static_count points form the kd-tree",
        **manifest,
        **extra,
        "arrays": {"file": npz.name, "sha256": sha256_of(npz)},
    }
    full[INTEGRITY] = manifest_digest(full)
    return write_json(run_dir / "policy.json", full)


def manifest_digest(manifest: dict) -> str:
    """SHA-256 of the manifest's canonical JSON (sorted keys, no spaces), its own
    ``manifest_sha256`` left out: what a version 2 manifest records to detect edits."""
    body = {key: value for key, value in manifest.items() if key != INTEGRITY}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _savez(path: Path, arrays: dict) -> None:
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


def _fail(path: Path, problem: str):
    raise PolicyFileError(f"{path}: {problem}")


def _number(path: Path, manifest: dict, key: str, positive: bool = False) -> float:
    value = manifest.get(key)
    if not finite_number(value):
        _fail(path, f"manifest field '{key}' must be a finite number, got {str(value)[:40]}")
    if positive and value <= 0:
        _fail(path, f"manifest field '{key}' must be > 0, got {shown(value)}")
    return value


def _integer(path: Path, manifest: dict, key: str, minimum: int) -> int:
    value = manifest.get(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        _fail(path, f"manifest field '{key}' must be an integer >= {minimum}, got {shown(value)}")
    return value


def read_manifest(path: Path) -> dict:
    from lmsel.io import read_json

    manifest = read_json(path, "policy manifest (JSON)", PolicyFileError)
    if not isinstance(manifest, dict):
        _fail(path, "not a policy manifest (expected a JSON object)")
    return manifest


def check_manifest(path: Path, manifest: dict, spec: FeatureSpec):
    """Every field of a manifest in its domain and consistent with the others; a version 2
    manifest also matches its own digest. Returns its training config (None if it has none)."""
    from lmsel.config import LIMITS, TASKS, from_mapping
    from lmsel.engines import ENGINES, SCALARS
    from lmsel.errors import ConfigError
    from lmsel.features import FEATURE_SETS

    unknown = sorted(set(manifest) - FIELDS)
    if unknown:
        _fail(path, f"unknown manifest field {unknown[0]!r} (edited, or not written by lmsel)")
    if manifest["format_version"] >= 2:
        if manifest.get(INTEGRITY) != manifest_digest(manifest):
            _fail(path, f"does not match its {INTEGRITY} (the manifest was edited)")
    elif INTEGRITY in manifest:
        _fail(path, f"a version 1 manifest holds no {INTEGRITY}")
    if not isinstance(manifest.get("lmsel_version", ""), str):
        _fail(path, "manifest field 'lmsel_version' must be a string")
    for low, high, name in zip(spec.low, spec.high, spec.names, strict=True):
        if not low < high:
            _fail(path, f"feature {name!r}: bounds must have low < high, got [{low}, {high}]")
    k = _integer(path, manifest, "k", 1)
    if k > LIMITS["learning.k"]:
        _fail(path, f"manifest field 'k' must be <= {LIMITS['learning.k']:,}, got {k}")
    k_min = _integer(path, manifest, "k_min", 1)
    if k_min > k:
        _fail(path, f"manifest field 'k_min' must be <= k ({k}), got {k_min}")
    if "task" in manifest and manifest["task"] not in TASKS:
        _fail(path, f"manifest field 'task' must be one of {', '.join(TASKS)}, got "
              f"{manifest['task']!r}")  # fmt: skip
    for key, minimum in (("seed", 0), ("run", 0), ("episodes", 1)):
        if key in manifest:
            _integer(path, manifest, key, minimum)
    _check_log_fields(path, manifest)
    start = manifest.get("start_from")
    if "start_from" in manifest and (
        not isinstance(start, dict)
        or set(start) != {"file", "sha256"}
        or not isinstance(start["file"], str)
        or not isinstance(start["sha256"], str)
        or len(start["sha256"]) != 64
    ):
        _fail(path, "manifest field 'start_from' must be a table of file and sha256")
    for key in ("epsilon", "n_visible", "training_error_last_100"):
        if key in manifest:
            _number(path, manifest, key, positive=key == "n_visible")
    if "epsilon" in manifest and not 0 <= manifest["epsilon"] <= 1:
        _fail(path, f"manifest field 'epsilon' must be in [0, 1], got {shown(manifest['epsilon'])}")
    engines = ["numpy"] + [f"{e}-{s}" for e in ENGINES if e != "numpy" for s in SCALARS]
    if "engine" in manifest and manifest["engine"] not in engines:
        _fail(path, f"manifest field 'engine' must be one of {', '.join(engines)}")
    if not isinstance(manifest.get("arrays_layout", ""), str):
        _fail(path, "manifest field 'arrays_layout' must be a string")
    if "training_config" in manifest:
        if not isinstance(manifest["training_config"], dict):
            _fail(path, "manifest field 'training_config' must be a table")
        try:
            config = from_mapping(manifest["training_config"])
        except ConfigError as exc:
            _fail(path, f"manifest field 'training_config': {exc}")
        lc = config.learning
        expected = {
            "k": lc.k,
            "k_min": lc.k_min,
            "radius": lc.radius,
            "rebuild_fraction": lc.rebuild_fraction,
            "epsilon": lc.epsilon,
            "episodes": lc.episodes,
        }
        for key, value in expected.items():
            if key in manifest and manifest[key] != value:
                _fail(
                    path,
                    f"manifest field '{key}' is {manifest[key]!r} but its training_config "
                    f"says {value!r} (edited)",
                )
        if tuple(FEATURE_SETS[lc.features]) != tuple(spec.names):
            _fail(path, "manifest field 'features' does not match its training_config")
        return config
    return None


def _check_log_fields(path: Path, manifest: dict) -> None:
    """The windows of a policy trained on logs: all of LOG_FIELDS or none, each in its
    domain."""
    present = [key for key in LOG_FIELDS if key in manifest]
    if not present:
        return
    if len(present) != len(LOG_FIELDS):
        missing = next(key for key in LOG_FIELDS if key not in manifest)
        _fail(path, f"manifest field {missing!r} is missing (a policy trained on logs records "
              f"{', '.join(LOG_FIELDS)})")  # fmt: skip
    if not isinstance(manifest["data"], str):
        _fail(path, "manifest field 'data' must be a string (the run folder of the logs)")
    robots = manifest["robots"]
    if (
        not isinstance(robots, list)
        or not robots
        or not all(isinstance(r, int) and not isinstance(r, bool) and r >= 1 for r in robots)
    ):
        _fail(path, "manifest field 'robots' must be a list of robot numbers >= 1")
    for key in ("horizon_seconds", "stride_seconds"):
        _number(path, manifest, key, positive=True)
    _integer(path, manifest, "windows", 1)


def load_policy(path: str | Path) -> LoadedPolicy:
    """Load one run from its directory or its policy.json; every problem is one line."""
    path = Path(path)
    if path.is_dir():
        path = path / "policy.json"
    manifest = read_manifest(path)
    if manifest.get("format") != FORMAT:
        _fail(path, f"not an lmsel k-NN policy (format {manifest.get('format')!r})")
    version = manifest.get("format_version")
    if isinstance(version, bool) or version not in READS:
        _fail(
            path,
            f"format version {version!r} is not supported (this lmsel reads "
            f"{', '.join(map(str, READS))})",
        )
    try:
        spec = FeatureSpec.from_dict(manifest.get("features"))
    except ValueError as exc:
        _fail(path, str(exc))
    training_config = check_manifest(path, manifest, spec)
    # the policy acts in its training scenario until a command binds it to another; a feature
    # such as g_ant reads that scenario
    spec = replace(spec, config=training_config)
    count = spec.count
    k = _number(path, manifest, "k", positive=True)
    k_min = _number(path, manifest, "k_min", positive=True)
    radius = _number(path, manifest, "radius", positive=True)
    if not radius < KNN_RADIUS_LIMIT:
        _fail(
            path, f"manifest field 'radius' must be below {KNN_RADIUS_LIMIT}, got {shown(radius)}"
        )
    r_prior = _number(path, manifest, "r_prior")
    rebuild = _number(path, manifest, "rebuild_fraction", positive=True)
    arrays_info = manifest.get("arrays")
    if not isinstance(arrays_info, dict) or not isinstance(arrays_info.get("file"), str):
        _fail(path, "manifest field 'arrays' must name the array file")
    if arrays_info["file"] != "policy.npz" or set(arrays_info) != {"file", "sha256"}:
        _fail(path, "manifest field 'arrays' must be {file: policy.npz, sha256: ...}")
    npz = path.parent / Path(arrays_info["file"]).name
    if not npz.is_file():
        try:
            what = describe_mode(os.stat(npz).st_mode)
        except OSError:
            what = "is missing"
        _fail(npz, f"array file named by the manifest {what}")
    if sha256_of(npz) != arrays_info.get("sha256"):
        _fail(npz, "does not match the SHA-256 in its manifest (truncated or modified)")
    params = {"k": int(k), "k_min": int(k_min), "radius": float(radius),
              "r_prior": float(r_prior), "rebuild_fraction": float(rebuild)}  # fmt: skip
    replacing = version == REPLACING_VERSION
    names = ARRAYS + tuple(REPLACE_PREFIX + name for name in ARRAYS if replacing)
    try:
        arrays = read_npz(npz, names)
    except ValueError as exc:
        _fail(npz, f"not a readable .npz ({exc})")
    q = _knn_of(path, npz, arrays, "", count, manifest.get("points"), params)
    replacement = None
    if replacing:
        replace_spec, proposer, points = _replacement_fields(path, manifest)
        replace_q = _knn_of(path, npz, arrays, REPLACE_PREFIX, replace_spec.count, points, params)
        replacement = Replacement(proposer, replace_q, replace_spec)
    elif "replacement" in manifest:
        _fail(path, f"manifest field 'replacement' needs format version {REPLACING_VERSION}")
    elif _trained_proposer(manifest) not in (None, "none"):
        _fail(path, "its training_config learned replacement, but the file holds no "
              "replacement decision (format version 3)")  # fmt: skip
    return LoadedPolicy(str(path.parent), q, spec, manifest, replacement)


def _replacement_fields(path: Path, manifest: dict) -> tuple[FeatureSpec, str, dict]:
    """A version 3 manifest's replacement table: (feature set, proposer, point counts)."""
    from lmsel.learning.replacing_policy import PROPOSERS

    table = manifest.get("replacement")
    if not isinstance(table, dict) or set(table) != REPLACEMENT_FIELDS:
        _fail(path, f"manifest field 'replacement' must be a table of "
              f"{', '.join(sorted(REPLACEMENT_FIELDS))}")  # fmt: skip
    proposer = table["proposer"]
    if proposer not in PROPOSERS:
        _fail(path, f"manifest field 'replacement.proposer' must be one of "
              f"{', '.join(PROPOSERS)}, got {shown(proposer)}")  # fmt: skip
    try:
        replace_spec = FeatureSpec.from_dict(table["features"])
    except ValueError as exc:
        _fail(path, f"manifest field 'replacement': {exc}")
    if _trained_proposer(manifest) not in (None, proposer):
        _fail(path, "manifest field 'replacement.proposer' does not match its training_config")
    return replace_spec, proposer, table["points"]


def _trained_proposer(manifest: dict) -> str | None:
    """learning.replacement of the manifest's training_config (checked by check_manifest),
    or None without one."""
    from lmsel.config import from_mapping

    config = manifest.get("training_config")
    return from_mapping(config).learning.replacement if isinstance(config, dict) else None


def _knn_of(path: Path, npz: Path, arrays: dict, prefix: str, count: int, points,
            params: dict) -> KnnQ:  # fmt: skip
    """The Q-function of the arrays named ``prefix`` + ARRAYS, every defect one line."""
    own = {name: arrays[prefix + name] for name in ARRAYS}
    problem = q_arrays_problem(own, count, prefix)
    if problem is not None:
        _fail(npz, problem)
    counts = _point_counts(own["actions"])
    if points is not None and points != counts:
        field = "replacement.points" if prefix else "points"
        _fail(path, f"manifest field '{field}' is {points!r}, the arrays hold {counts}")
    return KnnQ.from_arrays(own, dim=count, **params)


def q_arrays_problem(own: dict, dim: int, prefix: str = "") -> str | None:
    """What is wrong with a Q-function's ARRAYS (``own``, as read from a file) for states of
    ``dim`` dimensions, or None: the one check of policy files and checkpoints alike."""
    points, actions, returns = own["points"], own["actions"], own["returns"]
    static = own["static_count"]
    # real numbers only: numpy would compare strings, cast complex with a warning, and take
    # datetimes for numbers
    kinds_of = {"points": "biuf", "returns": "biuf", "actions": "biu", "static_count": "iu"}
    for name, kinds in kinds_of.items():
        array = own[name]
        if array.dtype.kind not in kinds:
            return f"{prefix}{name} has dtype {array.dtype}, not numbers of kind {kinds!r}"
    if points.ndim != 2 or points.shape[1] != dim:
        return f"{prefix}points has shape {points.shape}, expected (n, {dim})"
    n = points.shape[0]
    if returns.shape != (n,) or actions.shape != (n,):
        return (f"{prefix}returns {returns.shape} and {prefix}actions {actions.shape} "
                f"must both be ({n},)")  # fmt: skip
    if not (np.isfinite(points).all() and np.isfinite(returns).all()):
        return f"{prefix}points or {prefix}returns hold NaN or Inf"
    for name, array in (("points", points), ("returns", returns)):
        # in double: float16 arrays would cast the bound to inf, with a warning
        if array.size and float(np.abs(array).max()) > VALUE_BOUND:
            return (f"{prefix}{name} hold values beyond +-{VALUE_BOUND:g} (a Q-function's "
                    "sums and squared distances would overflow)")  # fmt: skip
    if not np.isin(actions, (0, 1)).all():
        return f"{prefix}actions must be 0 (reject) or 1 (accept)"
    if static.shape != () or not 0 <= int(static) <= n:
        return f"{prefix}static_count is inconsistent with the arrays"
    return None


def run_dirs(training_dir: Path) -> list[Path]:
    """The run directories of a training directory, in run order."""
    return sorted(p for p in training_dir.glob("run-*") if (p / "policy.json").exists())


# What a run's manifest shares with its training's record (training.json), by name there.
RUN_OF_TRAINING = {"task": "task", "seed": "seed", "training_config": "config"}


# A compressed run's file name, as lmsel compress writes it (lmsel.compression.mlp_policy):
# a training's folder must not hold such files, nor a folder of them a training.
COMPRESSED_RUN = re.compile(r"run-[0-9]{2,}\.json")

# The formats of a training's record (training.json): in simulation, and on a log's windows.
TRAINING_RECORDS = ("lmsel-training", "lmsel-log-training")


def check_runs_of_training(training_dir: Path, runs: list[Path]) -> None:
    """Every run folder ``runs[i]`` of ``training_dir`` one run of one training: its folder
    run-XX holds run XX, and its seed, task and config are those of the training.json (of at
    most its ``runs`` runs) or, with no record, of the first run. A run copied in from another
    training, or a run copied to a second name, was evaluated (and compressed) as one more
    run of this one. A training.json that is there must be one (not a list, a FIFO, ...).
    Every command that reads a training's runs (evaluate, compress) checks them so."""
    from lmsel.io import read_json

    manifests = [read_manifest(run / "policy.json") for run in runs]
    record_path = Path(training_dir) / "training.json"
    if os.path.lexists(record_path):
        record = read_json(record_path, "training record (JSON)")
        if not isinstance(record, dict) or record.get("format") not in TRAINING_RECORDS:
            raise UserError(f"{record_path}: not the record of an lmsel training")
        count = record.get("runs")
        if type(count) is not int or count < 1:
            raise UserError(f"{record_path}: 'runs' must be an integer >= 1, got {shown(count)}")
        # by the manifest's name of each: what every run must hold, and whose it is
        wanted = {ours: record.get(theirs) for ours, theirs in RUN_OF_TRAINING.items()}
        source = {
            ours: f"{record_path.name}'s {theirs}" for ours, theirs in RUN_OF_TRAINING.items()
        }
    else:
        count = None
        first = manifests[0] if manifests else {}
        wanted = {ours: first.get(ours) for ours in RUN_OF_TRAINING}
        source = dict.fromkeys(RUN_OF_TRAINING, f"{runs[0].name}'s" if runs else "")
    for folder, manifest in zip(runs, manifests, strict=True):
        index = manifest.get("run")
        if type(index) is not int or folder.name != f"run-{index:02d}":
            raise UserError(f"{folder}: holds run {shown(index)}, not run {folder.name[4:]}")
        if count is not None and index >= count:
            raise UserError(f"{folder}: the training ({record_path}) has {count} runs")
        for key, value in wanted.items():
            if key in manifest and value is not None and manifest[key] != value:
                raise UserError(
                    f"{folder}: not a run of this training (its {key} differs from {source[key]})"
                )
