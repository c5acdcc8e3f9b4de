"""What ``--policy`` names: a heuristic; a trained k-NN run (its directory or policy.json) or a
training directory; a compressed policy (run-XX.json) or a directory of them; the hindsight
oracle over any of these (``oracle``, over M-first, or ``oracle:base=POLICY``); the online
Monte-Carlo planner over any the c engine runs
(``planner[:samples=K][:seed=S][:margin=Z][:base=POLICY]``, base last: it takes the rest)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lmsel.compression.mlp_policy import (
    check_compressed_runs,
    compressed_files,
    load_compressed,
    selector_of,
)
from lmsel.config import Config
from lmsel.errors import UserError, shown
from lmsel.exact.selectors import FIRMWARE_HEURISTICS, not_on_firmware
from lmsel.learning.policy_file import check_runs_of_training, load_policy, run_dirs
from lmsel.learning.replacing_policy import scenario_selector
from lmsel.native.engine import runner_for
from lmsel.native.planner import PLANNER, PLANNER_PARAMETERS, tuned_planner
from lmsel.selectors.calibration import expected_visible
from lmsel.selectors.oracle import ORACLE, HindsightOracle
from lmsel.selectors.registry import HEURISTICS, build_selector, is_heuristic
from lmsel.selectors.tuning import parse_given
from lmsel.tasks import make_task


@dataclass
class PolicyGroup:
    """One policy as the user named it: a heuristic (one member) or the runs of a training."""

    label: str
    members: list  # (member name, selector)
    learned: bool


def check_engine(spec: str, engine: str) -> None:
    """Before any episode of any policy: a heuristic the firmware's engines do not ship,
    refused as the engine itself would refuse it, but without first building it
    (information gain calibrated its threshold for 15 s, and an earlier policy of the same
    command was evaluated, before the refusal)."""
    name = spec.partition(":")[0]
    if engine != "numpy" and is_heuristic(spec) and name not in FIRMWARE_HEURISTICS:
        raise UserError(not_on_firmware(engine, name))


def path_label(path: Path) -> str:
    """The label of a policy given by path in tables and JSON: its folder's or file's name
    (a run's, for .../run-00/policy.json)."""
    path = Path(path)
    return path.name if path.name not in ("policy.json", "") else path.resolve().parent.name


def resolve(
    spec: str,
    config: Config,
    task_name: str,
    seed: int,
    engine: str = "numpy",
    scalar: str = "float",
) -> PolicyGroup:
    """The policy ``spec`` names, for episodes on ``engine`` in ``scalar``. The calibration a
    policy needs (N_visible: the random heuristic's acceptance rate, a k-NN policy's where its
    Q-values tie) runs on that engine, as a training's and the reproduction's do; the planner
    is refused on the firmware's engines before its margin is tuned."""
    if spec.partition(":")[0] == ORACLE:
        return _oracle(spec, config, task_name, seed)
    if spec.partition(":")[0] == PLANNER:
        if engine != "numpy":
            raise UserError(
                f"--policy {spec}: the planner's episodes run on the numpy engine (it reads the "
                f"research filter; its rollouts run in C), not --engine {engine}"
            )
        return _planner(spec, config, task_name, seed)
    if is_heuristic(spec):
        selector = build_selector(spec, config, task_name, seed, runner_for(engine, scalar))
        return PolicyGroup(spec, [(spec, selector)], False)
    path = Path(spec)
    try:
        path.stat()
    except FileNotFoundError:
        if path.is_symlink():
            raise UserError(f"--policy {spec}: a broken link") from None
    except OSError as exc:  # a loop of links, a folder on the way one may not enter
        raise UserError(f"--policy {spec}: cannot read it ({exc.strerror})") from None
    if not path.exists():
        raise UserError(
            f"unknown policy {shown(spec)}: neither a heuristic ({', '.join(HEURISTICS)}) "
            "nor a path"
        )
    task = make_task(config, task_name)
    label = path_label(path)
    compressed = _compressed_members(path)
    if compressed is not None:
        policies = [load_compressed(file) for file in compressed]
        if path.is_dir():
            check_compressed_runs(path, policies)
        members = [(p.name, selector_of(p.name, p, config, task)) for p in policies]
        return PolicyGroup(label, members, True)
    training = path.is_dir() and not (path / "policy.json").exists()
    if training:
        runs = run_dirs(path)
        if not runs:
            raise UserError(
                f"{path}: no trained runs (run-XX/policy.json) or compressed runs "
                "(run-XX.json) inside"
            )
    else:
        runs = [path]
    loaded_runs = [load_policy(run) for run in runs]  # every file checked before any work
    if training:
        check_runs_of_training(path, runs)
    n_visible = expected_visible(config, task_name, seed, runner=runner_for(engine, scalar))
    members = []
    for loaded in loaded_runs:
        name = Path(loaded.name).name
        members.append((name, scenario_selector(name, loaded, config, task, n_visible)))
    return PolicyGroup(label, members, True)


def _base(spec: str, base_spec: str, config: Config, task_name: str, seed: int) -> PolicyGroup:
    """The base policy of an oracle or a planner (default M-first); its errors name ``spec``."""
    try:
        return resolve(base_spec or "m-first", config, task_name, seed)
    except UserError as error:
        raise UserError(f"--policy {spec}: {error}") from None


def _oracle(spec: str, config: Config, task_name: str, seed: int) -> PolicyGroup:
    """``oracle`` (over M-first) or ``oracle:base=POLICY``: one oracle per member of the base."""
    _, _, given = spec.partition(":")
    key, equals, base_spec = given.partition("=")
    if given and (key != "base" or not equals or not base_spec):
        raise UserError(f"--policy {spec}: the oracle takes base=POLICY (default m-first)")
    base = _base(spec, base_spec, config, task_name, seed)
    if any(isinstance(selector, HindsightOracle) for _, selector in base.members):
        raise UserError(f"--policy {spec}: the oracle's base cannot be an oracle")
    members = [(f"oracle({name})", HindsightOracle(selector)) for name, selector in base.members]
    label = ORACLE if not given else f"oracle({base.label})"
    if not given:
        members = [(ORACLE, members[0][1])]
    return PolicyGroup(label, members, base.learned)


def _planner(spec: str, config: Config, task_name: str, seed: int) -> PolicyGroup:
    """``planner[:samples=K][:seed=S][:margin=Z][:base=POLICY]``: one planner per member of
    the base, its margin tuned on calibration episodes unless given."""
    pairs, base_spec = [], ""
    rest = spec.partition(":")[2]
    while rest:
        if rest.startswith("base="):
            base_spec = rest.removeprefix("base=")
            if not base_spec:
                raise UserError(f"--policy {spec}: base= names no policy")
            break
        item, _, rest = rest.partition(":")
        pairs.append(item)
    given = parse_given(spec, PLANNER_PARAMETERS, pairs)
    if base_spec.partition(":")[0] in (PLANNER, ORACLE):
        raise UserError(
            f"--policy {spec}: the planner's base is a policy it finishes its futures with on "
            f"the c engine, not the {base_spec.partition(':')[0]}"
        )
    if is_heuristic(base_spec) and base_spec not in FIRMWARE_HEURISTICS:
        raise UserError(
            f"--policy {spec}: the planner finishes its futures on the c engine, whose base "
            f"is a compressed or a k-NN policy or one of {', '.join(FIRMWARE_HEURISTICS)}"
        )
    base = _base(spec, base_spec, config, task_name, seed)
    if any(not hasattr(selector, "decide") or hasattr(selector, "own_episodes")
           for _, selector in base.members):  # fmt: skip
        raise UserError(f"--policy {spec}: the planner's base cannot own its episodes")
    options = "[" + ",".join(f"{k}={v:g}" for k, v in given.items()) + "]" if given else ""
    members = []
    for name, selector in base.members:
        member = (f"planner({name})" if base_spec else PLANNER) + options
        members.append((member, tuned_planner(member, config, task_name, seed, selector, given)))
    label = (PLANNER if not base_spec else f"planner({base.label})") + options
    return PolicyGroup(label, members, base.learned)


def _compressed_members(path: Path) -> list[Path] | None:
    """The compressed policy files ``path`` names, or None if it names a k-NN policy."""
    if path.is_file():
        if path.suffix in (".npz", ".npy"):  # a run's arrays (policy.npz, checkpoint.npz, ...)
            raise UserError(
                f"{path}: arrays of a k-NN run, not a policy file; --policy takes the run's "
                f"folder ({path.parent}) or its policy.json"
            )
        if path.name == "training.json" and run_dirs(path.parent):
            raise UserError(
                f"{path}: the record of a training, not a policy file; --policy takes the "
                f"training's folder ({path.parent}) or one run's"
            )
        return None if path.name == "policy.json" else [path]
    if (path / "policy.json").exists():
        return None
    files = compressed_files(path)
    if files and run_dirs(path):
        raise UserError(
            f"{path}: holds both a k-NN training (run-XX/) and compressed networks "
            "(run-XX.json), and --policy would read only one of them; keep each in its own "
            "folder"
        )
    return files or None
