"""A compressed policy: the d-3-1 network as a selector, and its JSON file.

The file is the interface the code generator reads. It holds the format version, the 3d + 7
parameters as exact round-trip text (``float.hex``), the feature set with its normalisation
bounds, the decision threshold, how the network was trained, and the source k-NN run's
manifest. Loading checks every part; a defect is one line naming the file (exit 2 in the CLI):
unknown top-level fields, an architecture that contradicts the parameter vector, inverted
feature bounds, and parameters that are not exactly ``float.hex`` text (``"0.5"`` would be
read by ``float.fromhex`` as 0.3125, so a parameter must be the canonical hex form of its
value, as ``float.hex`` writes it).

Format version 2 is a compressed *replacing* policy (issue 17): beside the accept decision's
network, ``replacement`` holds the replacement decision's d-3-1 network (its proposer,
architecture, feature set and parameters, checked like the first). Accept-only files stay
version 1, so an lmsel that reads only 1 refuses a replacing network by its version.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmsel import __version__
from lmsel.compression.network import HIDDEN, forward, parameter_count, unpack
from lmsel.errors import UserError, shown
from lmsel.features import FeatureSpec
from lmsel.io import same_json, write_json
from lmsel.learning.policy_file import COMPRESSED_RUN
from lmsel.learning.replacing_policy import PROPOSERS, farthest_behind
from lmsel.tasks import DecisionContext, EpisodeInfo
from lmsel.tasks.selection import Evict

FORMAT = "lmsel-mlp-policy"
FORMAT_VERSION = 1
REPLACING_VERSION = 2  # a compressed replacing policy
THRESHOLD = 0.5
# The largest parameter magnitude a file may hold: the features are clipped to [0, 1], so
# every sum of the network stays far inside float32 (a fit gives parameters below ~10^3)
PARAMETER_LIMIT = 2.0**100
FIELDS = (
    "format", "format_version", "lmsel_version", "architecture", "threshold", "features",
    "parameters", "training", "source", "replacement",
)  # fmt: skip
REPLACEMENT_FIELDS = {"proposer", "architecture", "features", "parameters"}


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
class CompressedReplacement:
    """The replacement decision's network: evict the proposer's candidate when >= 1/2."""

    proposer: str
    theta: np.ndarray
    features: FeatureSpec


@dataclass
class CompressedPolicy:
    name: str
    theta: np.ndarray
    features: FeatureSpec
    manifest: dict
    replacement: CompressedReplacement | None = None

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


class ReplacingMlpPolicy(MlpPolicy):
    """The compressed form of a ReplacingKnnPolicy: the accept network with a free slot; in
    a full filter, evict the proposer's candidate when the replacement network says >= 1/2.
    With ``record``, the replacement decisions are kept apart, as the k-NN form keeps them."""

    replaces = True
    proposer = "behind"  # farthest_behind names the candidate

    def __init__(self, name: str, theta: np.ndarray, features: FeatureSpec,
                 replace_theta: np.ndarray, replace_features: FeatureSpec,
                 record: bool = False):  # fmt: skip
        super().__init__(name, theta, features, record)
        self.replace_theta = np.asarray(replace_theta, dtype=float)
        self.replace_features = replace_features

    def reset(self, info: EpisodeInfo) -> None:
        super().reset(info)
        self.replace_states: list[np.ndarray] = []
        self.replace_actions: list[bool] = []

    def observed(self, step: int, ids, estimator) -> None:
        """The proposer reads the map as it is at the decision; no record is kept."""

    def decide(self, context: DecisionContext):
        if not context.estimator.is_full:
            return super().decide(context)
        state = self.replace_features(context)
        evict = bool(forward(self.replace_theta, state[None, :])[0] >= THRESHOLD)
        if self.record:
            self.replace_states.append(state)
            self.replace_actions.append(evict)
        return Evict(farthest_behind(context)) if evict else False


def selector_of(name: str, policy: CompressedPolicy, config, task) -> MlpPolicy:
    """The selector of a loaded compressed policy in a scenario (each feature set's bounds
    the scenario's): an MlpPolicy, or a ReplacingMlpPolicy."""
    features = FeatureSpec.for_scenario(policy.features.names, config, task)
    if policy.replacement is None:
        return MlpPolicy(name, policy.theta, features)
    replace = FeatureSpec.for_scenario(policy.replacement.features.names, config, task)
    return ReplacingMlpPolicy(name, policy.theta, features, policy.replacement.theta, replace)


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
    path: Path, theta: np.ndarray, features: FeatureSpec, training: dict, source: dict,
    replacement: CompressedReplacement | None = None,
) -> Path:  # fmt: skip
    record = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION if replacement is None else REPLACING_VERSION,
        "lmsel_version": __version__,
        "architecture": architecture(features.count),
        "threshold": THRESHOLD,
        "features": features.to_dict(),
        "parameters": parameters_to_json(theta, features.count),
        "training": training,
        "source": source,
    }
    if replacement is not None:
        record["replacement"] = {
            "proposer": replacement.proposer,
            "architecture": architecture(replacement.features.count),
            "features": replacement.features.to_dict(),
            "parameters": parameters_to_json(replacement.theta, replacement.features.count),
        }
    return write_json(path, record)


