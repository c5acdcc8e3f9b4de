"""Claim C6 (sec. 6.4): compressed policies are not worse than the uncompressed ones.

    python -m lmsel.evaluation.compression_claims --out results/c6 [--runs 10] \\
        [--episodes 1000] [--rollouts 1000] [--test-episodes 1000] [--seed 0] [--jobs 2]

For the single-goal and the round-trip task at N = 50, M = 5 (the paper's setting): train
``--runs`` 4-D k-NN runs, compress each into the 19-parameter network, and evaluate both on
the same ``--test-episodes`` test episodes. The test is paired over the runs (run r's k-NN
mean error against run r's network, ``scipy.stats.ttest_rel``); C6 holds when the network is
not significantly worse (one-sided reading of the two-sided p < 0.05 with a positive
difference). Finished runs and compressions in ``--out`` are reused.

Writes c6.json, c6.md and the figures: fig6_knn_projections.png and
fig8_mlp_projections.png (decisions of run 0, single-goal, logged over ``--rollouts``
episodes), fig7_compressed_vs_uncompressed.png.
"""

from __future__ import annotations

import time
from pathlib import Path

from lmsel import __version__
from lmsel.compression.compress import compress, log_decisions
from lmsel.compression.mlp_policy import MlpPolicy, load_compressed
from lmsel.config import Config
from lmsel.evaluation.claims import experiment_parser, run_experiment
from lmsel.evaluation.evaluate import evaluate
from lmsel.evaluation.plots import plot_comparison, plot_projections
from lmsel.evaluation.stats import paired_test
from lmsel.features import FeatureSpec
from lmsel.io import write_json, write_text
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.policy_file import load_policy
from lmsel.learning.training import TrainingSpec, train
from lmsel.tasks import make_task

ALPHA = 0.05
TASKS = ("single-goal", "round-trip")


def run(
    out: Path,
    runs: int,
    episodes: int,
    rollouts: int,
    test_episodes: int,
    seed: int,
    jobs: int,
    quiet: bool = False,
) -> dict:
    base = Config().with_overrides(
        **{
            "world.n_landmarks": 50,
            "filter.capacity": 5,
            "learning.features": 4,
            "learning.episodes": episodes,
        }
    )
    timings, results, figure_rows = {}, {}, {}
    for task_name in TASKS:
        config = base.with_overrides(**{"task.name": task_name})
        knn_dir, mlp_dir = out / f"knn-{task_name}", out / f"mlp-{task_name}"
        start = time.perf_counter()
        train(
            TrainingSpec(config, task_name, seed, runs, knn_dir),
            jobs=jobs,
            resume=True,
            quiet=quiet,
        )
        timings[f"train_{task_name}_s"] = time.perf_counter() - start
        start = time.perf_counter()
        if len(list(mlp_dir.glob("run-*.json"))) < runs:
            compress(knn_dir, mlp_dir, rollouts=rollouts, jobs=jobs)
        timings[f"compress_{task_name}_s"] = time.perf_counter() - start
        start = time.perf_counter()
        knn = evaluate(config, task_name, str(knn_dir), test_episodes, seed, jobs)
        mlp = evaluate(config, task_name, str(mlp_dir), test_episodes, seed, jobs)
        timings[f"evaluate_{task_name}_s"] = time.perf_counter() - start
        test = paired_test(mlp.run_means, knn.run_means)
        worse = test.p_value < ALPHA and test.mean_difference > 0
        results[task_name] = {
            "knn": knn.to_dict(),
            "mlp": mlp.to_dict(),
            "paired_over_runs": {**test.to_dict(), "order": "mlp - knn"},
            "paired_over_episodes": paired_test(mlp.episode_errors, knn.episode_errors).to_dict(),
            "verdict": "not reproduced (compressed is worse)" if worse else "reproduced",
            "mlp_training": [
                load_compressed(p).manifest["training"] for p in sorted(mlp_dir.glob("run-*.json"))
            ],
        }
        figure_rows[f"{task_name}, N = 50, M = 5"] = [
            ("k-NN (uncompressed)", knn.summary.mean, knn.summary.ci95),
            ("network (19 parameters)", mlp.summary.mean, mlp.summary.ci95),
        ]
    figures = _figures(out, base, rollouts, seed, figure_rows)
    record = {
        "experiment": "claim C6",
        "version": __version__,
        "seed": seed,
        "runs": runs,
        "training_episodes": episodes,
        "rollouts": rollouts,
        "test_episodes": test_episodes,
        "config": base.to_dict(),
        "tasks": results,
        "figures": figures,
        "timings_s": timings,
    }
    write_json(out / "c6.json", record)
    write_text(out / "c6.md", render(record))
    return record


