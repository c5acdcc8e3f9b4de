"""Prototype (not lmsel): evict-behind's rule as the replacement decision's prior. Where the
two replacement Q-values tie (unexplored), evict iff the candidate lies more than THRESHOLD m
behind (evict-behind, tuned 8 m single-goal / 16 m round-trip); chi_1 exploring still tosses
the fair coin; else greedy."""

import numpy as np

import lmsel.learning.replacing_policy as R
from lmsel.tasks.selection import Evict

THRESHOLD = {"single-goal": 8.0, "round-trip": 16.0}
_task = {"name": "single-goal"}


def decide(self, context):
    if not context.estimator.is_full:
        if self.record:
            self.replacing.append(False)
        return R.KnnPolicy.decide(self, context)
    state = self.replace_features(context)
    q_keep, q_evict = self.q_replace.query_one(state)
    chi_1, chi_2 = float(context.uniforms[1]), float(context.uniforms[2])
    if q_keep != q_evict and chi_1 < 1.0 - self.epsilon:
        evict = bool(q_evict > q_keep)
    elif q_keep == q_evict and chi_1 < 1.0 - self.epsilon:
        evict = bool(np.max(R.behind_of(context)) > THRESHOLD[_task["name"]])
    else:
        evict = bool(chi_2 < R.EVICT_PROBABILITY)
    if self.record:
        self.replacing.append(True)
        self.replace_states.append(state)
        self.replace_actions.append(evict)
    return Evict(R.farthest_behind(context)) if evict else False


def apply(task):
    _task["name"] = task
    R.ReplacingKnnPolicy.decide = decide
