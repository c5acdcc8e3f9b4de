"""Policy files: arrays in ``policy.npz`` plus a JSON manifest ``policy.json``; never pickle.

A training directory holds ``training.json`` (the invocation) and one ``run-XX/`` per run, each
with ``policy.npz`` and ``policy.json``. The manifest records the format version, the feature
set with its normalisation bounds, k, k_min, the radius, R_prior, N_visible, the training
config, the seed, the run, the lmsel version, and the SHA-256 of ``policy.npz``: a truncated or
modified array file is refused, not half-read.
"""

from __future__ import annotations

import hashlib
import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmsel import __version__
from lmsel.errors import UserError
from lmsel.features import FeatureSpec
from lmsel.io import atomic_write, write_json
from lmsel.learning.qfunction import KnnQ

FORMAT = "lmsel-knn-policy"
FORMAT_VERSION = 1
ARRAYS = ("points", "actions", "returns", "static_count")


class PolicyFileError(UserError):
    """A policy file is missing, malformed, of another version, or does not match itself."""


@dataclass
class LoadedPolicy:
    name: str
    q: KnnQ
    features: FeatureSpec
    manifest: dict


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_policy(run_dir: Path, q: KnnQ, features: FeatureSpec, manifest: dict) -> Path:
    """Write policy.npz then policy.json (atomically each); returns the manifest's path."""
    run_dir.mkdir(parents=True, exist_ok=True)
    arrays = q.to_arrays()
    npz = run_dir / "policy.npz"
    atomic_write(npz, lambda tmp: _savez(tmp, arrays))
    full = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "lmsel_version": __version__,
        "features": features.to_dict(),
        "k": q.k,
        "k_min": q.k_min,
        "radius": q.radius,
        "r_prior": q.r_prior,
        "rebuild_fraction": q.rebuild_fraction,
        "points": {"reject": q.size(0), "accept": q.size(1)},
        "arrays_layout": "points (n, d), actions (n,) 0/1, returns (n,), static_count: "
        "insertion order; the first static_count points form the kd-tree",
        **manifest,
        "arrays": {"file": npz.name, "sha256": sha256_of(npz)},
    }
    return write_json(run_dir / "policy.json", full)


def _savez(path: Path, arrays: dict) -> None:
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


def _fail(path: Path, problem: str):
    raise PolicyFileError(f"{path}: {problem}")


def _number(path: Path, manifest: dict, key: str, positive: bool = False) -> float:
    value = manifest.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(path, f"manifest field '{key}' must be a finite number, got {value!r}")
    if positive and value <= 0:
        _fail(path, f"manifest field '{key}' must be > 0, got {value!r}")
    return value


def read_manifest(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        _fail(path, "no such file")
    except (OSError, UnicodeDecodeError) as exc:
        _fail(path, f"cannot read: {exc}")
    try:
        manifest = json.loads(text)
    except json.JSONDecodeError as exc:
        _fail(path, f"not valid JSON ({exc.msg} at line {exc.lineno})")
    if not isinstance(manifest, dict):
        _fail(path, "not a policy manifest (expected a JSON object)")
    return manifest


def load_policy(path: str | Path) -> LoadedPolicy:
    """Load one run from its directory or its policy.json; every problem is one line."""
    path = Path(path)
    if path.is_dir():
        path = path / "policy.json"
    manifest = read_manifest(path)
    if manifest.get("format") != FORMAT:
        _fail(path, f"not an lmsel k-NN policy (format {manifest.get('format')!r})")
    version = manifest.get("format_version")
    if version != FORMAT_VERSION:
        _fail(
            path, f"format version {version!r} is not supported (this lmsel reads {FORMAT_VERSION})"
        )
    try:
        spec = FeatureSpec.from_dict(manifest.get("features"))
    except ValueError as exc:
        _fail(path, str(exc))
    count = spec.count
    k = _number(path, manifest, "k", positive=True)
    k_min = _number(path, manifest, "k_min", positive=True)
    radius = _number(path, manifest, "radius", positive=True)
    r_prior = _number(path, manifest, "r_prior")
    rebuild = _number(path, manifest, "rebuild_fraction", positive=True)
    arrays_info = manifest.get("arrays")
    if not isinstance(arrays_info, dict) or not isinstance(arrays_info.get("file"), str):
        _fail(path, "manifest field 'arrays' must name the array file")
    npz = path.parent / Path(arrays_info["file"]).name
    if not npz.is_file():
        _fail(npz, "array file named by the manifest is missing")
    if sha256_of(npz) != arrays_info.get("sha256"):
        _fail(npz, "does not match the SHA-256 in its manifest (truncated or modified)")
    try:
        with np.load(npz, allow_pickle=False) as data:
            arrays = {name: np.array(data[name]) for name in ARRAYS}
    except KeyError as exc:
        _fail(npz, f"missing array {exc}")
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        _fail(npz, f"not a readable .npz ({exc})")
    points, actions, returns = arrays["points"], arrays["actions"], arrays["returns"]
    if points.ndim != 2 or points.shape[1] != count:
        _fail(npz, f"points has shape {points.shape}, expected (n, {count})")
    n = points.shape[0]
    if returns.shape != (n,) or actions.shape != (n,):
        _fail(npz, f"returns {returns.shape} and actions {actions.shape} must both be ({n},)")
    if not (np.isfinite(points).all() and np.isfinite(returns).all()):
        _fail(npz, "points or returns hold NaN or Inf")
    if not np.isin(actions, (0, 1)).all():
        _fail(npz, "actions must be 0 (reject) or 1 (accept)")
    if arrays["static_count"].shape != () or not 0 <= int(arrays["static_count"]) <= n:
        _fail(npz, "static_count is inconsistent with the arrays")
    q = KnnQ.from_arrays(
        arrays,
        dim=count,
        k=int(k),
        k_min=int(k_min),
        radius=float(radius),
        r_prior=float(r_prior),
        rebuild_fraction=float(rebuild),
    )
    return LoadedPolicy(name=str(path.parent), q=q, features=spec, manifest=manifest)


def run_dirs(training_dir: Path) -> list[Path]:
    """The run directories of a training directory, in run order."""
    return sorted(p for p in training_dir.glob("run-*") if (p / "policy.json").exists())
