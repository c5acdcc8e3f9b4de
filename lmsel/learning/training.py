"""Monte-Carlo training runs (paper sec. 3.3).

Every episode runs in a new random environment. The soft policy of eq. 14 picks the actions;
at the end each decision's (state, action) is labelled with its Monte-Carlo return (eq. 6 or
eq. 7, from :class:`lmsel.tasks.Task`) and inserted into the k-NN Q-function.

Seeds. Run r of a training with seed S uses the episodes
``SeedSequence(S).spawn(4)[TRAINING].spawn(runs)[r].spawn(episodes)[i]`` (built directly as
``episode_seed(S, TRAINING, i, run=r)``; the test-suite checks the two agree). Evaluation
episodes live under ``spawn(4)[EVALUATION]``: disjoint by construction. Calibration
(N_visible, R_prior) uses ``spawn(4)[CALIBRATION]``, shared by all runs.

Runs are independent processes (joblib, loky by default), so results do not depend on the
number of workers. Each run checkpoints atomically every ``learning.checkpoint_every``
episodes into one file, ``run-XX/checkpoint.npz``; ``resume=True`` continues from it and ends
bit-identical to an uninterrupted run. A training on logs (:mod:`lmsel.learning.log_training`)
is this same training with a runner whose episodes are windows of the logs.
"""

from __future__ import annotations

import io
import json
import os
import shutil
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lmsel import __version__
from lmsel.config import Config
from lmsel.errors import UserError, clipped, shown
from lmsel.features import FEATURE_SETS, REPLACEMENT_FEATURES, FeatureSpec, in_firmware
from lmsel.io import (
    atomic_write,
    finite_number,
    folder_held,
    make_dir,
    output_dir,
    read_npz,
    write_json,
)
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.policy_file import (
    ARRAYS,
    COMPRESSED_RUN,
    LOG_FIELDS,
    REPLACE_PREFIX,
    q_arrays_problem,
    save_policy,
)
from lmsel.learning.qfunction import KnnQ
from lmsel.learning.replacing_policy import knn_selector
from lmsel.progress import parallel, progress_bar
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors.calibration import expected_visible, prior_return
from lmsel.tasks import episode_function, make_task

CHECKPOINT = "checkpoint.npz"
FORMAT = "lmsel-training"  # training.json's format
LOG_FORMAT = "lmsel-log-training"  # the same, when the episodes were windows of a log
# The keys of TrainingSpec.provenance: a starting policy, and (LOG_FIELDS) a log's windows
PROVENANCE = {"start_from", *LOG_FIELDS}


