"""Deep RL against the paper's learner: PPO and DQN (stable-baselines3, default
hyperparameters) and the Monte-Carlo k-NN learner, at equal numbers of training episodes.

Needs the optional extra ``pip install 'lmsel[rl]'`` (stable-baselines3, torch CPU). The full
benchmark of issue 21 (single-goal, N=50, M=10, budgets 1000/3000/10000 episodes, 10 seeds,
1000 test episodes) is

    python benchmarks/bench_rl.py --budgets 1000 3000 10000 --seeds 10 --test-episodes 1000 \
        --jobs 2 --out results/bench-rl

Equal footing:

* Seed r of every learner trains on the same episodes, the training episodes of run r of
  ``lmsel train --seed 0`` (``episode_seed(0, TRAINING, i, run=r)``, i = 0 .. budget-1): the
  k-NN through ``lmsel.learning.training.train_run`` (eq. 14, epsilon 0.1, calibrated N_visible
  and R_prior, as ``lmsel train``), PPO and DQN through ``lmsel.gym`` with
  ``purpose="training", run=r``. Torch and SB3 are seeded with r.
* Each budget is a separate training from scratch (DQN's exploration schedule depends on the
  length of its training). Training stops after exactly ``budget`` finished episodes. DQN's
  ``total_timesteps`` is the budget times the mean number of decisions of an episode under a
  coin-flip policy (calibration episodes), and it continues past that (at its final
  exploration rate) until the budget's episodes are done. PPO's steps are not scheduled.
* Every learner is tested greedily (k-NN: epsilon 0; PPO, DQN: ``deterministic=True``) on the
  same test episodes, the evaluation episodes 0 .. T-1 of seed 0 (``lmsel evaluate --seed 0``).
* Reward: eq. 6 at the end, 0 before (``lmsel.gym``); all learners run on the same engine.

Output in --out: ``runs.jsonl`` (each finished training and test as it arrives; the same
command run again continues from it, and more --seeds add seeds), ``results.json`` (every
seed's test error, wall times, the config), ``errors.npz`` (every test episode's error),
``report.md`` (the table and which learner wins at which budget, with Welch's t-test across
seeds), ``figure.png`` (test error against training episodes, mean and 95% CI across seeds).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import _single_core  # noqa: F401  (first: BLAS on one thread per worker)
import numpy as np

LEARNERS = ("knn", "ppo", "dqn")
LABELS = {"knn": "MC k-NN (paper)", "ppo": "PPO (SB3 defaults)", "dqn": "DQN (SB3 defaults)"}
ROOT_SEED = 0


def scenario(args):
    from lmsel.gym import environment_config

    return environment_config(
        None, task=args.task, landmarks=args.landmarks, capacity=args.capacity, features=4
    )


def env_options(args, **extra) -> dict:
    return {
        "task": args.task,
        "landmarks": args.landmarks,
        "capacity": args.capacity,
        "features": 4,
        "engine": args.engine,
        "scalar": args.scalar,
        "seed": ROOT_SEED,
        **extra,
    }


# -- the deep RL learners ---------------------------------------------------------------------


def decisions_per_episode(args, episodes: int = 20) -> float:
    """The mean number of decisions of an episode under a coin-flip policy, on calibration
    episodes (disjoint from training and test): DQN's steps per episode, for its schedule."""
    from lmsel.gym import LandmarkSelectionEnv

    env = LandmarkSelectionEnv(**env_options(args, purpose="calibration"))
    total = 0
    for i in range(episodes):
        _, info = env.reset(seed=i)
        terminated = False
        while not terminated:
            coin = int(info["uniforms"][0] < 0.5) if info["decision"] >= 0 else 0
            _, _, terminated, _, info = env.step(coin)
        total += max(1, len(info["accepted"]))
    return total / episodes


