"""The hindsight oracle: a ceiling for every selection policy, not a competitor.

It knows the episode's future: at each decision it finishes the episode on the episode's own
seed (the same landmarks and noise) once with accept and once with reject, every later
decision taken by a base policy, and keeps the better. It is the *fortified* rollout of
Bertsekas (Rollout, Policy Iteration, and Distributed Reinforcement Learning, 2020, sec. 2.3):
the best complete episode found so far is kept, and followed where neither alternative beats
it, so the oracle is never worse than its base policy on any episode.

Decision i is the i-th time the episode asks the selector (a first sighting while selection is
allowed and a slot is free). An episode is a deterministic function of its seed and its
decisions, so "the first i decisions as before, then a different answer" is a well-defined
episode: :class:`ScriptedSelector` replays a script of answers, then asks the base.

Cost: one base episode plus one per decision of the best episode found (the answer the best
episode gave would only repeat it). It runs on any engine whose runner the caller injects; on
the exact and c engines the base must decide from the firmware's features (a k-NN policy) or
be M-first (it accepts whenever asked).
"""

from __future__ import annotations

import numpy as np

from lmsel.errors import UserError
from lmsel.features import FeatureSpec
from lmsel.selectors.heuristics import MFirstSelector
from lmsel.tasks import DecisionContext, EpisodeInfo, episode_function
from lmsel.tasks.selection import track_length


class ScriptedSelector:
    """The first ``len(script)`` answers from ``script``, every later one from ``base``."""

    def __init__(self, base):
        self.base = base
        self.name = f"scripted({base.name})"
        self.full_capacity = getattr(base, "full_capacity", False)
        self.track_length = track_length(base)
        self.script: tuple[bool, ...] = ()

    def reset(self, info: EpisodeInfo) -> None:
        self.base.reset(info)
        self._asked = 0

    def _answer(self, ask_base) -> bool:
        index, self._asked = self._asked, self._asked + 1
        return self.script[index] if index < len(self.script) else bool(ask_base())

    def decide(self, context: DecisionContext) -> bool:
        return self._answer(lambda: self.base.decide(context))


class ScriptedStateSelector(ScriptedSelector):
    """A :class:`ScriptedSelector` the firmware engines can run: it answers from the features
    the firmware computed (``decide_state``), as an external firmware selector does."""

    def __init__(self, base, features: FeatureSpec):
        super().__init__(base)
        self.features = features
        if isinstance(base, MFirstSelector):
            self._base_state = lambda state, uniforms: True
        else:
            self._base_state = base.decide_state

    def decide_state(self, state: np.ndarray, uniforms: np.ndarray) -> bool:
        return self._answer(lambda: self._base_state(state, uniforms))


def _scripted(base, config, task, firmware: bool) -> ScriptedSelector:
    if not firmware:
        return ScriptedSelector(base)
    if isinstance(base, MFirstSelector):
        features = FeatureSpec.for_scenario(config.learning.features, config, task)
        return ScriptedStateSelector(base, features)
    if hasattr(base, "decide_state"):
        return ScriptedStateSelector(base, base.features)
    raise UserError(
        f"--policy oracle:base={base.name}: on the firmware engines the oracle's base must be "
        "m-first or a k-NN policy (use --engine numpy for other bases)"
    )


ORACLE = "oracle"  # its --policy name


class HindsightOracle:
    """The fortified hindsight rollout over ``base`` (see the module's docstring).

    Not a selector that can be asked at a first sighting: it owns its episodes
    (``own_episodes``, which :func:`lmsel.tasks.episode_function` uses)."""

    def __init__(self, base):
        if getattr(base, "replaces", False):
            raise UserError(
                f"--policy oracle:base={base.name}: the oracle flips accept and reject; a base "
                "that evicts landmarks has more answers than that"
            )
        self.base = base
        self.name = ORACLE if type(base) is MFirstSelector else f"oracle({base.name})"
        self.full_capacity = getattr(base, "full_capacity", False)

    def reset(self, info: EpisodeInfo) -> None:
        pass

    def decide(self, context: DecisionContext) -> bool:
        raise UserError(
            "--policy oracle reruns whole simulated episodes on their own seed (lmsel "
            "evaluate); it cannot decide one sighting at a time, as lmsel simulate and a "
            "replayed log ask"
        )

    def own_episodes(self, config, task, runner=None) -> OracleEpisodes:
        scripted = _scripted(self.base, config, task, firmware=runner is not None)
        return OracleEpisodes(episode_function(config, task, scripted, runner), scripted)


class OracleEpisodes:
    """``seed -> EpisodeResult``: the best episode the fortified rollout found. Counts the
    episodes it ran (``episodes_run``: its cost)."""

    def __init__(self, episode, scripted: ScriptedSelector):
        self.episode, self.scripted = episode, scripted
        self.episodes_run = 0

    def _run(self, seed, script: tuple[bool, ...]):
        self.scripted.script = script
        self.episodes_run += 1
        return self.episode(seed)

    def __call__(self, seed: np.random.SeedSequence):
        best = self._run(seed, ())
        index = 0
        while index < best.accepted.size:
            # The best episode's decisions after its script are the base's, and its script
            # is at most index + 1 long: only the other answer here is a new episode.
            flipped = (*(bool(a) for a in best.accepted[:index]), not best.accepted[index])
            candidate = self._run(seed, flipped)
            if candidate.error < best.error:
                best = candidate
            index += 1
        return best