@dataclass(frozen=True)
class TrainingSpec:
    config: Config
    task: str
    seed: int
    runs: int
    out: Path
    # Runs the episodes: None for the numpy engine, else a picklable factory
    # runner(config, task, policy) -> (seed -> EpisodeResult) with a ``name`` (the exact and c
    # engines of lmsel.native.engine, injected from above so that learning never imports them).
    runner: object = None
    # The policy file every run's Q-functions start from ({"file", "sha256"} of its manifest,
    # from starting_policy), or None: they start empty.
    start: dict | None = None

    @property
    def engine(self) -> str:
        return "numpy" if self.runner is None else self.runner.name

    @property
    def episodes(self) -> int:
        return self.config.learning.episodes

    @property
    def source(self) -> dict:
        """What a training on logs draws its windows from (its runner's ``source``: data,
        robots, horizon, stride, window count); empty in simulation."""
        return dict(getattr(self.runner, "source", {}))

    @property
    def provenance(self) -> dict:
        """What identifies the training besides task, seed, config and engine, and what its
        policy files record of it: the policy it started from, and on logs the windows."""
        return {**({"start_from": self.start} if self.start is not None else {}), **self.source}

    @property
    def record_format(self) -> str:
        return LOG_FORMAT if self.source else FORMAT

    def matches(self, record: dict, config_field: str = "config") -> bool:
        """Whether a saved record (training.json, or a policy manifest, whose config is in
        ``training_config``) is of this training: same task, seed, config, engine and, on
        logs, windows, and the same starting policy or none."""
        return self.difference(record, config_field) is None

    def difference(self, record: dict, config_field: str = "config") -> str | None:
        """The first thing in which a saved record differs from this training, as
        "FIELD: SAVED there, WANTED here" (a config field by its dotted name), or None. A
        record without an engine is of the numpy engine (its identity leaves it out)."""
        saved_engine = record.get("engine", "numpy")
        if saved_engine != self.engine:
            return f"engine: {saved_engine} there, {self.engine} here"
        identity = self.identity()
        keys = set(identity) | (PROVENANCE & set(record))  # a start this spec lacks differs
        for key in sorted(keys - {"engine"}):
            field = config_field if key == "config" else key
            if record.get(field) != identity.get(key):
                saved, wanted = record.get(field, _ABSENT), identity.get(key, _ABSENT)
                return _first_difference("" if key == "config" else key, saved, wanted)
        return None

    def identity(self) -> dict:
        """What a checkpoint or a finished run must match to be resumed or kept, in its JSON
        form (tuples become lists), so that it compares equal to what was saved."""
        return json.loads(
            json.dumps(
                {
                    "task": self.task,
                    "seed": self.seed,
                    "config": self.config.to_dict(),
                    **({"engine": self.engine} if self.runner is not None else {}),
                    **self.provenance,
                }
            )
        )


def _first_difference(name: str, saved, wanted) -> str:
    """Where two unequal JSON values first differ: a nested field by its dotted name."""
    if isinstance(saved, dict) and isinstance(wanted, dict):
        for key in sorted(set(saved) | set(wanted)):
            if saved.get(key, _ABSENT) != wanted.get(key, _ABSENT):
                field = f"{name}.{key}" if name else key
                return _first_difference(field, saved.get(key, _ABSENT), wanted.get(key, _ABSENT))
    return f"{name}: {_shown(saved)} there, {_shown(wanted)} here"


_ABSENT = object()  # a field one side lacks


def _shown(value) -> str:
    if value is _ABSENT:
        return "absent"
    return clipped(json.dumps(value), 60)


def run_dir(spec: TrainingSpec, run: int) -> Path:
    return spec.out / f"run-{run:02d}"


def calibrate(spec: TrainingSpec) -> tuple[float, float]:
    """(N_visible, R_prior) from calibration rollouts on the training's engine, shared by all
    runs."""
    config, task, seed = spec.config, spec.task, spec.seed
    episodes = config.learning.calibration_episodes
    cap = getattr(spec.runner, "calibration_episodes", None)  # a log holds so many windows
    episodes = cap(episodes) if cap is not None else episodes
    n_visible = expected_visible(config, task, seed, episodes, spec.runner)
    return n_visible, prior_return(config, task, seed, n_visible, episodes, spec.runner)


def qfunction_class(spec: TrainingSpec):
    """The Q-function class of the spec's engine: KnnQ, or the runner's twin of it (the k-NN
    C on the c engine; the same bits)."""
    return getattr(spec.runner, "qfunction", KnnQ)


def new_q(spec: TrainingSpec, r_prior: float, dim: int | None = None) -> KnnQ:
    """An empty Q-function of the learning config over ``dim`` features (default: the
    configured set's)."""
    lc = spec.config.learning
    return qfunction_class(spec)(
        len(FEATURE_SETS[lc.features]) if dim is None else dim,  # a set's key is not its size
        k=lc.k,
        k_min=lc.k_min,
        radius=lc.radius,
        r_prior=r_prior,
        rebuild_fraction=lc.rebuild_fraction,
    )


def _q_of_arrays(spec: TrainingSpec, arrays: dict, dim: int, r_prior: float) -> KnnQ:
    """A Q-function of the learning config holding ``arrays`` (points, actions, returns,
    static_count), valued with this training's ``r_prior`` where it knows too little."""
    lc = spec.config.learning
    return qfunction_class(spec).from_arrays(
        arrays,
        dim=dim,
        k=lc.k,
        k_min=lc.k_min,
        radius=lc.radius,
        r_prior=r_prior,
        rebuild_fraction=lc.rebuild_fraction,
    )


