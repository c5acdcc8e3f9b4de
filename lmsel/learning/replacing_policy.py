r"""The learned replacing policy (issue 17): eq. 14 for acceptance, and eq. 14 again for
replacement.

While a slot is free it is the paper's k-NN policy (:class:`KnnPolicy`, its Q-function over
the configured feature set). In a full filter, while selection is allowed (on round-trip the
first leg, as for acceptance), a fixed proposer names the eviction candidate and a second
k-NN Q-function decides between *reject* and *evict the candidate and accept the new
landmark*, over :data:`lmsel.features.REPLACEMENT_FEATURES` (where the robot is on its leg,
the new landmark's bearing and distance to the map, and how far behind the candidate lies).

The proposer (``learning.replacement = "behind"``) is evict-behind's rule: the integrated
landmark farthest behind the robot along the direction to the subgoal. It was chosen by
measurement: of the three replacement baselines, tuned on calibration episodes, evict-behind
had the lowest error on both tasks at N = 50, M = 5 (README, "Replacing landmarks"). Splitting
the decision this way keeps the action set binary, so the learning (Monte-Carlo returns,
eq. 6 / eq. 7, the k-NN of the paper) and its compression are the accept decision's, and the
learned part is *whether* to replace; scoring every (new, candidate) pair would multiply the
Q-function's inputs by M.

Exploration: eq. 14 with this landmark's reserved uniforms; where the two replacement values
tie (unexplored states, both R_prior) or chi_1 explores, the coin chi_2 evicts with
probability :data:`EVICT_PROBABILITY`, a fair coin, as nothing is known of replacement before
learning. A landmark evicted and seen again is a new first sighting with the same reserved
uniforms (common random numbers across policies).
"""

from __future__ import annotations

import numpy as np

from lmsel.config import REPLACEMENT
from lmsel.features import FeatureSpec
from lmsel.learning.knn_policy import KnnPolicy, eq14
from lmsel.learning.qfunction import KnnQ
from lmsel.selectors.replacement import behind_of
from lmsel.tasks import DecisionContext, EpisodeInfo
from lmsel.tasks.selection import Evict

EVICT_PROBABILITY = 0.5  # eq. 14's coin for a replacement decision (a fair coin)
# the learning.replacement values that replace ("none" does not)
PROPOSERS = tuple(name for name in REPLACEMENT if name != "none")


def farthest_behind(context: DecisionContext) -> int:
    """The proposer: the integrated identity farthest behind along the route (the first slot
    on a tie), the landmark whose distance the feature b_max reports."""
    return int(context.estimator.slot_ids[int(np.argmax(behind_of(context)))])


class ReplacingKnnPolicy(KnnPolicy):
    """A KnnPolicy with a free slot; in a full filter, eq. 14 over ``q_replace`` decides
    whether to evict :func:`farthest_behind`'s landmark for the new one. With ``record``,
    ``replacing`` notes per decision whether it was a replacement decision, and the states
    and actions of each kind are kept apart for their own Q-function."""

    replaces = True

    def __init__(
        self,
        name: str,
        q: KnnQ,
        features: FeatureSpec,
        expected_visible: float,
        q_replace: KnnQ,
        replace_features: FeatureSpec,
        epsilon: float = 0.0,
        record: bool = False,
    ):
        super().__init__(name, q, features, expected_visible, epsilon, record)
        self.q_replace, self.replace_features = q_replace, replace_features
        self.replace_states: list[np.ndarray] = []
        self.replace_actions: list[bool] = []
        self.replacing: list[bool] = []

    def reset(self, info: EpisodeInfo) -> None:
        super().reset(info)
        self.replace_states, self.replace_actions, self.replacing = [], [], []

    def observed(self, step: int, ids: np.ndarray, estimator) -> None:
        """The proposer reads the map as it is at the decision; no record is kept."""

    def decide(self, context: DecisionContext) -> bool | Evict:
        if not context.estimator.is_full:
            if self.record:
                self.replacing.append(False)
            return super().decide(context)
        state = self.replace_features(context)
        evict = eq14(self.q_replace, state, context.uniforms, self.epsilon, EVICT_PROBABILITY)
        if self.record:
            self.replacing.append(True)
            self.replace_states.append(state)
            self.replace_actions.append(evict)
        return Evict(farthest_behind(context)) if evict else False

    def learn(self, returns: np.ndarray) -> None:
        """Each kind of decision into its own Q-function, with its own returns."""
        replacing = np.asarray(self.replacing, dtype=bool)
        returns = np.asarray(returns, dtype=float)
        if self.states:
            self.q.insert(np.array(self.states), np.array(self.actions), returns[~replacing])
        if self.replace_states:
            self.q_replace.insert(
                np.array(self.replace_states), np.array(self.replace_actions), returns[replacing]
            )


def knn_selector(name: str, q: KnnQ, features: FeatureSpec, n_visible: float,
                 replacement: tuple[KnnQ, FeatureSpec] | None = None, epsilon: float = 0.0,
                 record: bool = False) -> KnnPolicy:  # fmt: skip
    """The selector over a run's Q-function(s): a KnnPolicy, or with ``replacement`` =
    (Q-function, feature set) of the replacement decision a ReplacingKnnPolicy."""
    if replacement is None:
        return KnnPolicy(name, q, features, n_visible, epsilon=epsilon, record=record)
    q_replace, replace_features = replacement
    return ReplacingKnnPolicy(name, q, features, n_visible, q_replace, replace_features,
                              epsilon=epsilon, record=record)  # fmt: skip


def scenario_selector(name: str, loaded, config, task, n_visible: float) -> KnnPolicy:
    """The greedy selector of a loaded policy file (``policy_file.LoadedPolicy``) in a
    scenario: each feature set's bounds are the scenario's, as for the accept decision."""
    features = FeatureSpec.for_scenario(loaded.features.names, config, task)
    replacement = None
    if loaded.replacement is not None:
        names = loaded.replacement.features.names
        replacement = (loaded.replacement.q, FeatureSpec.for_scenario(names, config, task))
    return knn_selector(name, loaded.q, features, n_visible, replacement)
