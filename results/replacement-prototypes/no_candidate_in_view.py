"""Prototype (not lmsel): the replacement proposer never names a landmark observed at this
step (it is in view: evicted, it comes back as a new first sighting the next step). With no
unobserved candidate the new landmark is rejected without a replacement decision (its
return is not learned from). b_max is the candidate's (unobserved landmarks only)."""

import numpy as np

import lmsel.features as F
import lmsel.learning.replacing_policy as R
from lmsel.learning.knn_policy import eq14
from lmsel.tasks.selection import Evict

_seen = {"step": -1, "ids": np.zeros(0, dtype=int)}


def _unobserved_mask(estimator):
    slots = np.asarray(estimator.slot_ids)
    return ~np.isin(slots, _seen["ids"])


def _b_max(s):
    est = s.context.estimator
    if not est.n_landmarks:
        return s.low
    behind = F.distance_behind(s.x, s.y, s.context.subgoal, est.landmark_positions())
    mask = _unobserved_mask(est)
    if not mask.any():
        return s.low
    return float(np.max(behind[mask]))


def _candidate(context):
    behind = R.behind_of(context)
    mask = _unobserved_mask(context.estimator)
    if not mask.any():
        return None
    behind = np.where(mask, behind, -np.inf)
    return int(context.estimator.slot_ids[int(np.argmax(behind))])


def observed(self, step, ids, estimator):
    _seen["step"], _seen["ids"] = step, np.asarray(ids).copy()


def decide(self, context):
    if not context.estimator.is_full:
        if self.record:
            self.replacing.append(False)
        return R.KnnPolicy.decide(self, context)
    candidate = _candidate(context)
    if candidate is None:
        if self.record:
            self.replacing.append(None)
        return False
    state = self.replace_features(context)
    evict = eq14(self.q_replace, state, context.uniforms, self.epsilon, R.EVICT_PROBABILITY)
    if self.record:
        self.replacing.append(True)
        self.replace_states.append(state)
        self.replace_actions.append(evict)
    return Evict(candidate) if evict else False


def learn(self, returns):
    kinds = self.replacing
    accept = np.array([k is False for k in kinds], dtype=bool)
    replace = np.array([k is True for k in kinds], dtype=bool)
    returns = np.asarray(returns, dtype=float)
    if self.states:
        self.q.insert(np.array(self.states), np.array(self.actions), returns[accept])
    if self.replace_states:
        self.q_replace.insert(
            np.array(self.replace_states), np.array(self.replace_actions), returns[replace]
        )


def apply():
    R.ReplacingKnnPolicy.observed = observed
    R.ReplacingKnnPolicy.decide = decide
    R.ReplacingKnnPolicy.learn = learn
    # the feature registry holds the function: replace it there (a frozen dataclass)
    object.__setattr__(F.FEATURES["b_max"], "value", _b_max)