def _manifest_of(path) -> Path:
    """A policy's manifest: the file, or a run directory's policy.json."""
    path = Path(path)
    return path / "policy.json" if path.is_dir() else path


def starting_policy(path, config: Config) -> dict:
    """``--start-from FILE``: the k-NN policy file whose points every run begins with, checked
    against the training's config (one line naming the flag if it does not fit); its record
    for the training's identity."""
    from lmsel.learning.policy_file import load_policy, sha256_of

    try:
        loaded = load_policy(path)  # every defect of the file: one line naming it
    except UserError as exc:
        raise UserError(f"--start-from: {exc}") from None
    wanted = tuple(FEATURE_SETS[config.learning.features])
    if tuple(loaded.features.names) != wanted:
        raise UserError(
            f"--start-from: {path} learned over the features {', '.join(loaded.features.names)}, "
            f"this training over {', '.join(wanted)}"
        )
    if loaded.replacement is not None:
        if config.learning.replacement == "none":
            raise UserError(f"--start-from: {path} replaces landmarks, this training does not")
        if tuple(loaded.replacement.features.names) != REPLACEMENT_FEATURES:
            raise UserError(
                f"--start-from: {path}'s replacement decision learned over the features "
                f"{', '.join(loaded.replacement.features.names)}, this training's over "
                f"{', '.join(REPLACEMENT_FEATURES)}"
            )
    # the manifest's absolute path: './base/run-00', 'base/run-00/policy.json' or a link to
    # it are one starting policy to --resume, and it is found again from any directory
    manifest = _manifest_of(path).resolve()
    return {"file": str(manifest), "sha256": sha256_of(manifest)}


def initial_qs(spec: TrainingSpec, r_prior: float) -> dict:
    """A new run's Q-functions by prefix (``q_dims``): empty, or with ``spec.start`` the
    starting policy's points, actions and returns (its accept decision; and its replacement
    decision, when it has one, for a training that replaces). Their k, radius and prior are
    this training's; so the start changes only which experience the runs begin with."""
    qs = {prefix: new_q(spec, r_prior, dim) for prefix, dim in q_dims(spec.config).items()}
    if spec.start is None:
        return qs
    from lmsel.learning.policy_file import load_policy, sha256_of

    path = Path(spec.start["file"])
    if sha256_of(_manifest_of(path)) != spec.start["sha256"]:
        raise UserError(f"--start-from: {path} changed since the training began")
    loaded = load_policy(path)
    starts = {"": loaded.q}
    if loaded.replacement is not None:
        starts[REPLACE_PREFIX] = loaded.replacement.q
    for prefix, q in starts.items():
        qs[prefix] = _q_of_arrays(spec, q.to_arrays(), q_dims(spec.config)[prefix], r_prior)
    return qs


def q_dims(config: Config) -> dict[str, int]:
    """Array prefix -> feature count of each Q-function a run of ``config`` learns: the
    accept decision's (no prefix), and with learning.replacement the replacement decision's
    (its arrays prefixed as in policy files)."""
    lc = config.learning
    dims = {"": len(FEATURE_SETS[lc.features])}
    if lc.replacement != "none":
        dims[REPLACE_PREFIX] = len(REPLACEMENT_FEATURES)
    return dims


def make_policy(name: str, qs: dict, config: Config, task, n_visible: float,
                epsilon: float = 0.0, record: bool = False) -> KnnPolicy:  # fmt: skip
    """The selector over a run's Q-functions (``q_dims``' prefixes) in a scenario: a
    KnnPolicy, or with learning.replacement a ReplacingKnnPolicy."""
    features = FeatureSpec.for_scenario(config.learning.features, config, task)
    replacement = None
    if REPLACE_PREFIX in qs:
        replacement = (qs[REPLACE_PREFIX], FeatureSpec.for_scenario(REPLACEMENT_FEATURES,
                                                                     config, task))  # fmt: skip
    return knn_selector(name, qs[""], features, n_visible, replacement, epsilon, record)


