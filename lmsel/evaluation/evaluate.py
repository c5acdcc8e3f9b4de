"""Run policies over many episodes and summarise their error.

Episode i of an evaluation with seed S always uses ``episode_seed(S, EVALUATION, i)``: the same
landmarks and noise for every policy (paired comparisons) and for any number of workers. Test
episodes can never be training episodes: their spawn keys differ by purpose.

A learned policy is a group of independent training runs. As in the paper's Fig. 3 it is
reported as the mean over its runs with the 95% confidence interval across runs; each run's
own summary is kept too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations, pairwise

import numpy as np

from lmsel import __version__
from lmsel.config import Config
from lmsel.evaluation.policies import PolicyGroup, resolve
from lmsel.evaluation.stats import (
    Summary,
    one_sample_test,
    paired_test,
    summarize,
    two_sample_test,
)
from lmsel.native.engine import runner_for
from lmsel.progress import parallel
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors.registry import effective_config
from lmsel.tasks import episode_function, make_task


@dataclass
class PolicyEvaluation:
    """One selector on E episodes."""

    policy: str
    task: str
    seed: int
    config: Config  # as the policy ran (capacity raised to N for 'all')
    errors: np.ndarray
    success: np.ndarray
    steps: np.ndarray
    n_integrated: np.ndarray
    tuning: object = None  # a tuned baseline's lmsel.selectors.tuning.Tuning
    n_evicted: np.ndarray | None = None  # per episode, landmarks a replacing policy forgot
    summary: Summary = field(init=False)

    def __post_init__(self):
        self.summary = summarize(self.errors)

    @property
    def failures(self) -> int:
        return int((~self.success).sum())

    @property
    def mean_evicted(self) -> float:
        """Replacements per episode (0 for a policy that never evicts)."""
        if self.n_evicted is None or not self.n_evicted.size:
            return 0.0
        return float(self.n_evicted.mean())

    def to_dict(self) -> dict:
        s = self.summary
        return {
            "policy": self.policy,
            "task": self.task,
            "mean_error": s.mean,
            "std": s.std,
            "ci95": list(s.ci95),
            "episodes": s.count,
            "failures": self.failures,
            "mean_integrated": float(self.n_integrated.mean()) if self.n_integrated.size else 0.0,
            "mean_steps": float(self.steps.mean()) if self.steps.size else 0.0,
            "mean_evicted": self.mean_evicted,
            "landmarks": self.config.world.n_landmarks,
            "capacity": self.config.filter.capacity,
            "seed": self.seed,
            "version": __version__,
            "config": self.config.to_dict(),
            **({"tuning": self.tuning.to_dict()} if self.tuning is not None else {}),
        }


@dataclass
class GroupEvaluation:
    """A heuristic (one member) or a learned policy (one member per training run)."""

    label: str
    learned: bool
    members: list[PolicyEvaluation]

    @property
    def across_runs(self) -> bool:
        """Whether statistics are across training runs (a learned policy of two or more
        runs); a single run is one policy on the episodes, like a heuristic."""
        return self.learned and len(self.members) > 1

    @property
    def run_means(self) -> np.ndarray:
        return np.array([m.summary.mean for m in self.members])

    @property
    def episode_errors(self) -> np.ndarray:
        """Per-episode error, averaged over the runs (for paired tests against heuristics)."""
        return np.mean([m.errors for m in self.members], axis=0)

    @property
    def mean(self) -> float:
        return float(self.run_means.mean())

    @property
    def summary(self) -> Summary:
        return summarize(self.run_means) if self.across_runs else self.members[0].summary

    def to_dict(self) -> dict:
        if not self.learned:
            return {**self.members[0].to_dict(), "kind": "heuristic"}
        across = self.summary
        first = self.members[0].to_dict()
        return {
            **{k: first[k] for k in ("task", "landmarks", "capacity", "seed", "version", "config")},
            "policy": self.label,
            "kind": "learned",
            "mean_error": across.mean,
            "std": across.std,
            "ci95": list(across.ci95),
            "ci95_across": "runs" if self.across_runs else "episodes",
            "runs": len(self.members),
            "episodes": first["episodes"],
            "failures": sum(m.failures for m in self.members),
            "mean_integrated": float(np.mean([m.n_integrated.mean() for m in self.members])),
            "mean_evicted": float(np.mean([m.mean_evicted for m in self.members])),
            "per_run": [
                {
                    "run": m.policy,
                    "mean_error": m.summary.mean,
                    "std": m.summary.std,
                    "ci95": list(m.summary.ci95),
                    "failures": m.failures,
                }
                for m in self.members
            ],
        }


def run_episodes(
    config: Config,
    task_name: str,
    selector,
    seed: int,
    indices: range,
    engine: str = "numpy",
    scalar: str = "float",
):
    task = make_task(config, task_name)
    episode = episode_function(config, task, selector, runner_for(engine, scalar))
    rows = []
    for i in indices:
        result = episode(episode_seed(seed, Purpose.EVALUATION, i))
        rows.append(
            (result.error, result.success, result.steps, result.n_integrated, result.n_evicted)
        )
    return rows


def _chunks(count: int, parts: int) -> list[range]:
    bounds = np.linspace(0, count, parts + 1).astype(int)
    return [range(a, b) for a, b in pairwise(bounds) if b > a]


def evaluate_selector(
    config: Config,
    task_name: str,
    name: str,
    selector,
    episodes: int,
    seed: int,
    jobs: int = 1,
    engine: str = "numpy",
    scalar: str = "float",
) -> PolicyEvaluation:
    """One selector on evaluation episodes 0..episodes-1 of seed ``seed``."""
    config = effective_config(selector, config)
    jobs = max(1, min(jobs, episodes))
    if engine != "numpy":  # fail here, once, on a selector the firmware cannot run
        episode_function(config, make_task(config, task_name), selector, runner_for(engine, scalar))
    if jobs == 1:
        rows = run_episodes(config, task_name, selector, seed, range(episodes), engine, scalar)
    else:
        chunks = _chunks(episodes, jobs * 4)
        arguments = [(config, task_name, selector, seed, c, engine, scalar) for c in chunks]
        parts = parallel(jobs, run_episodes, arguments, None)
        rows = [row for part in parts for row in part]
    columns = (np.array(column) for column in zip(*rows, strict=True))
    errors, success, steps, integrated, evicted = columns
    return PolicyEvaluation(
        policy=name,
        task=task_name,
        seed=seed,
        config=config,
        errors=errors.astype(float),
        success=success.astype(bool),
        steps=steps.astype(int),
        n_integrated=integrated.astype(int),
        tuning=getattr(selector, "tuning", None),
        n_evicted=evicted.astype(int),
    )


def evaluate_group(
    config: Config,
    task_name: str,
    group: PolicyGroup,
    episodes: int,
    seed: int,
    jobs: int = 1,
    engine: str = "numpy",
    scalar: str = "float",
) -> GroupEvaluation:
    members = [
        evaluate_selector(config, task_name, name, selector, episodes, seed, jobs, engine, scalar)
        for name, selector in group.members
    ]
    return GroupEvaluation(group.label, group.learned, members)


def evaluate(
    config: Config,
    task_name: str,
    policy: str,
    episodes: int,
    seed: int,
    jobs: int = 1,
    engine: str = "numpy",
    scalar: str = "float",
) -> GroupEvaluation:
    """Evaluate a policy as named on the command line (heuristic name or path)."""
    group = resolve(policy, config, task_name, seed, engine, scalar)
    return evaluate_group(config, task_name, group, episodes, seed, jobs, engine, scalar)


def evaluate_policy(
    config: Config,
    task_name: str,
    policy: str,
    episodes: int,
    seed: int,
    jobs: int = 1,
    engine: str = "numpy",
    scalar: str = "float",
) -> PolicyEvaluation:
    """A heuristic (or a single run) as one PolicyEvaluation."""
    group = evaluate(config, task_name, policy, episodes, seed, jobs, engine, scalar)
    if len(group.members) != 1:
        raise ValueError(f"{policy} has {len(group.members)} runs; use evaluate()")
    return group.members[0]


def compare(groups: list) -> list[dict]:
    """Tests between every pair evaluated on the same episodes.

    heuristic (or a single run) vs heuristic: paired t-test over episodes;
    learned (two or more runs) vs heuristic: one-sample t-test of the runs' means against
        the heuristic's mean (the paper's test), plus a paired t-test of the run-averaged
        per-episode errors;
    learned vs learned (two or more runs each): Welch two-sample t-test of the runs' means.
    """
    groups = [
        g if isinstance(g, GroupEvaluation) else GroupEvaluation(g.policy, False, [g])
        for g in groups
    ]
    out = []
    for a, b in combinations(groups, 2):
        row = {"first": a.label, "second": b.label}
        if a.across_runs and b.across_runs:
            out.append({**row, **two_sample_test(a.run_means, b.run_means).to_dict()})
        elif a.across_runs or b.across_runs:
            learned, other = (a, b) if a.across_runs else (b, a)
            sign = 1.0 if a.across_runs else -1.0
            test = one_sample_test(learned.run_means, other.mean).to_dict()
            test["mean_difference"] *= sign
            test["statistic"] *= sign
            paired = paired_test(a.episode_errors, b.episode_errors).to_dict()
            out.append({**row, **test, "paired_over_episodes": paired})
        else:
            out.append({**row, **paired_test(a.members[0].errors, b.members[0].errors).to_dict()})
    return out
