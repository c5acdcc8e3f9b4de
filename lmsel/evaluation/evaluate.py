"""Run a policy over many episodes and summarise its error.

Episode i of an evaluation with seed S always uses ``episode_seed(S, EVALUATION, i)``: the same
landmarks and noise for every policy (paired comparisons) and for any number of workers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations, pairwise

import numpy as np
from joblib import Parallel, delayed

from lmsel import __version__
from lmsel.config import Config
from lmsel.evaluation.stats import Summary, paired_test, summarize
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors.registry import build_selector, effective_config
from lmsel.tasks import make_task, run_episode


@dataclass
class PolicyEvaluation:
    policy: str
    task: str
    seed: int
    config: Config  # as the policy ran (capacity raised to N for 'all')
    errors: np.ndarray
    success: np.ndarray
    steps: np.ndarray
    n_integrated: np.ndarray
    summary: Summary = field(init=False)

    def __post_init__(self):
        self.summary = summarize(self.errors)

    @property
    def failures(self) -> int:
        return int((~self.success).sum())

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
            "landmarks": self.config.world.n_landmarks,
            "capacity": self.config.filter.capacity,
            "seed": self.seed,
            "version": __version__,
            "config": self.config.to_dict(),
        }


def _run_chunk(config: Config, task_name: str, selector, seed: int, indices: range):
    task = make_task(config, task_name)
    rows = []
    for i in indices:
        result = run_episode(config, task, selector, episode_seed(seed, Purpose.EVALUATION, i))
        rows.append((result.error, result.success, result.steps, result.n_integrated))
    return rows


def _chunks(count: int, parts: int) -> list[range]:
    bounds = np.linspace(0, count, parts + 1).astype(int)
    return [range(a, b) for a, b in pairwise(bounds) if b > a]


def evaluate_policy(
    config: Config,
    task_name: str,
    policy: str,
    episodes: int,
    seed: int,
    jobs: int = 1,
) -> PolicyEvaluation:
    """Evaluate one policy on episodes 0..episodes-1 of evaluation seed ``seed``."""
    selector = build_selector(policy, config, task_name, seed)
    config = effective_config(selector, config)
    jobs = max(1, min(jobs, episodes))
    if jobs == 1:
        rows = _run_chunk(config, task_name, selector, seed, range(episodes))
    else:
        parts = Parallel(n_jobs=jobs, backend="loky")(
            delayed(_run_chunk)(config, task_name, selector, seed, chunk)
            for chunk in _chunks(episodes, jobs * 4)
        )
        rows = [row for part in parts for row in part]
    errors, success, steps, integrated = (np.array(column) for column in zip(*rows, strict=True))
    return PolicyEvaluation(
        policy=policy,
        task=task_name,
        seed=seed,
        config=config,
        errors=errors.astype(float),
        success=success.astype(bool),
        steps=steps.astype(int),
        n_integrated=integrated.astype(int),
    )


def compare(evaluations: list[PolicyEvaluation]) -> list[dict]:
    """Paired t-tests between every pair of policies evaluated on the same episodes."""
    out = []
    for a, b in combinations(evaluations, 2):
        test = paired_test(a.errors, b.errors)
        out.append({"first": a.policy, "second": b.policy, **test.to_dict()})
    return out