def _save_checkpoint(path: Path, qs: dict, errors: list[float], meta: dict) -> None:
    arrays = {
        prefix + name: array for prefix, q in qs.items() for name, array in q.to_arrays().items()
    }
    arrays["errors"] = np.asarray(errors, dtype=float)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)

    atomic_write(path, write)


def _load_checkpoint(path: Path, spec: TrainingSpec, run: int):
    """(Q-functions by prefix, errors so far, meta) of a run's checkpoint; every defect
    (unreadable, another training's, arrays that do not fit together) is one UserError
    naming the file."""
    try:
        arrays = read_npz(path)
        meta = json.loads(bytes(arrays.pop("meta")).decode())
    except Exception as exc:  # any unreadable checkpoint is the same problem to the user
        raise UserError(f"{path}: unreadable checkpoint ({clipped(exc)})") from None
    if not isinstance(meta, dict):
        raise UserError(f"{path}: unreadable checkpoint (its meta is not a JSON object)")
    if meta.get("identity") != spec.identity() or meta.get("run") != run:
        raise UserError(f"{path}: checkpoint of a different training (config, task or seed)")
    for key in ("n_visible", "r_prior"):
        value = meta.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserError(
                f"{path}: checkpoint field {key!r} must be a number, got {shown(value)}"
            )
        if not finite_number(value):
            raise UserError(
                f"{path}: checkpoint field {key!r} must be finite, got {clipped(str(value), 40)}"
            )
    if not meta["n_visible"] > 0:  # as a policy file's manifest requires
        raise UserError(
            f"{path}: checkpoint field 'n_visible' must be > 0, got {shown(meta['n_visible'])}"
        )
    try:
        errors = arrays.pop("errors")
        if errors.ndim != 1 or errors.dtype.kind != "f" or not 0 < errors.size < spec.episodes:
            raise ValueError("errors do not fit the training")
        qs = {}
        for prefix, dim in q_dims(spec.config).items():
            own = {name: arrays[prefix + name] for name in ARRAYS}
            problem = q_arrays_problem(own, dim, prefix)
            if problem is not None:
                raise ValueError(problem)
            qs[prefix] = _q_of_arrays(spec, own, dim, meta["r_prior"])
    except (KeyError, ValueError, TypeError, IndexError, AttributeError) as exc:
        raise UserError(f"{path}: damaged checkpoint ({clipped(exc)})") from None
    return qs, list(errors), meta


def train_run(
    spec: TrainingSpec,
    run: int,
    n_visible: float,
    r_prior: float,
    resume: bool = False,
    progress=None,
) -> Path:
    """Train run ``run`` to ``spec.episodes`` episodes; returns its policy.json."""
    config, lc = spec.config, spec.config.learning
    task = make_task(config, spec.task)
    directory = run_dir(spec, run)
    make_dir(directory, "--out")
    checkpoint = directory / CHECKPOINT
    if resume and checkpoint.exists():
        qs, errors, meta = _load_checkpoint(checkpoint, spec, run)
        n_visible, r_prior = meta["n_visible"], meta["r_prior"]
    else:
        qs = initial_qs(spec, r_prior)
        errors = []
    meta = {"identity": spec.identity(), "run": run, "n_visible": n_visible, "r_prior": r_prior}
    policy = make_policy(f"run-{run:02d}", qs, config, task, n_visible, lc.epsilon, record=True)
    episode = episode_function(config, task, policy, spec.runner)
    for index in range(len(errors), spec.episodes):
        seed = episode_seed(spec.seed, Purpose.TRAINING, index, run=run)
        result = episode(seed)
        policy.learn(result.returns)
        errors.append(result.error)
        if progress is not None:
            progress(run, result.error)
        if (index + 1) % lc.checkpoint_every == 0 and index + 1 < spec.episodes:
            _save_checkpoint(checkpoint, qs, errors, meta)
    manifest = run_manifest(spec.task, spec.seed, run, spec.episodes, n_visible, errors,
                            spec.engine, config, spec.provenance)  # fmt: skip
    replacement = None
    if REPLACE_PREFIX in qs:
        replacement = (lc.replacement, qs[REPLACE_PREFIX], policy.replace_features)
    path = save_policy(directory, qs[""], policy.features, manifest, replacement)
    _save_errors(directory, errors)
    checkpoint.unlink(missing_ok=True)
    return path


