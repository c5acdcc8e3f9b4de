"""The selector interface: what a landmark-selection policy sees and must answer.

A selector is asked once per landmark, at its first sighting, while selection is allowed and
the filter has a free slot (a selector with ``track_length = k > 1`` is asked instead at the
k-th consecutive step that sees the landmark: :class:`lmsel.tasks.episode.SightingStreaks`).
It answers accept (True) or reject (False); a rejected landmark is never offered again.
Heuristic, learned and compressed policies all implement this protocol. A selector may
instead own its episodes (``own_episodes(config, task, runner)``, the hindsight oracle's way:
it reruns the episode), which :func:`lmsel.tasks.episode_function` then uses.

Replacement (issue 17): a selector with ``replaces = True`` is also asked while the filter is
full (and selection is allowed), and there answers reject (False) or ``Evict(landmark)``:
forget that integrated landmark (its slot is marginalised out) and integrate the new one in
the freed capacity. Such a selector also sees every set of observations before it is fused,
through ``observed(step, ids, estimator)``, to keep its own per-landmark record (last
sighting, quality). A forgotten landmark is unseen again: seen later, it is a new first
sighting. Selectors without the attribute are asked exactly as before, so their episodes are
unchanged bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from lmsel.slam import UkfSlam


@dataclass(frozen=True)
class EpisodeInfo:
    """What a selector may know before the episode starts."""

    capacity: int  # M
    n_landmarks: int  # N, the number of identities the sensor can report
    selection_length: float  # m, length of the route on which selection is allowed
    task: str


@dataclass(frozen=True)
class DecisionContext:
    """Everything available at a first sighting. Arrays are read-only views: do not modify."""

    step: int
    landmark_id: int
    range: float  # m, measured
    bearing: float  # rad, measured, in [-pi, pi)
    estimator: UkfSlam  # the filter, for pose, covariance, integrated landmarks, entropy
    subgoal: tuple[float, float]
    leg: int
    travelled: float  # m, odometry distance since the start
    uniforms: np.ndarray  # this landmark's reserved U(0,1) draws (common random numbers)
    command: tuple[float, float] = (0.0, 0.0)  # (v, w) being driven now (look-ahead selectors)

    @property
    def n_integrated(self) -> int:
        return self.estimator.n_landmarks

    @property
    def capacity(self) -> int:
        return self.estimator.capacity


@dataclass(frozen=True)
class Evict:
    """A replacing selector's answer in a full filter: forget ``landmark`` (an integrated
    identity), then integrate the new one."""

    landmark: int


def replaces(selector) -> bool:
    """Whether a selector is asked in a full filter too (and may answer :class:`Evict`)."""
    return bool(getattr(selector, "replaces", False))


def track_length(selector) -> int:
    """k: a selector is offered a landmark at its k-th consecutive sighting (1: the first)."""
    return int(getattr(selector, "track_length", 1))


class Selector(Protocol):
    name: str

    def reset(self, info: EpisodeInfo) -> None:
        """Called at the start of every episode."""

    def decide(self, context: DecisionContext) -> bool | Evict:
        """True to integrate the landmark (with a free slot); a replacing selector may answer
        Evict(landmark) in a full filter."""