def _figures(out: Path, base: Config, rollouts: int, seed: int, rows: dict) -> list[str]:
    config = base.with_overrides(**{"task.name": "single-goal"})
    task = make_task(config)
    knn = load_policy(out / "knn-single-goal" / "run-00")
    features = FeatureSpec.for_scenario(knn.features.count, config, task)
    n_visible = float(knn.manifest["n_visible"])
    greedy = KnnPolicy("run-00", knn.q, features, n_visible, epsilon=0.0, record=True)
    knn_states, knn_actions = log_decisions(config, "single-goal", greedy, seed, 0, rollouts)
    compressed = load_compressed(out / "mlp-single-goal" / "run-00.json")
    network = MlpPolicy("run-00", compressed.theta, features, record=True)
    mlp_states, mlp_actions = log_decisions(config, "single-goal", network, seed, 0, rollouts)
    names = features.names
    paths = [
        plot_projections(
            [("k-NN policy", knn_states, knn_actions)],
            names,
            out / "fig6_knn_projections.png",
            f"Uncompressed policy, single-goal (run 0, {rollouts} rollouts)",
        ),
        plot_projections(
            [("19-parameter network", mlp_states, mlp_actions)],
            names,
            out / "fig8_mlp_projections.png",
            f"Compressed policy, single-goal (run 0, {rollouts} rollouts)",
        ),
        plot_comparison(
            rows, out / "fig7_compressed_vs_uncompressed.png", "Compressed against uncompressed"
        ),
    ]
    return [p.name for p in paths]


def render(record: dict) -> str:
    lines = [
        f"# Claim C6: compressed against uncompressed (lmsel {record['version']})",
        "",
        f"N = 50, M = 5, 4-D features; {record['runs']} runs x "
        f"{record['training_episodes']} training episodes; {record['rollouts']} logged "
        f"rollouts per run; {record['test_episodes']} test episodes; seed {record['seed']}.",
        "",
        "| task | k-NN [m] | network [m] | network - k-NN | paired t over runs | p | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for task_name, r in record["tasks"].items():
        k, m, t = r["knn"], r["mlp"], r["paired_over_runs"]
        lines.append(
            f"| {task_name} | {k['mean_error']:.3f} [{k['ci95'][0]:.3f}, {k['ci95'][1]:.3f}] | "
            f"{m['mean_error']:.3f} [{m['ci95'][0]:.3f}, {m['ci95'][1]:.3f}] | "
            f"{t['mean_difference']:+.3f} | {t['statistic']:+.2f} | {t['p_value']:.2g} | "
            f"{r['verdict']} |"
        )
    lines += [
        "",
        "Network fits (per run): train accuracy against the logged k-NN decisions, "
        "and agreement of scikit-learn's MLPClassifier (3 logistic hidden units, lbfgs):",
        "",
    ]
    for task_name, r in record["tasks"].items():
        acc = [f"{x['train_accuracy']:.3f}" for x in r["mlp_training"]]
        agree = [
            f"{x['cross_check'].get('agreement_with_ours', float('nan')):.3f}"
            for x in r["mlp_training"]
        ]
        lines.append(
            f"- {task_name}: accuracy {', '.join(acc)}; sklearn agreement {', '.join(agree)}"
        )
    lines += [
        "",
        *[f"![{f}]({f})" for f in record["figures"]],
        "",
        "Wall time [s]: " + ", ".join(f"{k} {v:.0f}" for k, v in record["timings_s"].items()),
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = experiment_parser(__doc__)
    parser.add_argument("--rollouts", type=int, default=1000)
    args = parser.parse_args(argv)
    return run_experiment(
        "c6",
        lambda: run(
            args.out,
            args.runs,
            args.episodes,
            args.rollouts,
            args.test_episodes,
            args.seed,
            args.jobs,
            args.quiet,
        ),
        args.out / "c6.md",
    )


if __name__ == "__main__":
    raise SystemExit(main())
