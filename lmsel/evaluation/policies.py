"""What ``--policy`` names: a heuristic, one trained run, or a whole training directory."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.features import FeatureSpec
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.policy_file import load_policy, run_dirs
from lmsel.selectors.calibration import expected_visible
from lmsel.selectors.registry import HEURISTICS, build_selector
from lmsel.tasks import make_task


@dataclass
class PolicyGroup:
    """One policy as the user named it: a heuristic (one member) or the runs of a training."""

    label: str
    members: list  # (member name, selector)
    learned: bool


def resolve(spec: str, config: Config, task_name: str, seed: int) -> PolicyGroup:
    if spec in HEURISTICS:
        return PolicyGroup(spec, [(spec, build_selector(spec, config, task_name, seed))], False)
    path = Path(spec)
    if not path.exists():
        raise UserError(
            f"unknown policy {spec!r}: neither a heuristic ({', '.join(HEURISTICS)}) nor a path"
        )
    if path.is_dir() and not (path / "policy.json").exists():
        runs = run_dirs(path)
        if not runs:
            raise UserError(f"{path}: no trained runs (run-XX/policy.json) inside")
    else:
        runs = [path]
    task = make_task(config, task_name)
    n_visible = expected_visible(config, task_name, seed)
    members = []
    for run in runs:
        loaded = load_policy(run)
        features = FeatureSpec.for_scenario(loaded.features.count, config, task)
        name = Path(loaded.name).name
        members.append((name, KnnPolicy(name, loaded.q, features, n_visible, epsilon=0.0)))
    label = path.name if path.name not in ("policy.json", "") else path.parent.name
    return PolicyGroup(label, members, True)
