"""From command-line choices to a firmware spec: the policy file, the scenario, the type."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from lmsel.compression.mlp_policy import load_compressed
from lmsel.config import Config
from lmsel.errors import shown
from lmsel.exact.spec import (
    ExportError,
    FirmwareReplacement,
    FirmwareSpec,
    NoiseError,
    check_firmware_features,
    check_policy_features,
    firmware_spec,
)
from lmsel.features import FEATURE_SETS, FeatureSpec
from lmsel.io import decimal_integer, read_input
from lmsel.tasks import make_task

REFERENCE_POLICY = "reference_policy.json"


def reference_policy_path() -> Path:
    """The compressed policy shipped with lmsel (``make reference-policy`` retrains it)."""
    return Path(str(resources.files("lmsel.data") / REFERENCE_POLICY))


def spec_from_request(config: Config, policy: str | None, scalar: str) -> FirmwareSpec:
    """Load the policy (the reference one when None) and check it against the config."""
    path = Path(policy) if policy else reference_policy_path()
    compressed = load_compressed(path)
    names = compressed.features.names
    try:  # a feature the firmware lacks is the reason, whatever the configuration says
        check_firmware_features(compressed.features)
    except ExportError as exc:
        raise ExportError(f"{path}: {exc}") from None
    wanted = FEATURE_SETS[config.learning.features]
    if names != wanted and sorted(names) == sorted(wanted):
        raise ExportError(
            f"{path}: policy lists its features in another order ({', '.join(names)}) than "
            f"learning.features = {config.learning.features!r} gives ({', '.join(wanted)}): "
            "the network's inputs would be swapped"
        )
    if names != wanted:
        # no --allow-mismatch here: the firmware computes the configuration's features
        sets = [key for key, value in FEATURE_SETS.items() if value == names]
        hint = f" (its set: learning.features = {sets[0]!r}, by --config)" if sets else ""
        raise ExportError(
            f"{path}: policy uses {len(names)} features ({', '.join(names)}){hint} "
            f"but the configuration provides learning.features = {config.learning.features!r}; "
            "the firmware computes the configuration's features, so no option exports it "
            "with another set"
        )
    # The firmware normalises by the target's scenario, as `lmsel evaluate` does in it (the
    # file's bounds are its training scenario's: the same, unless --allow-mismatch lets
    # another target through, and then d_est's bound scales with the target's route); the
    # bounds a scenario fixes (the sensor's) must be the file's, whatever the flags.
    task = make_task(config)
    features = FeatureSpec.for_scenario(names, config, task)
    replacement = None
    try:
        check_policy_features(compressed.features, config, task, "policy")
        if compressed.replacement is not None:
            table = compressed.replacement
            check_policy_features(table.features, config, task, "replacement decision")
            replacement = FirmwareReplacement(
                table.proposer, FeatureSpec.for_scenario(table.features.names, config, task),
                tuple(table.theta),
            )  # fmt: skip
        return firmware_spec(
            config, task, features, compressed.theta, scalar, policy_name=path.name,
            replacement=replacement,
        )  # fmt: skip
    except NoiseError:
        raise  # the configuration's, not the policy's
    except ExportError as exc:
        raise ExportError(f"{path}: {exc}") from None


def spec_from_selector(
    config: Config, name: str, scalar: str, seed: int, random_seed: int = 0
) -> FirmwareSpec:
    """The firmware with the heuristic ``name`` built in (export --selector): "all" raises the
    capacity to N, random calibrates N_visible on ``seed``'s calibration episodes."""
    from lmsel.exact.selectors import FIRMWARE_HEURISTICS, heuristic_of
    from lmsel.exact.spec import heuristic_spec
    from lmsel.selectors.registry import build_selector, effective_config

    if name not in FIRMWARE_HEURISTICS:
        raise ExportError(
            f"--selector {shown(name)}: the firmware ships the heuristics "
            f"{', '.join(FIRMWARE_HEURISTICS)} (a learned policy goes in with --policy FILE.json)"
        )
    selector = build_selector(name, config, config.task.name, seed)
    config = effective_config(selector, config)
    task = make_task(config)
    heuristic = heuristic_of(config, task, selector, random_seed)
    return heuristic_spec(config, task, heuristic, scalar, built_in=True)


