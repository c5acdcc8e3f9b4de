"""The paper's claims C1-C3 (sec. 6.1), measured.

    python -m lmsel.evaluation.claims --out results/claims [--runs 10] [--episodes 1000] \\
        [--test-episodes 1000] [--seed 0] [--jobs 2]

Single-goal, N = 50, M = 10. Trains the 2-D, 4-D and 5-D k-NN policies (``--runs`` runs of
``--episodes`` each; finished runs in ``--out`` are reused), evaluates them and the heuristics
on the same ``--test-episodes`` test episodes (evaluation seeds, disjoint from training), and
tests:

* C1: the 4-D policy is better than equidistant: one-sample t-test of the runs' means against
  equidistant's mean, alpha = 0.05 (also reported for 2-D and 5-D, as the paper does);
* C2: the 4-D policy is better than the 2-D one: two-sample (Welch) t-test of the runs' means;
* C3: the 5-D policy is not different from the 4-D one: the same test, p >= 0.05 (the paper
  found no difference even at alpha = 0.25);
* and where the information-gain baseline stands.

Writes ``claims.json`` (every number, the config and the seeds) and ``claims.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from lmsel import __version__
from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.evaluation.evaluate import compare, evaluate
from lmsel.evaluation.stats import one_sample_test, two_sample_test
from lmsel.io import write_json, write_text
from lmsel.learning.training import TrainingSpec, train

ALPHA = 0.05
HEURISTICS = ("equidistant", "m-first", "random", "information-gain")


def run(
    out: Path,
    runs: int,
    episodes: int,
    test_episodes: int,
    seed: int,
    jobs: int,
    quiet: bool = False,
) -> dict:
    base = Config().with_overrides(
        **{"world.n_landmarks": 50, "filter.capacity": 10, "task.name": "single-goal"}
    )
    timings = {}
    trained = {}
    for features in (2, 4, 5):
        config = base.with_overrides(
            **{"learning.features": features, "learning.episodes": episodes}
        )
        directory = out / f"knn-{features}d"
        start = time.perf_counter()
        train(
            TrainingSpec(config, "single-goal", seed, runs, directory),
            jobs=jobs,
            resume=True,
            quiet=quiet,
        )
        timings[f"train_{features}d_s"] = time.perf_counter() - start
        trained[features] = directory
    groups = {}
    for name in [str(trained[f]) for f in (2, 4, 5)] + list(HEURISTICS):
        start = time.perf_counter()
        groups[name] = evaluate(base, "single-goal", name, test_episodes, seed, jobs)
        timings[f"evaluate_{Path(name).name}_s"] = time.perf_counter() - start
    knn = {f: groups[str(trained[f])] for f in (2, 4, 5)}
    equidistant = groups["equidistant"]

    def verdict(test, want_difference: bool, better: bool = True) -> str:
        significant = test.p_value < ALPHA
        if want_difference:
            ok = significant and (test.mean_difference < 0) == better
        else:
            ok = not significant
        return "reproduced" if ok else "not reproduced"

    claims = []
    for f in (4, 2, 5):
        test = one_sample_test(knn[f].run_means, equidistant.mean)
        claims.append(
            {
                "claim": "C1" if f == 4 else f"C1 ({f}-D)",
                "statement": f"{f}-D k-NN is better than equidistant",
                **test.to_dict(),
                "verdict": verdict(test, True),
            }
        )
    c2 = two_sample_test(knn[4].run_means, knn[2].run_means)
    claims.append(
        {
            "claim": "C2",
            "statement": "4-D k-NN is better than 2-D k-NN",
            **c2.to_dict(),
            "verdict": verdict(c2, True),
        }
    )
    c3 = two_sample_test(knn[5].run_means, knn[4].run_means)
    claims.append(
        {
            "claim": "C3",
            "statement": "5-D k-NN is not different from 4-D k-NN",
            **c3.to_dict(),
            "verdict": verdict(c3, False),
            "significant_at_0.25": c3.p_value < 0.25,
        }
    )
    gain = groups["information-gain"]
    ig = one_sample_test(knn[4].run_means, gain.mean)
    claims.append(
        {
            "claim": "information gain",
            "statement": "4-D k-NN vs information gain",
            **ig.to_dict(),
            "verdict": "better" if ig.p_value < ALPHA and ig.mean_difference < 0 else "not better",
        }
    )
    record = {
        "experiment": "claims C1-C3",
        "version": __version__,
        "seed": seed,
        "runs": runs,
        "training_episodes": episodes,
        "test_episodes": test_episodes,
        "config": base.to_dict(),
        "results": [g.to_dict() for g in groups.values()],
        "tests": compare(list(groups.values())),
        "claims": claims,
        "timings_s": timings,
    }
    write_json(out / "claims.json", record)
    write_text(out / "claims.md", render(record, groups))
    return record


def render(record: dict, groups: dict) -> str:
    lines = [
        f"# Claims C1-C3: single-goal, N = 50, M = 10 (lmsel {record['version']})",
        "",
        f"{record['runs']} runs x {record['training_episodes']} training episodes per feature "
        f"set, {record['test_episodes']} test episodes, seed {record['seed']}.",
        "",
        "| policy | mean error [m] | 95% CI | across |",
        "|---|---|---|---|",
    ]
    for name, g in groups.items():
        s = g.summary
        across = f"{len(g.members)} runs" if g.learned else f"{s.count} episodes"
        lines.append(
            f"| {Path(name).name} | {s.mean:.3f} | [{s.ci95[0]:.3f}, {s.ci95[1]:.3f}] | {across} |"
        )
    lines += [
        "",
        "| claim | statement | test | mean difference [m] | t | p | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in record["claims"]:
        lines.append(
            f"| {c['claim']} | {c['statement']} | {c['test']} | "
            f"{c['mean_difference']:+.3f} | {c['statistic']:+.2f} | {c['p_value']:.2g} "
            f"| {c['verdict']} |"
        )
    timing = ", ".join(f"{k} {v:.0f}" for k, v in record["timings_s"].items())
    lines += ["", f"Wall time [s]: {timing}.", ""]
    return "\n".join(lines)


def experiment_parser(doc: str) -> argparse.ArgumentParser:
    """The options every experiment module shares."""
    parser = argparse.ArgumentParser(
        description=doc, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--test-episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--quiet", action="store_true")
    return parser


def run_experiment(name: str, experiment, report: Path) -> int:
    """Run ``experiment()``, print its report; a user's mistake is one line and exit 2."""
    try:
        experiment()
    except UserError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    print(report.read_text())
    return 0


def main(argv=None) -> int:
    args = experiment_parser(__doc__).parse_args(argv)
    return run_experiment(
        "claims",
        lambda: run(
            args.out, args.runs, args.episodes, args.test_episodes, args.seed, args.jobs, args.quiet
        ),
        args.out / "claims.md",
    )


if __name__ == "__main__":
    raise SystemExit(main())