def train_deep(learner: str, args, seed: int, budget: int, steps_per_episode: float):
    import gymnasium as gym
    import torch
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from lmsel.gym import LandmarkSelectionEnv

    torch.set_num_threads(1)

    class FromTheRunsFirstEpisode(gym.Wrapper):
        """SB3 resets with its own seed; training plays the run's episodes 0, 1, 2, ...
        (the unseeded resets of lmsel.gym), whatever that seed is."""

        def reset(self, *, seed=None, options=None):
            return self.env.reset(options=options)

    class StopAfterEpisodes(BaseCallback):
        def __init__(self, episodes: int):
            super().__init__()
            self.episodes, self.finished = episodes, 0

        def _on_step(self) -> bool:
            self.finished += int(np.sum(self.locals["dones"]))
            return self.finished < self.episodes

    env = FromTheRunsFirstEpisode(
        LandmarkSelectionEnv(**env_options(args, purpose="training", run=seed))
    )
    algorithm = {"ppo": PPO, "dqn": DQN}[learner]
    model = algorithm("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
    stop = StopAfterEpisodes(budget)
    planned = max(1, math.ceil(budget * steps_per_episode))
    model.learn(total_timesteps=planned, callback=stop)
    while stop.finished < budget:  # DQN past its schedule; PPO never gets here
        model.learn(total_timesteps=planned, callback=stop, reset_num_timesteps=False)
    return model, int(model.num_timesteps)


def test_deep(model, args) -> np.ndarray:
    """The greedy agent on test episodes 0 .. T-1, 32 at a time (one batched forward pass
    per step of the vector environment)."""
    from lmsel.gym import make_vector_env

    width = min(32, args.test_episodes)
    vector = make_vector_env(width, **env_options(args))
    errors = np.full(args.test_episodes, np.nan)
    observations, _ = vector.reset(seed=0)
    done = 0
    while done < args.test_episodes:
        actions, _ = model.predict(observations, deterministic=True)
        observations, _, terminated, _, infos = vector.step(actions)
        for k in np.flatnonzero(terminated):
            index = int(infos["episode_index"][k])
            if index < args.test_episodes:
                errors[index] = float(infos["error"][k])
                done += 1
    vector.close()
    return errors


# -- the paper's learner ----------------------------------------------------------------------


def train_and_test_knn(args, seed: int, budget: int, workdir: Path):
    from lmsel.evaluation.evaluate import evaluate
    from lmsel.learning.training import TrainingSpec, calibrate, train_run
    from lmsel.native.engine import FirmwareRunner

    config = scenario(args).with_overrides(**{"learning.episodes": budget})
    runner = FirmwareRunner(args.engine, args.scalar) if args.engine != "numpy" else None
    out = workdir / f"knn-{budget}"
    spec = TrainingSpec(config, args.task, ROOT_SEED, args.seeds, out, runner)
    start = time.perf_counter()
    n_visible, r_prior = calibrate(spec)
    policy = train_run(spec, seed, n_visible, r_prior)
    trained = time.perf_counter() - start
    group = evaluate(
        config, args.task, str(policy), args.test_episodes, ROOT_SEED, 1, args.engine, args.scalar
    )
    return group.members[0].errors, trained


# -- one piece of work, and the whole benchmark ----------------------------------------------


def run_one(learner: str, seed: int, budget: int, args, steps_per_episode: float, workdir: str):
    start = time.perf_counter()
    timesteps = None
    if learner == "knn":
        errors, trained = train_and_test_knn(args, seed, budget, Path(workdir))
    else:
        model, timesteps = train_deep(learner, args, seed, budget, steps_per_episode)
        trained = time.perf_counter() - start
        errors = test_deep(model, args)
    return {
        "learner": learner,
        "seed": seed,
        "budget": budget,
        "test_error": float(np.mean(errors)),
        "errors": errors,
        "train_seconds": trained,
        "total_seconds": time.perf_counter() - start,
        "train_timesteps": timesteps,
    }


def summarise(rows: list[dict], args) -> dict:
    from lmsel.evaluation.stats import summarize, two_sample_test

    table = {}
    for budget in args.budgets:
        cells = {}
        for learner in args.learners:
            means = [
                r["test_error"] for r in rows if (r["learner"], r["budget"]) == (learner, budget)
            ]
            s = summarize(means)
            cells[learner] = {"mean": s.mean, "ci95": list(s.ci95), "seeds": s.count, "runs": means}
        ranked = sorted(cells, key=lambda name: cells[name]["mean"])
        tests = []
        if len(args.seeds_list) > 1:
            for other in ranked[1:]:
                test = two_sample_test(cells[ranked[0]]["runs"], cells[other]["runs"])
                tests.append({"best": ranked[0], "other": other, **test.to_dict()})
        table[str(budget)] = {"learners": cells, "ranking": ranked, "tests_best_vs_other": tests}
    return table


def verdicts(table: dict, alpha: float = 0.05) -> list[str]:
    lines = []
    for budget, cell in table.items():
        best = cell["ranking"][0]
        beaten = [t["other"] for t in cell["tests_best_vs_other"] if t["p_value"] < alpha]
        tied = [t["other"] for t in cell["tests_best_vs_other"] if t["p_value"] >= alpha]
        text = f"{budget} training episodes: lowest mean test error {LABELS[best]}"
        if beaten:
            text += f"; significantly below {', '.join(LABELS[b] for b in beaten)}"
        if tied:
            text += f"; not significantly different from {', '.join(LABELS[t] for t in tied)}"
        if cell["tests_best_vs_other"]:
            text += f" (Welch's t-test across seeds, alpha {alpha})"
        lines.append(text + ".")
    return lines


def baselines(args) -> dict:
    """M-first and equidistant on the same test episodes (numpy engine: heuristics need the
    research engine's decision context)."""
    from lmsel.evaluation.evaluate import evaluate_policy

    config = scenario(args)
    return {
        name: evaluate_policy(config, args.task, name, args.test_episodes, ROOT_SEED).summary.mean
        for name in args.baselines
    }


def figure(table: dict, heuristics: dict, path: Path, args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    budgets = [int(b) for b in table]
    for shift, learner in zip((-0.03, 0.0, 0.03), args.learners, strict=False):
        means = [table[str(b)]["learners"][learner]["mean"] for b in budgets]
        low = [table[str(b)]["learners"][learner]["ci95"][0] for b in budgets]
        high = [table[str(b)]["learners"][learner]["ci95"][1] for b in budgets]
        x = [b * 10**shift for b in budgets]
        errors = np.nan_to_num([np.subtract(means, low), np.subtract(high, means)], nan=0.0)
        line = ax.errorbar(x, means, yerr=errors, marker="o", capsize=3, label=LABELS[learner])
        for b, xb in zip(budgets, x, strict=True):  # every seed, faint
            runs = table[str(b)]["learners"][learner]["runs"]
            ax.plot([xb] * len(runs), runs, ".", color=line[0].get_color(), alpha=0.35)
    for (name, value), style in zip(heuristics.items(), (":", "--"), strict=False):
        ax.axhline(value, color="grey", linestyle=style, label=f"{name} (heuristic)")
    every = [v for cell in table.values() for name in args.learners
             for v in cell["learners"][name]["runs"]] + list(heuristics.values())  # fmt: skip
    # log scale: the learners near 0.5 m and DQN near "never accept" differ 20-fold
    ax.set_yscale("log")
    ax.set_ylim(0.8 * min(every), 1.25 * max(every))
    ax.set_xscale("log")
    ax.set_xticks(budgets, [str(b) for b in budgets])
    ax.set_xlabel("training episodes")
    ax.set_ylabel(f"mean test error [m] ({args.test_episodes} test episodes)")
    ax.set_title(
        f"{args.task}, N={args.landmarks}, M={args.capacity}: mean and 95% CI over "
        f"{args.seeds} seeds\n(dots: each seed)",
        fontsize=10,
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(table, heuristics, args, wall, command, rows) -> str:
    lines = [
        "# Deep RL against the Monte-Carlo k-NN learner",
        "",
        f"`{command}`",
        "",
        f"{args.task}, N = {args.landmarks}, M = {args.capacity}, 4-D features, engine "
        f"{args.engine} ({args.scalar}); {args.seeds} seeds per learner and budget, "
        f"{args.test_episodes} test episodes (evaluation episodes 0..{args.test_episodes - 1} "
        f"of seed 0); {sum(r['total_seconds'] for r in rows) / 60:.0f} min of worker time over "
        f"all pieces, this invocation's wall time {wall / 60:.1f} min with {args.jobs} "
        "worker(s), machine load "
        f"(1, 5, 15 min) {', '.join(f'{v:.1f}' for v in os.getloadavg())} at the end.",
        "",
        "| training episodes | " + " | ".join(LABELS[name] for name in args.learners) + " |",
        "|---|" + "---|" * len(args.learners),
    ]
    for budget, cell in table.items():
        values = []
        for learner in args.learners:
            c = cell["learners"][learner]
            values.append(f"{c['mean']:.3f} [{c['ci95'][0]:.3f}, {c['ci95'][1]:.3f}]")
        lines.append(f"| {budget} | " + " | ".join(values) + " |")
    lines += ["", "Mean test error [m] over seeds, 95% CI across seeds in brackets."]
    if heuristics:
        lines += [
            "Heuristics on the same test episodes (numpy engine): "
            + ", ".join(f"{k} {v:.3f} m" for k, v in heuristics.items())
            + "."
        ]
    lines += ["", "## Which learner wins", ""] + [f"- {line}" for line in verdicts(table)]
    return "\n".join(lines) + "\n"


def read_log(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budgets", type=int, nargs="+", default=[1000, 3000, 10000])
    parser.add_argument("--seeds", type=int, default=10, help="seeds 0 .. S-1 per learner")
    parser.add_argument("--test-episodes", type=int, default=1000)
    parser.add_argument("--learners", default=",".join(LEARNERS))
    parser.add_argument("--task", default="single-goal")
    parser.add_argument("--landmarks", type=int, default=50)
    parser.add_argument("--capacity", type=int, default=10)
    parser.add_argument("--engine", default="c", choices=("numpy", "c"))
    parser.add_argument("--scalar", default="double", choices=("float", "double"))
    parser.add_argument("--baselines", default="m-first,equidistant", help="'' for none")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", default="results/bench-rl")
    args = parser.parse_args()
    args.learners = [name for name in args.learners.split(",") if name]
    unknown = set(args.learners) - set(LEARNERS)
    if unknown:
        parser.error(f"--learners: unknown {sorted(unknown)}; known: {', '.join(LEARNERS)}")
    args.baselines = [name for name in args.baselines.split(",") if name]
    args.seeds_list = list(range(args.seeds))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "python benchmarks/bench_rl.py " + " ".join(sys.argv[1:])
    start = time.perf_counter()
    steps_per_episode = decisions_per_episode(args)
    log = out / "runs.jsonl"  # one line per finished piece: a rerun continues from it
    # what the pieces' results depend on: not the budgets and seeds asked for (more may be
    # added), the workers, nor where the log lies (it may be moved, e.g. into results/)
    identity = {k: v for k, v in vars(args).items() if k not in ("budgets", "seeds", "jobs")}
    identity["seeds_list"] = None

    def same_run(row: dict) -> bool:
        theirs = {k: v for k, v in (row.get("identity") or {}).items() if k != "out"}
        ours = {k: v for k, v in json.loads(json.dumps(identity)).items() if k != "out"}
        return theirs == ours

    rows = [row for row in read_log(log) if same_run(row)]
    done = {(r["learner"], r["seed"], r["budget"]) for r in rows}
    work = [
        (learner, seed, budget)
        for seed in args.seeds_list  # seed by seed: an interrupted run has whole seeds
        for budget in sorted(args.budgets, reverse=True)
        for learner in args.learners
        if (learner, seed, budget) not in done
    ]
    rows = [r for r in rows if r["seed"] in args.seeds_list and r["budget"] in args.budgets]
    with tempfile.TemporaryDirectory(prefix="bench-rl-") as workdir, open(log, "a") as sink:
        from joblib import Parallel, delayed

        pieces = Parallel(n_jobs=args.jobs, backend="loky", return_as="generator_unordered")(
            delayed(run_one)(*piece, args, steps_per_episode, workdir) for piece in work
        )
        for row in pieces:
            row["errors"] = [float(e) for e in row["errors"]]
            sink.write(json.dumps({**row, "identity": identity}) + "\n")
            sink.flush()
            rows.append(row)
            print(row["learner"], row["seed"], row["budget"], f"{row['test_error']:.3f} m",
                  f"{row['total_seconds']:.0f} s", flush=True)  # fmt: skip
    rows.sort(key=lambda r: (r["budget"], r["learner"], r["seed"]))
    heuristics = baselines(args) if args.baselines else {}
    wall = time.perf_counter() - start
    table = summarise(rows, args)
    np.savez(
        out / "errors.npz",
        **{
            f"{r['learner']}-seed{r['seed']}-budget{r['budget']}": np.asarray(r["errors"])
            for r in rows
        },
    )
    record = {
        "command": command,
        "wall_seconds": wall,
        "jobs": args.jobs,
        "load_average_1_5_15_min": os.getloadavg(),
        "decisions_per_episode_coin_flip": steps_per_episode,
        "scenario": {
            "task": args.task,
            "landmarks": args.landmarks,
            "capacity": args.capacity,
            "features": 4,
            "engine": args.engine,
            "scalar": args.scalar,
            "test_episodes": args.test_episodes,
            "seeds": args.seeds,
            "budgets": args.budgets,
        },
        "table": table,
        "heuristics": heuristics,
        "verdicts": verdicts(table),
        "runs": [{k: v for k, v in r.items() if k not in ("errors", "identity")} for r in rows],
    }
    (out / "results.json").write_text(json.dumps(record, indent=1) + "\n")
    (out / "report.md").write_text(report(table, heuristics, args, wall, command, rows))
    figure(table, heuristics, out / "figure.png", args)
    print((out / "report.md").read_text())


if __name__ == "__main__":
    main()