def run_manifest(task: str, seed: int, run: int, episodes: int, n_visible: float,
                 errors: list[float], engine: str, config, provenance: dict) -> dict:  # fmt: skip
    """What a trained run's policy file records of how it was trained; ``provenance``: the
    policy it started from, and on logs the windows (``TrainingSpec.provenance``)."""
    return {
        "task": task,
        "seed": seed,
        "run": run,
        "episodes": episodes,
        "epsilon": config.learning.epsilon,
        "n_visible": n_visible,
        "training_error_last_100": float(np.mean(errors[-100:])),
        "engine": engine,
        "training_config": config.to_dict(),
        **provenance,
    }


def _save_errors(directory: Path, errors: list[float]) -> None:
    buffer = io.BytesIO()
    np.save(buffer, np.asarray(errors, dtype=float), allow_pickle=False)
    atomic_write(directory / "training_errors.npy", lambda tmp: tmp.write_bytes(buffer.getvalue()))


def train(
    spec: TrainingSpec, jobs: int = 1, resume: bool = False, quiet: bool = False
) -> list[Path]:
    """Train ``spec.runs`` independent runs; returns their policy.json paths in run order."""
    engine = getattr(spec.runner, "engine", "numpy")  # as --engine names it
    if spec.config.learning.replacement != "none" and engine != "numpy":
        raise UserError(
            f"--replacement {spec.config.learning.replacement}: learns on the numpy engine only "
            f"(the firmware's engines do not replace landmarks yet), not --engine {engine}"
        )
    features = spec.config.learning.features
    outside = [name for name in FEATURE_SETS[features] if not in_firmware(name)]
    if outside and engine != "numpy":
        raise UserError(
            f"--features {features}: feature {outside[0]!r} is computed on the numpy engine "
            f"only, not by the firmware of --engine {engine}"
        )
    output_dir(spec.out, "--out")  # checked now, made once the calibration has run
    if (spec.out / "policy.json").exists() or (spec.out / "policy.json").is_symlink():
        raise UserError(
            f"--out {spec.out}: a trained run (it holds policy.json), whose folder a training "
            "would fill with runs of its own; choose another --out"
        )
    if spec.out.is_dir() and any(COMPRESSED_RUN.fullmatch(p.name) for p in spec.out.iterdir()):
        raise UserError(
            f"--out {spec.out}: holds compressed networks (run-XX.json), beside which a "
            "training's run-XX/ would make --policy read one of the two; choose another --out"
        )
    invocation = spec.out / "training.json"
    record = {
        "format": spec.record_format,
        "lmsel_version": __version__,
        "runs": spec.runs,
        "episodes": spec.episodes,
        **spec.identity(),
    }
    if invocation.exists() or invocation.is_symlink():
        from lmsel.io import read_json

        if not resume:
            raise _already_trained(spec)
        previous = read_json(invocation, "training record (JSON)")
        if not isinstance(previous, dict) or previous.get("format") != spec.record_format:
            raise UserError(f"{invocation}: not the record of an lmsel training "
                            f"{'on logs' if spec.source else 'in simulation'}")  # fmt: skip
        difference = spec.difference(previous)
        if difference is not None:
            raise UserError(
                f"{spec.out}: holds another training ({difference}); resume it with its own "
                "settings, or choose another --out"
            )
    todo = [r for r in range(spec.runs) if not (resume and _finished(spec, r))]
    if resume:  # every checkpoint is read before anything is written
        for r in todo:
            checkpoint = run_dir(spec, r) / CHECKPOINT
            if checkpoint.exists() or checkpoint.is_symlink():
                _load_checkpoint(checkpoint, spec, r)
    # The calibration runs the first episodes: a scenario or an engine that cannot run them
    # fails here, before --out and its record exist (a record would block the rerun).
    n_visible, r_prior = calibrate(spec)
    before = _present(spec)
    make_dir(spec.out)
    with folder_held(spec.out):
        return _train_held(spec, jobs, resume, quiet, todo, record, before, n_visible, r_prior)


