"""One piece of the reproduction: a pure function of its parameters and its inputs' files.

A piece never reads the store and never writes outside a private temporary folder: its
inputs arrive as ``{role: {file name: bytes}}`` and its outputs leave the same way. So a
piece computes the same bytes on any worker of any backend (a loky process here, a Dask
worker on another machine with no shared filesystem), and the scheduler alone decides what
is stored where.

Kinds (``params`` are JSON; every config is a full :meth:`Config.to_dict`):

* ``calibrate``: N_visible (and R_prior for a training) from calibration rollouts of one
  scenario; files ``calibration.json``;
* ``gain-threshold``: the information-gain threshold of one scenario and task (bisection over
  calibration rollouts), computed once for all of that policy's evaluation blocks; files
  ``threshold.json`` (the threshold as float.hex);
* ``train``: one Monte-Carlo training run; inputs ``calibration``; files ``policy.json``,
  ``policy.npz``, ``training_errors.npy`` (the k-NN policy format of lmsel.learning);
* ``compress``: one run compressed into the 19-parameter network (weighted distillation,
  CMA-ES search, guard: lmsel.compression.compress); inputs ``policy``; files
  ``compressed.json`` and ``decisions.npz`` (the logged greedy decisions: Fig. 6);
* ``decisions``: a compressed policy's decisions over rollouts (Fig. 8); inputs ``policy``;
* ``evaluate``: a block of test episodes of one policy in one scenario; inputs ``policy``
  and ``calibration`` for a learned one (k-NN, network, or the hindsight oracle over a
  k-NN), ``calibration`` for random (its N_visible), ``threshold`` for information gain;
  files ``episodes.npz`` (error, success, steps, integrated landmarks per episode, and for
  a policy that replaces the landmarks it evicted). Every
  policy runs on the piece's engine except information gain and the planner, which need
  the research filter and run on numpy (the planner's rollouts in C).
"""

from __future__ import annotations

import io
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from lmsel.compression.compress import compress_run, load_decisions, log_decisions, save_decisions
from lmsel.compression.mlp_policy import MlpPolicy, load_compressed, selector_of
from lmsel.compression.search import SearchSettings
from lmsel.config import Config, from_mapping
from lmsel.evaluation.evaluate import run_episodes
from lmsel.features import FeatureSpec
from lmsel.learning.policy_file import load_policy
from lmsel.learning.replacing_policy import scenario_selector
from lmsel.learning.training import TrainingSpec, train_run
from lmsel.native.engine import runner_for
from lmsel.native.planner import tuned_planner
from lmsel.native.search_runner import SearchRunner
from lmsel.selectors.calibration import (
    expected_visible,
    information_gain_threshold,
    prior_return,
)
from lmsel.selectors.heuristics import RandomSelector
from lmsel.selectors.information_gain import InformationGainSelector
from lmsel.selectors.oracle import HindsightOracle
from lmsel.selectors.registry import build_selector, effective_config
from lmsel.tasks import make_task
from lmsel.tasks.selection import replaces

Files = dict[str, bytes]
KINDS = ("calibrate", "gain-threshold", "train", "compress", "decisions", "evaluate")


def run_piece(kind: str, params: dict, inputs: dict[str, Files]) -> tuple[Files, float]:
    """Compute one piece; returns its files and the seconds it took on this worker.

    BLAS is held to one thread: the pieces are the parallelism, and a worker that also
    spawned BLAS threads would fight its neighbours for the same cores."""
    from threadpoolctl import threadpool_limits

    if kind not in KINDS:
        raise ValueError(f"unknown piece kind {kind!r}")
    start = time.perf_counter()
    with threadpool_limits(1), tempfile.TemporaryDirectory(prefix="lmsel-piece-") as tmp:
        folder = Path(tmp)
        for role, files in inputs.items():
            (folder / role).mkdir()
            for name, data in files.items():
                (folder / role / name).write_bytes(data)
        files = _KIND_FUNCTIONS[kind](params, folder)
    return files, time.perf_counter() - start


def _config(params: dict) -> Config:
    return from_mapping(params["config"])


def _runner(params: dict):
    """None for the numpy engine, else the firmware's engine (exact model or compiled C)."""
    engine = params.get("engine", "numpy")
    return runner_for(engine, params.get("scalar"))  # a numpy piece has no scalar


def _read(folder: Path, *names: str) -> Files:
    return {name: (folder / name).read_bytes() for name in names}


