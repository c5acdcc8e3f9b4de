"""A compressed policy: the d-3-1 network as a selector, and its JSON file.

The file is the interface the code generator reads. It holds the format version, the 3d + 7
parameters as exact round-trip text (``float.hex``), the feature set with its normalisation
bounds, the decision threshold, how the network was trained, and the source k-NN run's
manifest. Loading checks every part; a defect is one line naming the file (exit 2 in the CLI):
unknown top-level fields, an architecture that contradicts the parameter vector, inverted
feature bounds, and parameters that are not exactly ``float.hex`` text (``"0.5"`` would be
read by ``float.fromhex`` as 0.3125, so a parameter must be the canonical hex form of its
value, as ``float.hex`` writes it).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmsel import __version__
from lmsel.compression.network import HIDDEN, forward, parameter_count, unpack
from lmsel.errors import UserError
from lmsel.features import FeatureSpec
from lmsel.io import write_json
from lmsel.tasks import DecisionContext, EpisodeInfo

FORMAT = "lmsel-mlp-policy"
FORMAT_VERSION = 1
THRESHOLD = 0.5
FIELDS = (
    "format", "format_version", "lmsel_version", "architecture", "threshold", "features",
    "parameters", "training", "source",
)  # fmt: skip


def architecture(inputs: int) -> dict:
    """The ``architecture`` record of a d-3-1 network with ``inputs`` features."""
    return {
        "inputs": inputs,
        "hidden": HIDDEN,
        "outputs": 1,
        "activation": "logistic",
        "parameters": parameter_count(inputs),
        "layout": "w1 (hidden x inputs, row-major), b1, w2, b2",
    }


class CompressedPolicyError(UserError):
    """A compressed policy file is missing, malformed, of another version or holds NaN."""


@dataclass
class CompressedPolicy:
    name: str
    theta: np.ndarray
    features: FeatureSpec
    manifest: dict

    @property
    def inputs(self) -> int:
        return self.features.count


class MlpPolicy:
    """Selector: accept when the network's output is at least 1/2."""

    def __init__(self, name: str, theta: np.ndarray, features: FeatureSpec, record: bool = False):
        self.name = name
        self.theta = np.asarray(theta, dtype=float)
        self.features = features
        self.record = record
        self.states: list[np.ndarray] = []
        self.actions: list[bool] = []

    def reset(self, info: EpisodeInfo) -> None:
        self.states, self.actions = [], []

    def decide(self, context: DecisionContext) -> bool:
        state = self.features(context)
        accept = bool(forward(self.theta, state[None, :])[0] >= THRESHOLD)
        if self.record:
            self.states.append(state)
            self.actions.append(accept)
        return accept


def parameters_to_json(theta: np.ndarray, inputs: int) -> dict:
    """The parameters as float.hex strings, grouped by tensor."""
    parts = unpack(theta, inputs)
    return {
        "w1": [[float(v).hex() for v in row] for row in parts.w1],
        "b1": [float(v).hex() for v in parts.b1],
        "w2": [float(v).hex() for v in parts.w2],
        "b2": float(parts.b2).hex(),
    }


def save_compressed(
    path: Path, theta: np.ndarray, features: FeatureSpec, training: dict, source: dict
) -> Path:
    record = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "lmsel_version": __version__,
        "architecture": architecture(features.count),
        "threshold": THRESHOLD,
        "features": features.to_dict(),
        "parameters": parameters_to_json(theta, features.count),
        "training": training,
        "source": source,
    }
    return write_json(path, record)


def _fail(path: Path, problem: str):
    raise CompressedPolicyError(f"{path}: {problem}")


def _hex_values(path: Path, values, where: str) -> list[float]:
    out = []
    for value in values:
        if not isinstance(value, str):
            _fail(path, f"{where}: parameters must be float.hex strings, got {value!r}")
        try:
            number = float.fromhex(value)
        except (ValueError, OverflowError):
            _fail(path, f"{where}: {value[:40]!r} is not a float.hex number")
        if not math.isfinite(number):
            _fail(path, f"{where}: parameter is {value[:40]} (NaN or Inf)")
        if number.hex() != value:
            _fail(
                path,
                f"{where}: {value[:40]!r} is not float.hex text (as written: {number.hex()!r})",
            )
        out.append(number)
    return out


def load_compressed(path: str | Path) -> CompressedPolicy:
    from lmsel.io import read_json

    path = Path(path)
    record = read_json(path, "compressed policy (JSON)", CompressedPolicyError)
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        _fail(path, "not an lmsel compressed policy")
    version = record.get("format_version")
    if isinstance(version, bool) or version != FORMAT_VERSION:
        _fail(
            path,
            f"format version {record.get('format_version')!r} is not supported "
            f"(this lmsel reads {FORMAT_VERSION})",
        )
    try:
        spec = FeatureSpec.from_dict(record.get("features"))
    except ValueError as exc:
        _fail(path, str(exc))
    count = spec.count
    unknown = [key for key in record if key not in FIELDS]
    if unknown:
        _fail(path, f"unknown field {unknown[0]!r} (edited, or not written by lmsel)")
    for low, high, name in zip(spec.low, spec.high, spec.names, strict=True):
        if not low < high:
            _fail(path, f"feature {name!r}: bounds must have low < high, got [{low}, {high}]")
    if record.get("architecture") != architecture(count):
        _fail(
            path,
            f"'architecture' must be {json.dumps(architecture(count))} for {count} features, "
            f"got {json.dumps(record.get('architecture'))[:120]}",
        )
    if record.get("threshold") != THRESHOLD or isinstance(record.get("threshold"), bool):
        _fail(path, f"threshold must be {THRESHOLD}")
    if not isinstance(record.get("lmsel_version"), str):
        _fail(path, "'lmsel_version' must be a string")
    for key in ("training", "source"):
        if key in record and not isinstance(record[key], dict):
            _fail(path, f"'{key}' must be a table")
    p = record.get("parameters")
    if not isinstance(p, dict):
        _fail(path, "'parameters' is missing")
    if set(p) != {"w1", "b1", "w2", "b2"}:
        _fail(path, "'parameters' must hold exactly w1, b1, w2 and b2")
    w1 = p.get("w1")
    if (
        not isinstance(w1, list)
        or len(w1) != HIDDEN
        or any(not isinstance(row, list) or len(row) != count for row in w1)
    ):
        _fail(path, f"w1 must be {HIDDEN} rows of {count} values")
    for name in ("b1", "w2"):
        if not isinstance(p.get(name), list) or len(p[name]) != HIDDEN:
            _fail(path, f"{name} must hold {HIDDEN} values")
    values = (
        _hex_values(path, [v for row in w1 for v in row], "w1")
        + _hex_values(path, p["b1"], "b1")
        + _hex_values(path, p["w2"], "w2")
        + _hex_values(path, [p.get("b2")], "b2")
    )
    return CompressedPolicy(path.stem, np.array(values), spec, record)


def compressed_files(path: Path) -> list[Path]:
    """The compressed runs in a directory (run-XX.json), in order."""
    return sorted(path.glob("run-*.json"))
