"""Network episodes for the parameter search, without a compile per candidate.

A compressed policy on the firmware's engines is compiled with its parameters as constants
(:class:`lmsel.native.engine.FirmwareRunner`): about 2 s per network, while an episode takes
about 1 ms. CMA-ES evaluates hundreds of parameter vectors, so here the firmware is built
once without a network and the decision is made in the callback by the firmware's own
network arithmetic, :meth:`lmsel.exact.firmware.FirmwareModel.select` (the twin of the C's
``lmsel_select``: the same rounded parameters, the same operations in the same order), on
the features the C computed. The episodes are therefore those of the compiled network, bit
for bit (``tests/test_compression_search.py`` compares them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lmsel.exact.firmware import FirmwareModel
from lmsel.exact.spec import firmware_spec
from lmsel.native.engine import FirmwareRunner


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


@dataclass(frozen=True)
class SearchRunner:
    """``runner(config, task, selector)`` like :class:`FirmwareRunner`, but a compressed
    policy is decided in the callback (one build for every candidate); any other selector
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
        model = FirmwareModel(spec)
        return self.firmware(config, task, _FirmwareNetworkSelector(selector, model))