def _json_bytes(data) -> bytes:
    return (json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n").encode()


def _calibrate(params: dict, folder: Path) -> Files:
    config, task, seed, runner = _config(params), params["task"], params["seed"], _runner(params)
    episodes = config.learning.calibration_episodes
    n_visible = expected_visible(config, task, seed, episodes, runner)
    record = {"n_visible": n_visible}
    if params["prior"]:
        record["r_prior"] = prior_return(config, task, seed, n_visible, episodes, runner)
    return {"calibration.json": _json_bytes(record)}


def _gain_threshold(params: dict, folder: Path) -> Files:
    threshold = information_gain_threshold(_config(params), params["task"], params["seed"])
    return {"threshold.json": _json_bytes({"threshold": threshold.hex()})}


def _heuristic(params: dict, folder: Path, config: Config, task_name: str):
    """The heuristic selector of an evaluation piece, its calibrated quantity read from the
    piece's input (random: ``calibration``'s N_visible; information gain: ``threshold``)."""
    name = params["policy"]["name"]
    if name == "random":
        return RandomSelector(_calibration(folder)["n_visible"])
    if name == "information-gain":
        record = json.loads((folder / "threshold" / "threshold.json").read_text())
        threshold = float.fromhex(record["threshold"])
        return InformationGainSelector(threshold, config.robot.max_speed, config.robot.dt)
    return build_selector(name, config, task_name, params["seed"])


def _calibration(folder: Path) -> dict:
    return json.loads((folder / "calibration" / "calibration.json").read_text())


def _train(params: dict, folder: Path) -> Files:
    calibration = _calibration(folder)
    run = params["run"]
    spec = TrainingSpec(
        _config(params), params["task"], params["seed"], run + 1, folder / "out", _runner(params)
    )
    path = train_run(spec, run, calibration["n_visible"], calibration["r_prior"])
    return _read(path.parent, "policy.json", "policy.npz", "training_errors.npy")


def _compress(params: dict, folder: Path) -> Files:
    out = folder / "out"
    out.mkdir()
    runner = _runner(params)
    compress_run(
        folder / "policy",
        out / "compressed.json",
        params["rollouts"],
        runner,
        decisions_path=out / "decisions.npz",
        # not the temporary folder's name, which differs on every worker
        source_name="the train piece this piece.json names as input 'policy'",
        weighting=params["weighting"],
        search=SearchSettings(
            generations=params["search_generations"], episodes=params["search_episodes"]
        ),
        guard_episodes=params["guard_episodes"],
        search_runner=None if runner is None else SearchRunner(runner.engine, runner.scalar),
    )
    return _read(out, "compressed.json", "decisions.npz")


def _decisions(params: dict, folder: Path) -> Files:
    """The compressed policy's own decisions. On the firmware's engines the network decides
    in the callback with the firmware's arithmetic (SearchRunner), so it can record."""
    config = _config(params)
    compressed = load_compressed(folder / "policy" / "compressed.json")
    task = make_task(config, params["task"])
    features = FeatureSpec.for_scenario(compressed.features.names, config, task)
    network = MlpPolicy("network", compressed.theta, features, record=True)
    runner = _runner(params)
    if runner is not None:
        runner = SearchRunner(runner.engine, runner.scalar)
    states, actions = log_decisions(
        config, params["task"], network, params["seed"], params["run"], params["rollouts"], runner
    )
    save_decisions(folder / "decisions.npz", states, actions)
    return _read(folder, "decisions.npz")


def _evaluate(params: dict, folder: Path) -> Files:
    config, task_name = _config(params), params["task"]
    policy = params["policy"]
    engine, scalar = params.get("engine", "numpy"), params.get("scalar", "float")
    if policy["kind"] == "heuristic":
        selector = _heuristic(params, folder, config, task_name)
        config = effective_config(selector, config)
        tuning = getattr(selector, "tuning", None)
    else:
        tuning = None
        task = make_task(config, task_name)
        if policy["kind"] in ("knn", "oracle"):
            loaded = load_policy(folder / "policy")
            n_visible = _calibration(folder)["n_visible"]
            selector = scenario_selector("knn", loaded, config, task, n_visible)
            if policy["kind"] == "oracle":
                selector = HindsightOracle(selector)
        else:
            compressed = load_compressed(folder / "policy" / "compressed.json")
            selector = selector_of("network", compressed, config, task)
            if policy["kind"] == "planner":  # its margin tuned on calibration episodes
                given = {"samples": policy["samples"]}
                selector = tuned_planner(
                    "planner(network)", config, task_name, params["seed"], selector, given
                )
                tuning = selector.tuning
    start, count = params["start"], params["count"]
    rows = run_episodes(
        config, task_name, selector, params["seed"], range(start, start + count), engine, scalar
    )
    errors, success, steps, integrated, evicted = (np.array(c) for c in zip(*rows, strict=True))
    arrays = {
        "errors": errors.astype(float),
        "success": success.astype(bool),
        "steps": steps.astype(np.int64),
        "integrated": integrated.astype(np.int64),
    }
    if replaces(selector):  # only then: every other piece keeps its bytes
        arrays["evicted"] = evicted.astype(np.int64)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    files = {"episodes.npz": buffer.getvalue()}
    if tuning is not None:  # a tuned policy: what its calibration chose, for the report
        files["tuning.json"] = json.dumps(tuning.to_dict(), sort_keys=True).encode()
    return files


def load_episodes(data: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
        return {name: np.array(arrays[name]) for name in arrays.files}


def decisions_of(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    return load_decisions(io.BytesIO(data))


_KIND_FUNCTIONS = {
    "calibrate": _calibrate,
    "gain-threshold": _gain_threshold,
    "train": _train,
    "compress": _compress,
    "decisions": _decisions,
    "evaluate": _evaluate,
}
