"""From command-line choices to a firmware spec: the policy file, the scenario, the type."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from lmsel.compression.mlp_policy import load_compressed
from lmsel.config import Config
from lmsel.exact.spec import ExportError, FirmwareSpec, firmware_spec
from lmsel.features import FEATURE_SETS
from lmsel.tasks import make_task

REFERENCE_POLICY = "reference_policy.json"


def reference_policy_path() -> Path:
    """The compressed policy shipped with lmsel (``make reference-policy`` retrains it)."""
    return Path(str(resources.files("lmsel.data") / REFERENCE_POLICY))


def spec_from_request(config: Config, policy: str | None, scalar: str) -> FirmwareSpec:
    """Load the policy (the reference one when None) and check it against the config."""
    path = Path(policy) if policy else reference_policy_path()
    compressed = load_compressed(path)
    count = compressed.features.count
    if compressed.features.names != FEATURE_SETS[config.learning.features]:
        raise ExportError(
            f"{path}: policy uses {count} features ({', '.join(compressed.features.names)}) "
            f"but the configuration provides learning.features = {config.learning.features}"
        )
    task = make_task(config)
    try:
        return firmware_spec(
            config, task, compressed.features, compressed.theta, scalar, policy_name=path.name
        )
    except ExportError as exc:
        raise ExportError(f"{path}: {exc}") from None
