"""Compress a learned k-NN policy into a d-3-1 network (paper sec. 5.4).

1. Run the greedy k-NN policy for ``rollouts`` episodes (the paper's n = 1000) on
   decision-log seeds, disjoint from training and test seeds, and log every decision as a
   (state, action) pair, with the k-NN's two action values at that state.
2. Distil: fit the network to these labels with full-batch iRprop+ on the mean
   cross-entropy, each decision weighted (``lmsel.compression.weighting``: by default by
   its value gap |Q(s, accept) - Q(s, reject)|), from ``restarts`` seeded initialisations;
   keep the lowest final loss.
3. Cross-check: scikit-learn's MLPClassifier with the same architecture (hidden_layer_sizes
   (3,), logistic, lbfgs, no L2 penalty) on the same data; both agreements are recorded.
4. Search: CMA-ES from the distilled parameters on the mean episode error of a fixed set of
   decision-log episodes (``lmsel.compression.search``).
5. Guard: the k-NN, the distilled and the searched network on further decision-log
   episodes, paired; whether the network lost is recorded (and printed by the CLI).

Decision-log episodes of run r, by index: ``0 .. rollouts - 1`` are logged for the fit,
``SEARCH_FIRST + i`` are the search's, ``GUARD_FIRST + i`` the guard's; no test episode is
ever used. The run's training config, task and N_visible come from its manifest, so the
logged decisions are those of the scenario the policy was trained for.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lmsel.compression.mlp_policy import (
    CompressedReplacement,
    MlpPolicy,
    ReplacingMlpPolicy,
    parameters_to_json,
    save_compressed,
)
from lmsel.compression.network import CrossEntropy, forward, parameter_count
from lmsel.compression.rprop import RpropSettings, irprop_plus
from lmsel.compression.search import GUARD_EPISODES, SearchSettings, cma_search
from lmsel.compression.weighting import DEFAULT_WEIGHTING, UNIFORM, WEIGHTINGS, decision_weights
from lmsel.config import from_mapping
from lmsel.errors import UserError
from lmsel.io import atomic_write, folder_for_results, staged_folder
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.policy_file import check_runs_of_training, load_policy, run_dirs, sha256_of
from lmsel.learning.replacing_policy import knn_selector
from lmsel.progress import parallel, progress_bar
from lmsel.seeding import Purpose, episode_seed
from lmsel.student_t import t_interval
from lmsel.tasks import episode_function, make_task
from lmsel.tasks.selection import replaces

RESTARTS = 5
# Decision-log episode indices of the search and the guard: above every logged rollout
# (at most LIMITS' 10^6) and above the fit's restart keys (10^6 + restart).
SEARCH_FIRST = 2 * 10**6
GUARD_FIRST = 3 * 10**6
SEARCH_SEED_KEY = 4 * 10**6  # spawn-key index of the CMA-ES sampling stream
REPLACE_FIT_STREAM = 5 * 10**6  # spawn-key indices of the replacement network's restarts


def log_decisions(
    config, task_name: str, selector, seed: int, run: int, rollouts: int, runner=None
):
    """(states (n, d), actions (n,) bool) of ``rollouts`` episodes of a recording selector.

    ``runner`` is None for the numpy engine, else a factory ``runner(config, task, selector)
    -> (seed -> EpisodeResult)`` (lmsel.native.engine.FirmwareRunner, injected from above);
    the firmware calls a k-NN selector back at every decision, so it records as it would."""
    return log_all_decisions(config, task_name, selector, seed, run, rollouts, runner)[ACCEPT]


ACCEPT, REPLACE = "accept", "replace"  # the kinds of decision a policy makes


def log_all_decisions(
    config, task_name: str, selector, seed: int, run: int, rollouts: int, runner=None
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """:func:`log_decisions` per kind: {ACCEPT: (states, actions)}, and for a replacing
    selector also REPLACE: its replacement decisions (action True: evict)."""
    task = make_task(config, task_name)
    episode = episode_function(config, task, selector, runner)
    kinds = {ACCEPT: ("states", "actions", selector.features.count)}
    if replaces(selector):
        kinds[REPLACE] = ("replace_states", "replace_actions", selector.replace_features.count)
    logged = {kind: ([], []) for kind in kinds}
    for i in range(rollouts):
        episode(episode_seed(seed, Purpose.DECISION_LOG, i, run=run))
        for kind, (states, actions, _) in kinds.items():
            logged[kind][0].extend(getattr(selector, states))
            logged[kind][1].extend(getattr(selector, actions))
    return {
        kind: (np.array(states).reshape(-1, kinds[kind][2]), np.array(actions, dtype=bool))
        for kind, (states, actions) in logged.items()
    }


def save_decisions(
    path: Path, states: np.ndarray, actions: np.ndarray, values: np.ndarray | None = None
) -> Path:
    """Logged decisions as an .npz (never pickle): states (n, d) and actions (n,) bool, and
    the k-NN's values (n, 2: Q(s, reject), Q(s, accept)) when given."""
    arrays = {"states": states, "actions": actions}
    if values is not None:
        arrays["values"] = values

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)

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
    weights: np.ndarray | None = None,
    stream: int = 10**6,
):
    """Best of ``restarts`` iRprop+ fits, each decision weighted by ``weights`` (None: all
    alike); returns (theta, details). Restart r starts from the spawn key (DECISION_LOG,
    run, ``stream`` + r): the replacement network has a stream of its own."""
    settings = settings or RpropSettings()
    # one workspace for every fit
    objective = CrossEntropy(states, actions.astype(float), weights)
    count = parameter_count(states.shape[1])
    best = None
    for restart in range(restarts):
        rng = np.random.default_rng(
            np.random.SeedSequence(
                seed, spawn_key=(int(Purpose.DECISION_LOG), run, stream + restart)
            )
        )
        theta = rng.uniform(-0.5, 0.5, count)
        result = irprop_plus(objective, theta, settings)
        if best is None or result.loss < best.loss:
            best, chosen = result, restart
    accuracy = float(np.mean((forward(best.theta, states) >= 0.5) == actions))
    return best.theta, {
        "algorithm": "iRprop+",
        "loss": "mean binary cross-entropy" + ("" if weights is None else ", weighted"),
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


def knn_values(q, states: np.ndarray) -> np.ndarray:
    """(n, 2): the k-NN's Q(s, reject), Q(s, accept) at each logged state."""
    values = np.empty((len(states), 2))
    for i, state in enumerate(states):
        values[i] = q.query_one(state)
    return values


def episode_errors(config, task, selector, runner, seed: int, run: int, first: int, count: int):
    """Errors (count,) of decision-log episodes ``first .. first + count - 1`` of run ``run``."""
    episode = episode_function(config, task, selector, runner)
    return np.array(
        [episode(episode_seed(seed, Purpose.DECISION_LOG, first + i, run=run)).error
         for i in range(count)]
    )  # fmt: skip


def paired_difference(first: np.ndarray, second: np.ndarray) -> dict:
    """Mean of first - second over paired episodes with its 95% t-interval."""
    difference = np.asarray(first, float) - np.asarray(second, float)
    mean = float(difference.mean())
    sem = float(difference.std(ddof=1) / np.sqrt(difference.size)) if difference.size > 1 else 0.0
    if sem == 0.0:
        return {"mean": mean, "ci95": [mean, mean]}
    low, high = t_interval(difference.size - 1, mean, sem)
    return {"mean": mean, "ci95": [low, high]}


def verdict(difference: dict) -> str:
    """ "lost" when the network is worse beyond the 95% interval, "better" when better beyond
    it, else "tie"."""
    low, high = difference["ci95"]
    return "lost" if low > 0.0 else "better" if high < 0.0 else "tie"


def _no_progress(episodes: int) -> None:
    pass


def guard(
    config, task, knn, networks: dict, runner, seed: int, run: int, episodes: int,
    progress=_no_progress,
) -> dict:  # fmt: skip
    """The k-NN and each network (``{label: MlpPolicy}``) on the same ``episodes``
    decision-log episodes, paired: mean errors, network - k-NN with its 95% CI, verdict.
    ``progress(episodes)`` follows each policy's episodes."""
    knn_errors = episode_errors(config, task, knn, runner, seed, run, GUARD_FIRST, episodes)
    progress(episodes)
    record = {"episodes": episodes, "first_index": GUARD_FIRST, "knn_mean": knn_errors.mean()}
    for label, network in networks.items():
        errors = episode_errors(config, task, network, runner, seed, run, GUARD_FIRST, episodes)
        progress(episodes)
        difference = paired_difference(errors, knn_errors)
        record[label] = {
            "mean": float(errors.mean()),
            "minus_knn": difference,
            "verdict": verdict(difference),
        }
    record["knn_mean"] = float(record["knn_mean"])
    return record


def search_network(
    config, task, make_network, theta, search_runner, seed: int, run: int,
    settings: SearchSettings, progress=_no_progress,
):  # fmt: skip
    """CMA-ES from ``theta`` on the mean error of the search's decision-log episodes;
    ``make_network(name, theta)`` is the candidate selector of a parameter vector.
    ``progress(episodes)`` follows each candidate's episodes."""

    def objective(candidate: np.ndarray) -> float:
        network = make_network("candidate", candidate)
        errors = episode_errors(
            config, task, network, search_runner, seed, run, SEARCH_FIRST, settings.episodes
        )
        progress(settings.episodes)
        return float(errors.mean())

    key = np.random.SeedSequence(seed, spawn_key=(int(Purpose.DECISION_LOG), run, SEARCH_SEED_KEY))
    result = cma_search(objective, theta, settings, key)
    return result.theta, {
        "algorithm": "CMA-ES (cma " + _cma_version() + ")",
        "objective": "mean episode error over the search's decision-log episodes",
        "settings": settings.to_dict(),
        "first_index": SEARCH_FIRST,
        "seed_spawn_key": [int(Purpose.DECISION_LOG), run, SEARCH_SEED_KEY],
        "evaluations": result.evaluations,
        "start_error": result.start_value,
        "final_error": result.value,
        "best_by_generation": result.history,
    }


def _cma_version() -> str:
    import cma

    return str(cma.__version__).split()[0]


def compress_run(
    run_dir: Path,
    out_path: Path,
    rollouts: int,
    runner=None,
    decisions_path: Path | None = None,
    source_name: str | None = None,
    weighting: str = DEFAULT_WEIGHTING,
    search: SearchSettings | None = None,
    guard_episodes: int = GUARD_EPISODES,
    search_runner=None,
    progress=None,
) -> Path:
    """Compress one run into ``out_path``; the logged decisions (the network's training data,
    Fig. 6) also go to ``decisions_path`` as an .npz of states, actions and k-NN values when
    given. ``source_name`` is what the file records as its source run (default: the path).
    ``progress(episodes)`` follows the episodes it runs (:func:`episodes_of_run` in all).

    ``runner`` runs the logging and the guard (None: the numpy engine), ``search_runner`` the
    search's candidates (default ``runner``; lmsel.native.search_runner.SearchRunner spares a
    compile per candidate). ``search`` None is the default budget; 0 generations skip it."""
    if weighting not in WEIGHTINGS:
        raise UserError(f"--weighting: must be one of {', '.join(WEIGHTINGS)}, got {weighting!r}")
    search = SearchSettings() if search is None else search
    search_runner = runner if search_runner is None else search_runner
    progress = _no_progress if progress is None else progress
    loaded = _loaded_for(run_dir, runner, search_runner)
    replacement = loaded.replacement
    manifest = loaded.manifest
    try:
        config = from_mapping(manifest["training_config"])
        task_name, seed, run = manifest["task"], int(manifest["seed"]), int(manifest["run"])
        n_visible = float(manifest["n_visible"])
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{run_dir}: manifest lacks the training details ({exc})") from None
    name = Path(loaded.name).name
    pair = None if replacement is None else (replacement.q, replacement.features)
    greedy = knn_selector(name, loaded.q, loaded.features, n_visible, pair, record=True)
    logged = log_all_decisions(config, task_name, greedy, seed, run, rollouts, runner)
    progress(rollouts)
    states, actions = logged[ACCEPT]
    if not len(states):
        raise UserError(f"{run_dir}: the policy made no decision in {rollouts} rollouts")
    values = knn_values(loaded.q, states)
    if decisions_path is not None:
        save_decisions(decisions_path, states, actions, values)
    distilled, training = _distil(states, actions, values, weighting, seed, run, rollouts)
    task = make_task(config, task_name)
    replace_distilled = None
    if replacement is not None:
        replace_states, replace_actions = logged[REPLACE]
        if not len(replace_states):
            raise UserError(f"{run_dir}: the policy made no replacement decision in "
                            f"{rollouts} rollouts")  # fmt: skip
        replace_distilled, training["replacement"] = _distil(
            replace_states, replace_actions, knn_values(replacement.q, replace_states),
            weighting, seed, run, rollouts, REPLACE_FIT_STREAM,
        )  # fmt: skip
    count = loaded.features.count
    split = parameter_count(count)  # the accept network's parameters come first

    def make_network(label: str, theta: np.ndarray) -> MlpPolicy:
        if replacement is None:
            return MlpPolicy(label, theta, loaded.features)
        return ReplacingMlpPolicy(label, theta[:split], loaded.features, theta[split:],
                                  replacement.features)  # fmt: skip

    start = distilled if replacement is None else np.concatenate([distilled, replace_distilled])
    theta, found = search_network(config, task, make_network, start, search_runner, seed, run,
                                  search, progress)  # fmt: skip
    training["distilled_parameters"] = parameters_to_json(distilled, count)
    if replacement is not None:
        training["replacement"]["distilled_parameters"] = parameters_to_json(
            replace_distilled, replacement.features.count
        )
    training["search"] = found
    if guard_episodes > 0:
        training["guard"] = guard(
            config,
            task,
            greedy_selector(loaded, n_visible),
            {"distilled": make_network("distilled", start),
             "searched": make_network("searched", theta)},
            runner,
            seed,
            run,
            guard_episodes,
            progress,
        )  # fmt: skip
    source = {
        "run": source_name or str(run_dir),
        "manifest_sha256": sha256_of(Path(run_dir) / "policy.json"),
        "manifest": manifest,
    }
    compressed_replacement = None
    if replacement is not None:
        compressed_replacement = CompressedReplacement(
            replacement.proposer, theta[split:], replacement.features
        )
    return save_compressed(out_path, theta[:split], loaded.features, training, source,
                           compressed_replacement)  # fmt: skip


def _distil(states, actions, values, weighting: str, seed: int, run: int, rollouts: int,
            stream: int = 10**6) -> tuple[np.ndarray, dict]:  # fmt: skip
    """The network fitted to one kind of logged decisions, and what the file records of it."""
    weights = decision_weights(weighting, values)
    distilled, training = fit_network(
        states, actions, seed, run, weights=None if weighting == UNIFORM else weights,
        stream=stream,
    )  # fmt: skip
    training.update(
        {
            "rollouts": rollouts,
            "decisions": len(states),
            "accept_share": float(actions.mean()),
            "cross_check": sklearn_cross_check(states, actions, distilled, seed),
            "weighting": weighting,
            "weight_summary": {
                "max": float(weights.max()),
                "zero_share": float(np.mean(weights == 0.0)),
            },
        }
    )
    return distilled, training


def greedy_selector(loaded, n_visible: float) -> KnnPolicy:
    """The run's greedy (evaluation) k-NN policy, not recording (replacing, if it is)."""
    pair = None if loaded.replacement is None else (loaded.replacement.q,
                                                     loaded.replacement.features)  # fmt: skip
    return knn_selector(Path(loaded.name).name, loaded.q, loaded.features, n_visible, pair)


def compress(
    policy_dir: Path,
    out_dir: Path,
    rollouts: int = 1000,
    jobs: int = 1,
    runner=None,
    weighting: str = DEFAULT_WEIGHTING,
    search: SearchSettings | None = None,
    guard_episodes: int = GUARD_EPISODES,
    search_runner=None,
    quiet: bool = True,
) -> list[Path]:
    """Compress every run of a training directory (or one run) into OUT/run-XX.json. Each run
    is one sequential job, so the files do not depend on ``jobs``. Unless ``quiet``, a bar on
    a terminal's stderr counts the episodes run (decision logs, search, guard)."""
    policy_dir, out_dir = Path(policy_dir), Path(out_dir)
    runs = [policy_dir] if (policy_dir / "policy.json").exists() else run_dirs(policy_dir)
    if not runs:
        raise UserError(f"{policy_dir}: no trained runs (run-XX/policy.json) inside")
    for run in runs:  # every run whole, and compressible here, before --out is made
        _loaded_for(run, runner, search_runner)
    if runs != [policy_dir]:  # and each one run of the training, as evaluate checks them
        check_runs_of_training(policy_dir, runs)
    tasks = [(run, out_dir / f"{run.name}.json") for run in runs]
    options = {
        "runner": runner,
        "weighting": weighting,
        "search": search,
        "guard_episodes": guard_episodes,
        "search_runner": search_runner,
    }
    total = len(tasks) * episodes_of_run(rollouts, search or SearchSettings(), guard_episodes)
    bar = progress_bar(total, "compress", quiet)
    show = None if bar.disable else bar.update
    try:
        # every run's file appears at the end, together: an interrupted compress leaves none
        # (a folder of some would evaluate as a policy of fewer runs)
        with folder_for_results(out_dir), staged_folder(out_dir) as stage:
            staged = [(run, stage / out.name, rollouts) for run, out in tasks]
            if jobs <= 1 or len(tasks) == 1:
                for arguments in staged:
                    compress_run(*arguments, **options, progress=show)
            else:
                parallel(jobs, compress_run, staged, show, options)
        return [out for _, out in tasks]
    finally:
        bar.close()


def _loaded_for(run_dir: Path, runner, search_runner):
    """The run's policy, refused in one line where these engines cannot compress it."""
    loaded = load_policy(run_dir)
    if loaded.replacement is not None and (runner is not None or search_runner is not None):
        raise UserError(
            f"{run_dir}: a replacing policy is compressed on the numpy engine (--engine "
            "numpy): the firmware's engines do not replace landmarks yet"
        )
    return loaded


def episodes_of_run(rollouts: int, search: SearchSettings, guard_episodes: int) -> int:
    """The episodes compress_run runs: the decision log, every search candidate's, and the
    guard's for the k-NN and both networks."""
    return rollouts + search.evaluations * search.episodes + 3 * guard_episodes