# What a firmware target fixes and a policy is trained for: (dotted config field, the option
# of `lmsel train` that sets it, or None when only --config does).
TARGET_FIELDS = (
    ("filter.capacity", "--capacity"),
    ("world.n_landmarks", "--landmarks"),
    ("robot.dt", None),
    ("sensor.max_range", None),
    ("sensor.fov", None),
    ("task.name", "--task"),
    ("learning.features", "--features"),
)


def _field(record: dict, dotted: str):
    """A training config's field, or None where a section is no table (an edited file)."""
    section, name = dotted.split(".")
    table = record.get(section)
    return table.get(name) if isinstance(table, dict) else None


def matching_policy_commands(config: Config, config_file: str | None = None) -> str:
    """The `lmsel train` + `lmsel compress` commands that make a policy for ``config``."""
    options = [
        f"--task {config.task.name}",
        f"--landmarks {config.world.n_landmarks}",
        f"--capacity {config.filter.capacity}",
        f"--features {config.learning.features}",
    ]
    if config_file:
        options.append(f"--config {config_file}")
    return (
        f"lmsel train {' '.join(options)} --out runs/knn && "
        "lmsel compress runs/knn --out runs/mlp (then --policy runs/mlp/run-00.json)"
    )


def check_policy_target(config: Config, policy: str | None, config_file: str | None = None) -> None:
    """Refuse a policy trained for another target than ``config`` (capacity, landmark count,
    dt, sensor range and field of view, task, feature set and bounds) in one line that names
    the field and prints the commands that would make a matching policy."""
    path = Path(policy) if policy else reference_policy_path()
    compressed = load_compressed(path)
    fix = matching_policy_commands(config, config_file)
    source = compressed.manifest.get("source")
    manifest = source.get("manifest") if isinstance(source, dict) else None
    trained = manifest.get("training_config") if isinstance(manifest, dict) else None
    if not isinstance(trained, dict):
        raise ExportError(
            f"--policy {path}: the policy records no training configuration to check against "
            f"the target (pass --allow-mismatch to export it anyway, or make one: {fix})"
        )
    ours = config.to_dict()
    for dotted, _option in TARGET_FIELDS:
        theirs, wanted = _field(trained, dotted), _field(ours, dotted)
        if theirs != wanted:
            raise ExportError(
                f"--policy {path}: trained with {dotted} = {theirs!r}, the target has "
                f"{wanted!r} (--allow-mismatch exports it anyway); a matching policy: {fix}"
            )
    expected = FeatureSpec.for_scenario(compressed.features.names, config, make_task(config))
    for i, name in enumerate(compressed.features.names):
        got = (compressed.features.low[i], compressed.features.high[i])
        want = (expected.low[i], expected.high[i])
        if got != want:
            # lmsel.exact.spec.check_policy_features refuses these whatever the flags
            fixed = compressed.features.features[i].bounds_from_scenario
            anyway = "" if fixed else " (--allow-mismatch exports it anyway)"
            raise ExportError(
                f"--policy {path}: normalises feature {name} to [{got[0]}, {got[1]}], the "
                f"target gives [{want[0]}, {want[1]}]{anyway}; a matching policy: {fix}"
            )


def with_id_map(spec: FirmwareSpec, path: str | None) -> FirmwareSpec:
    """The spec with the sensor-id map of a text file (entry i, separated by commas or white
    space, is the sensor id of landmark i); None keeps 0..N-1."""
    if path is None:
        return spec
    raw = read_input(
        Path(path), "sensor-id map (text)", lambda problem: ExportError(f"--id-map {problem}")
    )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ExportError(f"--id-map {path}: not UTF-8 text") from None
    ids = []
    for word in text.replace(",", " ").split():
        try:
            ids.append(decimal_integer(word))
        except ValueError:
            if word.isascii() and word.lstrip("+-").isdigit():  # beyond int()'s 4300 digits
                message = f"--id-map {path}: an id of {len(word):,} digits, beyond any marker's"
            else:
                message = f"--id-map {path}: {shown(word)} is not an integer (ASCII digits)"
            raise ExportError(message) from None
    return firmware_spec(
        spec.config, spec.task, spec.features, spec.theta, spec.scalar, spec.policy_name, ids,
        spec.heuristic, spec.replacement,
    )  # fmt: skip
