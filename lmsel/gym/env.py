"""``lmsel/LandmarkSelection-v0``: landmark selection as a Gymnasium environment.

A step is one selection decision. The observation is the normalised feature vector of the
configured feature set at a first sighting (a ``Box`` in [0, 1]^d, float64; the names are in
``info["feature_names"]``); the action is ``Discrete(2)``: 0 rejects the landmark, 1 accepts
it. Between two decisions the environment runs the episode (world, filter, controller) on the
configured engine until the next first sighting that is put to a selector (selection allowed,
a slot free) or the end. The reward is 0 before the end and the episode's return at the end:
minus the task's error, eq. 6 (single-goal: the final distance to the goal) or eq. 7
(round-trip: the mean position error over the whole trajectory, the return of its step 0).
The last step's ``info`` holds each decision's Monte-Carlo return (``returns``: eq. 6 or 7
from the decision's own step, what the paper's learner is trained on), the error, success,
steps, decision steps and answers (the per-decision values as tuples, which a vector
environment can gather although episodes differ in length).

Episodes and seeds: ``reset(seed=i)`` plays episode ``episode_seed(seed, purpose, i, run)``
of :mod:`lmsel.seeding`; with the defaults (root seed 0, purpose evaluation) that is episode
``i`` of ``lmsel evaluate --seed 0``: the same world, noise and reserved uniforms. A reset
without a seed plays the next index (the previous one plus ``index_stride``; the first is
0). ``purpose="training"`` and ``run=r`` give the training episodes of run r of
``lmsel train``, so an agent and the Monte-Carlo learner can train on the same episodes.

An episode that has no decision at all (no landmark first seen while selection is allowed)
still starts with an observation: zeros, with ``info["decision"] = -1``; the first step then
ends it, whatever the action. The observation returned with the end is zeros.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lmsel.config import Config, load
from lmsel.engines import ENGINES, SCALARS
from lmsel.errors import ConfigError, InputError, shown
from lmsel.features import FeatureSpec
from lmsel.gym.episodes import Decision, PausedEpisode, episode_runner
from lmsel.seeding import Purpose, episode_seed
from lmsel.tasks import EpisodeResult, make_task

# The episode sets an environment can play, by the name its ``purpose`` option takes.
PURPOSES = {purpose.name.lower().replace("_", "-"): purpose for purpose in Purpose}
REJECT, ACCEPT = 0, 1


# The largest root seed, as `lmsel evaluate --seed` takes it: an environment's episodes are
# the CLI's, replayable by it.
SEED_LIMIT = 2**63 - 1


def _whole(name: str, value, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"{name}: must be an integer >= {minimum}, got {shown(value)}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"{name}: must be <= {maximum} (as --seed), got {shown(value)}")
    return int(value)


def _choice(name: str, value, known) -> str:
    if value not in known:
        raise ConfigError(f"{name}: must be one of {', '.join(known)}, got {shown(value)}")
    return value


def environment_config(
    config: Config | str | Path | None = None,
    task: str | None = None,
    landmarks: int | None = None,
    capacity: int | None = None,
    features: int | None = None,
) -> Config:
    """The config the CLI would run: a Config, a TOML file or the defaults, with the given
    task (``task.name``), N (``world.n_landmarks``), M (``filter.capacity``) and feature set
    (``learning.features``); None keeps a value. Every bad value is a ConfigError naming it."""
    if config is None:
        config = Config()
    elif isinstance(config, (str, Path)):
        config = load(config)
    elif not isinstance(config, Config):
        raise ConfigError(f"config: must be an lmsel Config or a TOML path, got {config!r}")

    def plain(value):  # numpy's integers (a shape, an array element) are integers here too
        return int(value) if isinstance(value, np.integer) else value

    return config.with_overrides(
        **{
            "task.name": task,
            "world.n_landmarks": plain(landmarks),
            "filter.capacity": plain(capacity),
            "learning.features": plain(features),
        }
    )


class LandmarkSelectionEnv(gym.Env):
    """Landmark selection for a fixed-capacity UKF-SLAM, one decision per step.

    ``config``: an lmsel :class:`~lmsel.config.Config`, the path of a TOML config (as
    ``--config``), or None for the defaults; ``task``, ``landmarks``, ``capacity`` and
    ``features`` override it as ``--task``, ``--landmarks``, ``--capacity`` and
    ``--features`` do. ``engine`` is numpy, exact or c (``--engine``), ``scalar`` the
    firmware's float or double (``--scalar``). ``seed`` is the root seed (``--seed``),
    ``purpose`` the episode set (evaluation, training, ...), ``run`` the training run.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(
        self,
        config: Config | str | Path | None = None,
        *,
        task: str | None = None,
        landmarks: int | None = None,
        capacity: int | None = None,
        features: int | None = None,
        engine: str = "numpy",
        scalar: str = "float",
        seed: int = 0,
        purpose: str = "evaluation",
        run: int = 0,
        index_stride: int = 1,
        render_mode: str | None = None,
    ):
        if render_mode is not None:  # Gymnasium's convention: None is accepted, and means none
            raise ConfigError(
                f"render_mode: this environment renders nothing, got {shown(render_mode)}"
            )
        self.render_mode = None
        self.config = environment_config(config, task, landmarks, capacity, features)
        self.engine = _choice("engine", engine, ENGINES)
        self.scalar = _choice("scalar", scalar, SCALARS)
        self.root_seed = _whole("seed", seed, 0, SEED_LIMIT)
        self.purpose = PURPOSES[_choice("purpose", purpose, tuple(PURPOSES))]
        self.run = _whole("run", run, 0)
        self.index_stride = _whole("index_stride", index_stride, 1)
        self.task = make_task(self.config)
        config = self.config
        self.features = FeatureSpec.for_scenario(config.learning.features, config, self.task)
        self.feature_names = self.features.names
        count = self.features.count
        self.observation_space = spaces.Box(0.0, 1.0, shape=(count,), dtype=np.float64)
        self.action_space = spaces.Discrete(2)
        self._run_episode = episode_runner(
            self.config, self.task, self.features, self.engine, self.scalar
        )
        self._episode: PausedEpisode | None = None
        self._pending: EpisodeResult | None = None  # the result of an episode with no decision
        self._index: int | None = None
        self._decisions = 0
        self._blank = np.zeros(count, dtype=np.float64)

    @property
    def episode_index(self) -> int | None:
        """The index of the episode being played (None before the first reset)."""
        return self._index

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            seed = _whole("seed", seed, 0, SEED_LIMIT)  # before gymnasium's, in lmsel's words
        super().reset(seed=seed)
        if self._episode is not None:
            self._episode.abandon()
        if seed is not None:
            index = seed
        elif self._index is None:
            index = 0
        else:
            index = self._index + self.index_stride
        self._index = index
        self._decisions = 0
        self._pending = None
        episode_seeds = episode_seed(self.root_seed, self.purpose, index, run=self.run)
        self._episode = PausedEpisode(self._run_episode, episode_seeds)
        out = self._episode.start()
        if isinstance(out, Decision):
            return out.features, self._info(out)
        self._pending = out
        return self._blank.copy(), {**self._info(None), "decision": -1}

    def step(self, action):
        if self._episode is None or (self._episode.finished and self._pending is None):
            raise InputError("step: the episode has ended (or never started); call reset()")
        accept = self._action(action)
        if self._pending is not None:  # an episode without decisions: this step ends it
            out, self._pending = self._pending, None
        else:
            self._decisions += 1
            out = self._episode.answer(accept)
        if isinstance(out, Decision):
            return out.features, 0.0, False, False, self._info(out)
        return self._blank.copy(), -out.error, True, False, self._final_info(out)

    @staticmethod
    def _action(action) -> bool:
        try:
            value = int(action)
            ok = value == action and value in (REJECT, ACCEPT)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError(f"action: must be 0 (reject) or 1 (accept), got {action!r}")
        return value == ACCEPT

    def _info(self, decision: Decision | None) -> dict:
        info = {
            "feature_names": self.feature_names,
            "episode_index": self._index,  # not "episode": RecordEpisodeStatistics and SB3 own it
            "decision": self._decisions,
        }
        if decision is not None:
            info["uniforms"] = decision.uniforms
        return info

    def _final_info(self, result: EpisodeResult) -> dict:
        return {
            **self._info(None),
            "error": result.error,
            "success": result.success,
            "steps": result.steps,
            # per decision, as tuples: a vector environment stacks arrays of one shape only
            "returns": tuple(result.returns.tolist()),
            "decision_steps": tuple(result.decision_steps.tolist()),
            "accepted": tuple(result.accepted.tolist()),
            "n_integrated": result.n_integrated,
        }

    def close(self):
        if self._episode is not None:
            self._episode.abandon()
            self._episode = None
        super().close()


def make_vector_env(num_envs: int, asynchronous: bool = False, **options):
    """``num_envs`` environments of ``options`` as one Gymnasium vector environment whose
    sub-environments never play the same episode: after ``reset(seed=s)`` sub-environment k
    plays episodes s + k, s + k + num_envs, ... (``index_stride`` = num_envs), so together
    they play s, s + 1, s + 2, ... as one environment would."""
    num_envs = _whole("num_envs", num_envs, 1)
    options = {**options, "index_stride": num_envs}
    makers = [lambda: LandmarkSelectionEnv(**options) for _ in range(num_envs)]
    vector = gym.vector.AsyncVectorEnv if asynchronous else gym.vector.SyncVectorEnv
    return vector(makers)


__all__ = [
    "ACCEPT",
    "PURPOSES",
    "REJECT",
    "LandmarkSelectionEnv",
    "environment_config",
    "make_vector_env",
]
