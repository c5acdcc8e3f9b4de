r"""The k-NN policy as a selector: the soft training policy of eq. 14, and its greedy form.

Eq. 14, with :math:`\chi_1, \chi_2 \sim U(0, 1)` (this landmark's reserved uniforms, so the coin
is a common random number across policies):

* if :math:`Q(s, reject) \ne Q(s, accept)` and :math:`\chi_1 < 1 - \epsilon`: the argmax action;
* otherwise (the Q-values tie, or the policy explores, :math:`\chi_1 \ge 1 - \epsilon`): accept
  when :math:`\chi_2 < M / N_{visible}`, else reject.

The paper prints the exploration branch as :math:`\chi_1 \le \epsilon`. Taken literally, for
:math:`\epsilon < 1/2` a draw with :math:`\chi_1 \ge 1 - \epsilon` is neither greedy nor
exploring and always rejects, so exploration could never accept. We read the branch as the
complement of the greedy one, as the paper's text describes it: with probability epsilon a
random action, accepting with probability M / N_visible.

The greedy policy used for evaluation is eq. 14 with :math:`\epsilon = 0`: the argmax, and the
M / N_visible coin where the two Q-values tie (both are R_prior in unexplored states).
"""

from __future__ import annotations

import numpy as np

from lmsel.features import FeatureSpec
from lmsel.learning.qfunction import KnnQ
from lmsel.tasks import DecisionContext, EpisodeInfo


class KnnPolicy:
    """Selector over a :class:`KnnQ`; records (state, action) of every decision it makes."""

    def __init__(
        self,
        name: str,
        q: KnnQ,
        features: FeatureSpec,
        expected_visible: float,
        epsilon: float = 0.0,
        record: bool = False,
    ):
        self.name = name
        self.q = q
        self.features = features
        self.expected_visible = float(expected_visible)
        self.epsilon = float(epsilon)
        self.record = record
        self.states: list[np.ndarray] = []
        self.actions: list[bool] = []

    def reset(self, info: EpisodeInfo) -> None:
        # eq. 14's coin threshold min(1, M / N_visible), for this episode's capacity M
        self.accept_probability = min(1.0, info.capacity / self.expected_visible)
        self.states, self.actions = [], []

    def decide(self, context: DecisionContext) -> bool:
        return self.decide_state(self.features(context), context.uniforms)

    def decide_state(self, state: np.ndarray, uniforms: np.ndarray) -> bool:
        """Eq. 14 from the normalised features and this landmark's uniforms; this is what an
        external firmware selector calls (the firmware computes the features itself)."""
        state = np.asarray(state, dtype=float)
        accept = eq14(self.q, state, uniforms, self.epsilon, self.accept_probability)
        if self.record:
            self.states.append(state)
            self.actions.append(accept)
        return accept

    def learn(self, returns: np.ndarray) -> None:
        """Insert the recorded decisions of the episode just run, labelled with their
        Monte-Carlo ``returns`` (one per decision, in the order they were made)."""
        if self.states:
            self.q.insert(np.array(self.states), np.array(self.actions), returns)


def eq14(q, state: np.ndarray, uniforms: np.ndarray, epsilon: float, probability: float) -> bool:
    """Eq. 14: the action of the higher Q-value unless they tie or the landmark's chi_1
    explores (chi_1 >= 1 - epsilon); then the coin chi_2 < ``probability``."""
    q_reject, q_accept = q.query_one(state)
    chi_1, chi_2 = float(uniforms[1]), float(uniforms[2])
    if q_reject != q_accept and chi_1 < 1.0 - epsilon:
        return bool(q_accept > q_reject)
    return bool(chi_2 < probability)