def _train_held(spec, jobs, resume, quiet, todo, record, before, n_visible, r_prior):
    """:func:`train` once --out is held: the record written, and the runs trained."""
    invocation = spec.out / "training.json"
    if not resume and (invocation.exists() or invocation.is_symlink()):
        raise _already_trained(spec)  # by a command that started after this one's check
    if resume:  # a resume that finished meanwhile may have done some of the runs
        todo = [r for r in todo if not _finished(spec, r)]
    write_json(invocation, record)
    bar = progress_bar(len(todo) * spec.episodes,
                       "train on logs" if spec.source else f"train {spec.task}", quiet)  # fmt: skip
    recent: deque[float] = deque(maxlen=100)

    def advance(run: int, error: float) -> None:
        recent.append(error)
        bar.update(1)
        bar.set_postfix(mean_error=f"{np.mean(recent):.3f} m", refresh=False)

    show = None if bar.disable else advance
    try:
        if jobs <= 1 or len(todo) <= 1:
            for r in todo:
                train_run(spec, r, n_visible, r_prior, resume, progress=show)
        else:
            arguments = [(spec, r, n_visible, r_prior, resume) for r in todo]
            parallel(jobs, train_run, arguments, show)
    except UserError:
        # Found only by running (a log window the filter cannot take): what this command
        # made goes, so that the fixed rerun is not refused as a training to --resume. An
        # interruption keeps it all: its checkpoints are what --resume continues.
        _remove_new(spec, before)
        raise
    finally:
        bar.close()
    return [run_dir(spec, r) / "policy.json" for r in range(spec.runs)]


def _already_trained(spec: TrainingSpec) -> UserError:
    return UserError(
        f"{spec.out}: already holds a training; pass --resume to continue it "
        "or choose another --out"
    )


def _present(spec: TrainingSpec) -> set[Path]:
    """The training's folder, its record and its runs' folders that exist now."""
    paths = [spec.out, spec.out / "training.json", *(run_dir(spec, r) for r in range(spec.runs))]
    return {path for path in paths if os.path.lexists(path)}


def _remove_new(spec: TrainingSpec, before: set[Path]) -> None:
    """Remove the training's folder, record and run folders made since ``before``
    (:func:`_present`); a folder that was there stays, and so does anything not lmsel's."""
    if spec.out not in before:
        shutil.rmtree(spec.out, ignore_errors=True)
        return
    if spec.out / "training.json" not in before:
        (spec.out / "training.json").unlink(missing_ok=True)
    for r in range(spec.runs):
        if run_dir(spec, r) not in before:
            shutil.rmtree(run_dir(spec, r), ignore_errors=True)


def _finished(spec: TrainingSpec, run: int) -> bool:
    """Whether run ``run`` is done: a policy of this training that loads whole. A damaged
    one (unreadable, edited, truncated arrays) is a one-line error, never retrained over."""
    from lmsel.learning.policy_file import load_policy, read_manifest

    path = run_dir(spec, run) / "policy.json"
    if not (path.exists() or path.is_symlink()):
        return False
    manifest = read_manifest(path)
    done = manifest.get("episodes") == spec.episodes and spec.matches(manifest, "training_config")
    if done:
        load_policy(path)  # the whole check: digest, arrays and their SHA-256
    return done
