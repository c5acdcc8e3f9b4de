"""Compress a k-NN policy learned on logs (``lmsel train --data``) on the logs' decisions.

:mod:`lmsel.compression.compress` distils on simulated episodes of the scenario a policy was
trained in; a policy trained on windows of a log has no simulated scenario, and its states
(the filter's on real observations) are not a simulation's. So here the decisions are
logged where it learned: every training window (cut again from ``training.json``) replayed
once by the greedy k-NN, its coins from ``Purpose.DECISION_LOG`` (window i: episode i of the
run), never a window of a robot it was not trained on. The fit is compress.py's (iRprop+
from its seeded restarts, the default value-gap weights, scikit-learn's cross-check).

Not done here, and recorded as such: compress.py's CMA-ES search (it runs candidates on the
firmware's simulated episodes; on logs each candidate would be every window on the numpy
engine). The guard replays the network on the same training windows with the same coins and
records both means; those windows overlap, so it gives no significance (the held-out robots
of a leave-one-robot-out run do, ``scripts/realdata_loro.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lmsel.compression.compress import fit_network, knn_values, sklearn_cross_check
from lmsel.compression.mlp_policy import MlpPolicy, save_compressed
from lmsel.compression.weighting import DEFAULT_WEIGHTING, UNIFORM, WEIGHTINGS, decision_weights
from lmsel.config import from_mapping
from lmsel.errors import UserError
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.log_training import training_windows, window_coins
from lmsel.learning.policy_file import load_policy, sha256_of
from lmsel.seeding import Purpose
from lmsel.tasks.replay import one_blas_thread, rescale_features, run_replay


def _replay_all(config, windows, selector, seed: int, run: int) -> tuple[np.ndarray, list]:
    """Every window once with its decision-log coins: the errors, and per window the
    (states, actions) a recording selector logged."""
    errors, logged = [], []
    for i, window in enumerate(windows):
        rescale_features(selector, config, window)
        coins = window_coins(seed, Purpose.DECISION_LOG, i, run, config)
        errors.append(run_replay(config, window, selector, coins).error)
        if getattr(selector, "record", False):
            logged.append((list(selector.states), list(selector.actions)))
    return np.array(errors), logged


def compressible(run_dir: Path):
    """The loaded policy of a log-trained run, or one line saying why it cannot be
    compressed here: a replacing policy (its network would silently drop the evictions)."""
    loaded = load_policy(run_dir)
    if loaded.replacement is not None:
        raise UserError(
            f"{run_dir}: replaces landmarks; compressing a replacing policy trained on logs is "
            "not built (use its k-NN form, or compress a replacing policy trained in simulation)"
        )
    return loaded


def compress_log_run(run_dir: Path, out_path: Path, weighting: str = DEFAULT_WEIGHTING) -> Path:
    """Distil the log-trained run in ``run_dir`` into the d-3-1 network file ``out_path``."""
    if weighting not in WEIGHTINGS:
        raise UserError(f"--weighting: must be one of {', '.join(WEIGHTINGS)}, got {weighting!r}")
    run_dir = Path(run_dir)
    loaded = compressible(run_dir)
    manifest = loaded.manifest
    try:
        config = from_mapping(manifest["training_config"])
        seed, run, n_visible = (
            int(manifest["seed"]),
            int(manifest["run"]),
            float(manifest["n_visible"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{run_dir}: manifest lacks the training details ({exc})") from None
    # the training's record: beside the runs, or inside a run shipped alone (lmsel/data's)
    record_dir = run_dir if (run_dir / "training.json").is_file() else run_dir.parent
    windows = training_windows(record_dir, config)
    greedy = KnnPolicy(run_dir.name, loaded.q, loaded.features, n_visible, epsilon=0.0, record=True)
    with one_blas_thread():
        knn_errors, logged = _replay_all(config, windows, greedy, seed, run)
        states = np.array([s for states, _ in logged for s in states]).reshape(
            -1, loaded.features.count
        )
        actions = np.array([a for _, actions in logged for a in actions], dtype=bool)
        if not len(states):
            raise UserError(f"{run_dir}: the policy made no decision on its training windows")
        values = knn_values(loaded.q, states)
        weights = decision_weights(weighting, values)
        theta, training = fit_network(
            states, actions, seed, run, weights=None if weighting == UNIFORM else weights
        )
        network = MlpPolicy("distilled", theta, loaded.features)
        network_errors, _ = _replay_all(config, windows, network, seed, run)
    training.update(
        {
            "decisions_from": "each training window of the log, replayed once by the greedy k-NN",
            "windows": len(windows),
            "decisions": len(states),
            "accept_share": float(actions.mean()),
            "cross_check": sklearn_cross_check(states, actions, theta, seed),
            "weighting": weighting,
            "search": "not run on logs",
            "guard_on_training_windows": {
                "windows": len(windows),
                "knn_mean": float(knn_errors.mean()),
                "network_mean": float(network_errors.mean()),
                "windows_network_worse": int(np.sum(network_errors > knn_errors)),
                "windows_network_better": int(np.sum(network_errors < knn_errors)),
                "note": "overlapping windows of the training robots: no significance",
            },
        }
    )
    source = {
        "run": str(run_dir),
        "manifest_sha256": sha256_of(run_dir / "policy.json"),
        "manifest": manifest,
    }
    return save_compressed(Path(out_path), theta, loaded.features, training, source)
