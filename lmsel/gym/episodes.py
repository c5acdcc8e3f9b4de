"""An lmsel episode paused at each selection decision: the inversion a Gymnasium step needs.

Every engine runs an episode as a loop that *calls* its selector at each first sighting
(``run_episode`` on numpy, the firmware model on exact, a cffi callback from the compiled loop
on c). A Gymnasium environment must instead *return* at each decision and resume when the
agent answers. The episode therefore runs in a greenlet: the selector switches back to the
caller with the decision's features and receives the action when the caller switches in
again. The greenlet carries the C frames of the compiled loop with it, so the c engine keeps
running whole episodes in C with no change to its loop, and a decision costs two stack
switches (a worker thread would cost two thread hand-offs through the GIL; see
``benchmarks/bench_gym.py`` for both, measured).

The episode functions are the engines' own (``lmsel.tasks.episode_function``,
``lmsel.native.engine.FirmwareRunner``), so an episode here is the episode ``lmsel evaluate``
runs, decision for decision.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from greenlet import getcurrent, greenlet

from lmsel.errors import InputError
from lmsel.features import FeatureSpec
from lmsel.native.engine import runner_for
from lmsel.tasks import EpisodeInfo, EpisodeResult, episode_function


@dataclass(frozen=True)
class Decision:
    """A first sighting put to the agent: its normalised features (float64, whatever the
    engine's scalar type: a float32 value is exact in float64) and the landmark's reserved
    U(0, 1) draws (the common random numbers eq. 14 and the random heuristic use)."""

    features: np.ndarray
    uniforms: np.ndarray


class _EpisodeGreenlet(greenlet):
    """The greenlet an episode runs in; ``draining`` answers every later decision with reject
    without pausing (an episode abandoned by a reset is run to its end that way, because the
    compiled loop cannot be unwound from inside its callback)."""

    draining = False


def ask(features, uniforms) -> bool:
    """Pause the running episode at a decision and return the agent's answer."""
    current = getcurrent()
    if not isinstance(current, _EpisodeGreenlet):
        raise RuntimeError("lmsel.gym: a decision was asked outside a paused episode")
    if current.draining:
        return False
    decision = Decision(np.array(features, dtype=np.float64), np.array(uniforms, dtype=float))
    return bool(current.parent.switch(decision))


class AskingSelector:
    """The selector every engine is given: it hands each decision to :func:`ask`.

    ``decide`` serves the numpy engine (features from the decision context), ``decide_state``
    the firmware engines (features the firmware computed), as for the k-NN policy."""

    def __init__(self, features: FeatureSpec):
        self.name = "gym-agent"
        self.features = features

    def reset(self, info: EpisodeInfo) -> None:
        pass

    def decide(self, context) -> bool:
        return ask(self.features(context), context.uniforms)

    def decide_state(self, state, uniforms) -> bool:
        return ask(state, uniforms)


def episode_runner(config, task, features: FeatureSpec, engine: str, scalar: str):
    """``seed -> EpisodeResult`` on ``engine`` with every decision put to :func:`ask`."""
    selector = AskingSelector(features)
    return episode_function(config, task, selector, runner_for(engine, scalar))


class PausedEpisode:
    """One episode of ``run`` (``seed -> EpisodeResult``), advanced decision by decision.

    :meth:`start` and :meth:`answer` return the next :class:`Decision`, or the episode's
    :class:`~lmsel.tasks.EpisodeResult` once it has ended."""

    def __init__(self, run, seed: np.random.SeedSequence):
        self._child = _EpisodeGreenlet(run)
        self._seed = seed
        self._thread = threading.get_ident()
        self.result: EpisodeResult | None = None

    @property
    def finished(self) -> bool:
        return self.result is not None

    def _resume(self, value) -> Decision | EpisodeResult:
        if self._child.dead:  # it raised (a firmware fault, a diverged filter): no episode
            raise InputError("step: the episode ended with an error; call reset()")
        self._child.parent = getcurrent()  # return to whoever resumes it
        out = self._child.switch(value)
        if isinstance(out, EpisodeResult):
            self.result = out
        return out

    def start(self) -> Decision | EpisodeResult:
        return self._resume(self._seed)

    def answer(self, accept: bool) -> Decision | EpisodeResult:
        return self._resume(bool(accept))

    def abandon(self) -> None:
        """Run an unfinished episode to its end, rejecting every later landmark, so that no
        greenlet is left holding C frames (and no cffi callback sees an exception)."""
        if self._child and not self.finished and threading.get_ident() == self._thread:
            self._child.draining = True
            self._resume(False)

    def __del__(self):
        try:
            self.abandon()
        except Exception:  # interpreter shutdown: greenlets can no longer be switched to
            pass
