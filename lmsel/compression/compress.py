"""Compress a learned k-NN policy into a d-3-1 network (paper sec. 5.4).

1. Run the greedy k-NN policy for ``rollouts`` episodes (the paper's n = 1000) on
   decision-log seeds, disjoint from training and test seeds, and log every decision as a
   (state, action) pair.
2. Fit the network to these labels with full-batch iRprop+ on the mean cross-entropy, from
   ``restarts`` seeded initialisations; keep the lowest final loss.
3. Cross-check: scikit-learn's MLPClassifier with the same architecture (hidden_layer_sizes
   (3,), logistic, lbfgs, no L2 penalty) on the same data; both agreements are recorded.

The run's training config, task and N_visible come from its manifest, so the logged
decisions are those of the scenario the policy was trained for.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

from lmsel.compression.mlp_policy import save_compressed
from lmsel.compression.network import CrossEntropy, forward, parameter_count
from lmsel.compression.rprop import RpropSettings, irprop_plus
from lmsel.config import from_mapping
from lmsel.errors import UserError
from lmsel.io import atomic_write
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.policy_file import load_policy, run_dirs, sha256_of
from lmsel.seeding import Purpose, episode_seed
from lmsel.tasks import episode_function, make_task

RESTARTS = 5


def log_decisions(
    config, task_name: str, selector, seed: int, run: int, rollouts: int, runner=None
):
    """(states (n, d), actions (n,) bool) of ``rollouts`` episodes of a recording selector.

    ``runner`` is None for the numpy engine, else a factory ``runner(config, task, selector)
    -> (seed -> EpisodeResult)`` (lmsel.native.engine.FirmwareRunner, injected from above);
    the firmware calls a k-NN selector back at every decision, so it records as it would."""
    task = make_task(config, task_name)
    episode = episode_function(config, task, selector, runner)
    states, actions = [], []
    for i in range(rollouts):
        episode(episode_seed(seed, Purpose.DECISION_LOG, i, run=run))
        states += selector.states
        actions += selector.actions
    return np.array(states).reshape(-1, selector.features.count), np.array(actions, dtype=bool)


def save_decisions(path: Path, states: np.ndarray, actions: np.ndarray) -> Path:
    """Logged decisions as an .npz (never pickle): states (n, d) and actions (n,) bool."""

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez(handle, states=states, actions=actions)

    return atomic_write(path, write)


def load_decisions(path) -> tuple[np.ndarray, np.ndarray]:
    """(states, actions) from a path or an open binary file."""
    with np.load(path, allow_pickle=False) as data:
        return np.array(data["states"]), np.array(data["actions"], dtype=bool)


def fit_network(
    states: np.ndarray,
    actions: np.ndarray,
    seed: int,
    run: int,
    restarts: int = RESTARTS,
    settings: RpropSettings | None = None,
):
    """Best of ``restarts`` iRprop+ fits; returns (theta, details)."""
    settings = settings or RpropSettings()
    objective = CrossEntropy(states, actions.astype(float))  # one workspace for every fit
    count = parameter_count(states.shape[1])
    best = None
    for restart in range(restarts):
        rng = np.random.default_rng(
            np.random.SeedSequence(
                seed, spawn_key=(int(Purpose.DECISION_LOG), run, 10**6 + restart)
            )
        )
        theta = rng.uniform(-0.5, 0.5, count)
        result = irprop_plus(objective, theta, settings)
        if best is None or result.loss < best.loss:
            best, chosen = result, restart
    accuracy = float(np.mean((forward(best.theta, states) >= 0.5) == actions))
    return best.theta, {
        "algorithm": "iRprop+",
        "loss": "mean binary cross-entropy",
        "final_loss": best.loss,
        "epochs": best.epochs,
        "restarts": restarts,
        "chosen_restart": chosen,
        "train_accuracy": accuracy,
        "settings": settings.__dict__,
    }


def sklearn_cross_check(states: np.ndarray, actions: np.ndarray, theta: np.ndarray, seed: int):
    """Agreement of scikit-learn's 3-hidden-unit logistic network (lbfgs) with ours."""
    import warnings

    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPClassifier

    if len(np.unique(actions)) < 2:
        return {"skipped": "only one action was logged"}
    model = MLPClassifier(
        hidden_layer_sizes=(3,),
        activation="logistic",
        solver="lbfgs",
        alpha=0.0,
        max_iter=2000,
        random_state=seed % (2**32),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(states, actions)
    theirs = model.predict(states).astype(bool)
    ours = forward(theta, states) >= 0.5
    return {
        "sklearn_train_accuracy": float(np.mean(theirs == actions)),
        "agreement_with_ours": float(np.mean(theirs == ours)),
        "sklearn_loss": float(model.loss_),
    }


def compress_run(
    run_dir: Path,
    out_path: Path,
    rollouts: int,
    runner=None,
    decisions_path: Path | None = None,
    source_name: str | None = None,
) -> Path:
    """Compress one run into ``out_path``; the logged decisions (the network's training data,
    Fig. 6) also go to ``decisions_path`` as an .npz of states and actions when given.
    ``source_name`` is what the file records as its source run (default: the path)."""
    loaded = load_policy(run_dir)
    manifest = loaded.manifest
    try:
        config = from_mapping(manifest["training_config"])
        task_name, seed, run = manifest["task"], int(manifest["seed"]), int(manifest["run"])
        n_visible = float(manifest["n_visible"])
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{run_dir}: manifest lacks the training details ({exc})") from None
    greedy = KnnPolicy(
        Path(loaded.name).name, loaded.q, loaded.features, n_visible, epsilon=0.0, record=True
    )
    states, actions = log_decisions(config, task_name, greedy, seed, run, rollouts, runner)
    if decisions_path is not None:
        save_decisions(decisions_path, states, actions)
    if not len(states):
        raise UserError(f"{run_dir}: the policy made no decision in {rollouts} rollouts")
    theta, training = fit_network(states, actions, seed, run)
    training.update(
        {
            "rollouts": rollouts,
            "decisions": len(states),
            "accept_share": float(actions.mean()),
            "cross_check": sklearn_cross_check(states, actions, theta, seed),
        }
    )
    source = {
        "run": source_name or str(run_dir),
        "manifest_sha256": sha256_of(Path(run_dir) / "policy.json"),
        "manifest": manifest,
    }
    return save_compressed(out_path, theta, loaded.features, training, source)


def compress(policy_dir: Path, out_dir: Path, rollouts: int = 1000, jobs: int = 1) -> list[Path]:
    """Compress every run of a training directory (or one run) into OUT/run-XX.json."""
    policy_dir, out_dir = Path(policy_dir), Path(out_dir)
    runs = [policy_dir] if (policy_dir / "policy.json").exists() else run_dirs(policy_dir)
    if not runs:
        raise UserError(f"{policy_dir}: no trained runs (run-XX/policy.json) inside")
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = [(run, out_dir / f"{run.name}.json") for run in runs]
    if jobs <= 1 or len(tasks) == 1:
        return [compress_run(run, out, rollouts) for run, out in tasks]
    return Parallel(n_jobs=jobs, backend="loky")(
        delayed(compress_run)(run, out, rollouts) for run, out in tasks
    )
