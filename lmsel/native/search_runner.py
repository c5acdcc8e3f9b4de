"""Network episodes for the parameter search, without a compile per candidate.

A compressed policy on the firmware's engines is compiled with its parameters as constants
(:class:`lmsel.native.engine.FirmwareRunner`): about 2 s per network, while an episode takes
about 1 ms. CMA-ES evaluates hundreds of parameter vectors, so here the firmware is built once
for all of them:

- on the c engine, with the network's tables as variables (``FirmwareSpec.runtime_network``,
  a host build that is never exported), which ``lmsel_search_set_network`` sets to the
  candidate's parameters, rounded to the scalar type as the spec rounds a compiled network's
  constants. The C's network arithmetic is unchanged, so the episodes are those of the
  compiled network, bit for bit, and never leave C;
- on the exact engine, and for a recording network (its decisions logged in Python), without
  a network: the decision is made in the callback by the firmware's own network arithmetic,
  :meth:`lmsel.exact.firmware.FirmwareModel.select` (the twin of the C's ``lmsel_select``), on
  the features the firmware computed.

``tests/test_compression_search.py`` compares both with the compiled network's episodes.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from functools import cache

import numpy as np

from lmsel.exact.firmware import FirmwareModel
from lmsel.exact.spec import FirmwareSpec, firmware_spec
from lmsel.native.build import NativeModule, build
from lmsel.native.engine import FirmwareRunner, FusedEngine, FusedEpisodes, episode_info


class _FirmwareNetworkSelector:
    """A compressed policy presented as an external selector with the firmware's arithmetic."""

    def __init__(self, policy, model: FirmwareModel):
        self.name = policy.name
        self.features = policy.features
        self._policy = policy
        self._model = model

    def reset(self, info) -> None:
        self._policy.reset(info)

    def decide_state(self, features: np.ndarray, uniforms: np.ndarray) -> bool:
        accept = self._model.select(features)
        if self._policy.record:  # a recording network logs what the firmware decided on
            self._policy.states.append(np.array(features, dtype=float))
            self._policy.actions.append(bool(accept))
        return accept


# The tables are the build's statics, one set per process: two threads running candidates of
# one scenario (a Dask worker of several threads) must not interleave setting and running.
_TABLES = threading.Lock()


@cache
def _search_build(spec: FirmwareSpec) -> NativeModule:
    """The one build of a scenario's firmware with the network's tables as variables."""
    return build(spec)


class _SearchEpisodes(FusedEpisodes):
    """``seed -> EpisodeResult`` of one candidate network on the c engine: the search build's
    tables are set to its parameters before each episode (the build, and so the tables, are
    shared by every candidate of the scenario)."""

    def __init__(self, spec: FirmwareSpec, selector):
        placeholder = dataclasses.replace(
            spec, theta=(0.0,) * len(spec.theta), policy_name="search", runtime_network=True
        )
        engine = FusedEngine(placeholder, _search_build(placeholder))
        tables = spec.network()  # the candidate's parameters, rounded to the scalar type
        flat = [v for row in tables["w1"] for v in row] + tables["b1"] + tables["w2"]
        self._theta = np.array([*flat, tables["b2"]], dtype=spec.numerics.T)
        self._pointer = engine.ffi.cast("lmsel_scalar *", engine.ffi.from_buffer(self._theta))
        super().__init__(engine, selector, episode_info(spec.config, spec.task))

    def _set(self) -> None:
        self.engine.lib.lmsel_search_set_network(self._pointer)

    def __call__(self, seed: np.random.SeedSequence):
        with _TABLES:
            self._set()
            return super().__call__(seed)

    def rollout(self, start):
        with _TABLES:
            self._set()
            return super().rollout(start)


@dataclass(frozen=True)
class SearchRunner:
    """``runner(config, task, selector)`` like :class:`FirmwareRunner`, but a compressed
    policy runs on one build for every candidate (see the module's text); any other selector
    goes to FirmwareRunner unchanged."""

    engine: str = "c"
    scalar: str = "float"

    @property
    def firmware(self) -> FirmwareRunner:
        return FirmwareRunner(self.engine, self.scalar)

    def __call__(self, config, task, selector):
        from lmsel.compression.mlp_policy import MlpPolicy

        if not isinstance(selector, MlpPolicy):
            return self.firmware(config, task, selector)
        spec = firmware_spec(
            config, task, selector.features, selector.theta, self.scalar, selector.name
        )
        if self.engine == "c" and not selector.record:
            return _SearchEpisodes(spec, selector)
        model = FirmwareModel(spec)
        return self.firmware(config, task, _FirmwareNetworkSelector(selector, model))
