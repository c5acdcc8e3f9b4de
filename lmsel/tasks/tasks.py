"""The navigation tasks (paper sec. 4): subgoals, when selection is allowed, and returns."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from lmsel.config import Config


@dataclass(frozen=True)
class Task:
    """A route of subgoals and the way its episodes are scored.

    single-goal: A -> B. The error is |B - true final position| (eq. 6 is its negative, given
        at the terminal step, so every decision's return is -error).
    round-trip:  A -> B -> A -> B -> A ("from A to B, then back to A, twice"). Selection only on
        the first leg. The error is the mean position error over the whole trajectory, and the
        return of a decision made at step t is minus the mean error from t on (eq. 7).
    """

    name: str
    subgoals: tuple[tuple[float, float], ...]
    selection_legs: int  # selection is allowed while the leg index is below this
    start: tuple[float, float]
    max_steps: int | None = None  # overrides the derived step cap when set

    @property
    def first_leg_length(self) -> float:
        return math.dist(self.start, self.subgoals[0])

    @property
    def route_length(self) -> float:
        points = (self.start, *self.subgoals)
        return sum(math.dist(a, b) for a, b in itertools.pairwise(points))

    def step_cap(self, config: Config) -> int:
        """Steps after which an episode that has not finished counts as a failure."""
        if self.max_steps is not None:
            return self.max_steps
        nominal = self.route_length / (config.robot.max_speed * config.robot.dt)
        return math.ceil(config.task.step_cap_factor * nominal) + 40

    def error(self, goal_xy: tuple[float, float], true_xy: np.ndarray, est_xy: np.ndarray) -> float:
        """The episode's error (lower is better) from its true and estimated positions."""
        if self.name == "single-goal":
            return float(math.dist(goal_xy, true_xy[-1]))
        return float(np.mean(np.hypot(*(true_xy - est_xy).T)))

    def decision_returns(
        self, decision_steps: np.ndarray, true_xy: np.ndarray, est_xy: np.ndarray
    ) -> np.ndarray:
        """The Monte-Carlo return of each decision (eqs. 6 and 7)."""
        decision_steps = np.asarray(decision_steps, dtype=int)
        if self.name == "single-goal":
            final = -self.error(self.subgoals[-1], true_xy, est_xy)
            return np.full(decision_steps.shape, final)
        errors = np.hypot(*(true_xy - est_xy).T)
        # mean of errors[t:] for each t, from a reversed cumulative sum
        tail_sums = np.cumsum(errors[::-1])[::-1]
        tail_counts = np.arange(len(errors), 0, -1)
        return -(tail_sums / tail_counts)[decision_steps]


def make_task(config: Config, name: str | None = None) -> Task:
    name = name or config.task.name
    a, b = config.world.start, config.world.goal
    if name == "single-goal":
        return Task(name, (b,), selection_legs=1, start=a)
    if name == "round-trip":
        return Task(name, (b, a, b, a), selection_legs=1, start=a)
    raise ValueError(f"unknown task {name!r}")