def _fail(path: Path, problem: str):
    raise CompressedPolicyError(f"{path}: {problem}")


def _hex_values(path: Path, values, where: str) -> list[float]:
    out = []
    for value in values:
        if not isinstance(value, str):
            _fail(path, f"{where}: parameters must be float.hex strings, got {shown(value)}")
        try:
            number = float.fromhex(value)
        except (ValueError, OverflowError):
            _fail(path, f"{where}: {value[:40]!r} is not a float.hex number")
        if not math.isfinite(number):
            _fail(path, f"{where}: parameter is {value[:40]} (NaN or Inf)")
        if abs(number) > PARAMETER_LIMIT:
            _fail(path, f"{where}: parameter {number:.3g} is beyond +-2^100 (lmsel's limit)")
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
    if type(version) is not int or version not in (FORMAT_VERSION, REPLACING_VERSION):
        _fail(
            path,
            f"format version {record.get('format_version')!r} is not supported "
            f"(this lmsel reads {FORMAT_VERSION} and {REPLACING_VERSION})",
        )
    unknown = [key for key in record if key not in FIELDS]
    if unknown:
        _fail(path, f"unknown field {unknown[0]!r} (edited, or not written by lmsel)")
    if record.get("threshold") != THRESHOLD or isinstance(record.get("threshold"), bool):
        _fail(path, f"threshold must be {THRESHOLD}")
    if not isinstance(record.get("lmsel_version"), str):
        _fail(path, "'lmsel_version' must be a string")
    for key in ("training", "source"):
        if key in record and not isinstance(record[key], dict):
            _fail(path, f"'{key}' must be a table")
    theta, spec = _network(path, record, "")
    replacement = None
    if version == REPLACING_VERSION:
        table = record.get("replacement")
        if not isinstance(table, dict) or set(table) != REPLACEMENT_FIELDS:
            _fail(path, "'replacement' must be a table of "
                  f"{', '.join(sorted(REPLACEMENT_FIELDS))}")  # fmt: skip
        if table["proposer"] not in PROPOSERS:
            _fail(path, f"'replacement.proposer' must be one of {', '.join(PROPOSERS)}, got "
                  f"{table['proposer']!r}")  # fmt: skip
        replace_theta, replace_spec = _network(path, table, "replacement.")
        replacement = CompressedReplacement(table["proposer"], replace_theta, replace_spec)
    elif "replacement" in record:
        _fail(path, f"'replacement' needs format version {REPLACING_VERSION}")
    _same_bounds_as_source(path, record, spec, replacement)
    return CompressedPolicy(path.stem, theta, spec, record, replacement)


def _same_bounds_as_source(path: Path, record: dict, spec: FeatureSpec,
                           replacement: CompressedReplacement | None) -> None:  # fmt: skip
    """A file's feature bounds are those of the k-NN run it was compressed from (its copy of
    that run's manifest, ``source.manifest``): every command normalises a policy by the
    scenario it runs in, as training did, and the bounds written here are that record, so a
    file whose bounds were edited is refused rather than read by some commands (verify, the
    export) and not by others (evaluate)."""
    source = record.get("source")
    manifest = source.get("manifest") if isinstance(source, dict) else None
    if not isinstance(manifest, dict):
        return  # compressed from no recorded run: nothing to compare with
    pairs = [("", spec, manifest.get("features"))]
    if replacement is not None:
        table = manifest.get("replacement")
        pairs.append(("replacement.", replacement.features,
                      table.get("features") if isinstance(table, dict) else None))  # fmt: skip
    for where, ours, recorded in pairs:
        if recorded is None:
            continue
        try:
            theirs = FeatureSpec.from_dict(recorded)
        except ValueError as exc:
            _fail(path, f"source.manifest.{where}{exc}")
        if ours.names != theirs.names:
            _fail(path, f"'{where}features' lists {', '.join(ours.names)}, its source run's "
                  f"(source.manifest) {', '.join(theirs.names)}: edited")  # fmt: skip
        for i, name in enumerate(ours.names):
            if (ours.low[i], ours.high[i]) != (theirs.low[i], theirs.high[i]):
                _fail(path, f"{where}feature {name!r}: bounds [{ours.low[i]}, {ours.high[i]}] "
                      f"differ from its source run's [{theirs.low[i]}, {theirs.high[i]}] "
                      "(source.manifest): edited")  # fmt: skip


def _network(path: Path, record: dict, where: str) -> tuple[np.ndarray, FeatureSpec]:
    """One network's parameters and feature set from its table (the file, or its
    ``replacement``); every defect one line naming the field (``where`` its prefix)."""
    try:
        spec = FeatureSpec.from_dict(record.get("features"))
    except ValueError as exc:
        _fail(path, f"{where}{exc}" if where else str(exc))
    count = spec.count
    for low, high, name in zip(spec.low, spec.high, spec.names, strict=True):
        if not low < high:
            _fail(path, f"{where}feature {name!r}: bounds must have low < high, got "
                  f"[{low}, {high}]")  # fmt: skip
    if not same_json(record.get("architecture"), architecture(count)):
        _fail(
            path,
            f"'{where}architecture' must be {json.dumps(architecture(count))} for {count} "
            f"features, got {json.dumps(record.get('architecture'))[:120]}",
        )
    p = record.get("parameters")
    if not isinstance(p, dict):
        _fail(path, f"'{where}parameters' is missing")
    if set(p) != {"w1", "b1", "w2", "b2"}:
        _fail(path, f"'{where}parameters' must hold exactly w1, b1, w2 and b2")
    w1 = p.get("w1")
    if (
        not isinstance(w1, list)
        or len(w1) != HIDDEN
        or any(not isinstance(row, list) or len(row) != count for row in w1)
    ):
        _fail(path, f"{where}w1 must be {HIDDEN} rows of {count} values")
    for name in ("b1", "w2"):
        if not isinstance(p.get(name), list) or len(p[name]) != HIDDEN:
            _fail(path, f"{where}{name} must hold {HIDDEN} values")
    values = (
        _hex_values(path, [v for row in w1 for v in row], f"{where}w1")
        + _hex_values(path, p["b1"], f"{where}b1")
        + _hex_values(path, p["w2"], f"{where}w2")
        + _hex_values(path, [p.get("b2")], f"{where}b2")
    )
    return np.array(values), spec


def compressed_files(path: Path) -> list[Path]:
    """The compressed runs in a directory (run-XX.json, as lmsel compress names them: a copy
    such as "run-00 (copy).json" is no run), in order."""
    return sorted(p for p in path.glob("run-*.json") if COMPRESSED_RUN.fullmatch(p.name))


def check_compressed_runs(folder: Path, policies: list[CompressedPolicy]) -> None:
    """The compressed runs of a folder are runs of one training, each in its own file: the
    run its source manifest records is the file's run-XX, and task, seed and training
    config are the first file's. A network copied in from another training was evaluated as
    one more run of this one, as a k-NN run would have been refused
    (lmsel.learning.policy_file.check_runs_of_training)."""
    first = None
    for policy in policies:
        source = policy.manifest.get("source")
        manifest = source.get("manifest") if isinstance(source, dict) else None
        if not isinstance(manifest, dict):
            continue  # compressed from no recorded run
        run = manifest.get("run")
        name = f"run-{run:02d}" if type(run) is int else f"run-{shown(run)}"
        if policy.name != name:
            raise CompressedPolicyError(
                f"{folder / policy.name}.json: holds a network of {name}, not of {policy.name}"
            )
        identity = {key: manifest.get(key) for key in ("task", "seed", "training_config")}
        if first is None:
            first = (policy.name, identity)
        for key, value in identity.items():
            if value != first[1][key]:
                raise CompressedPolicyError(
                    f"{folder / policy.name}.json: not a run of the training of "
                    f"{first[0]}.json (its source run's {key} differs)"
                )
