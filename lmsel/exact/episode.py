"""A closed-loop episode with the firmware on the robot's side and the research world outside.

The world (:class:`~lmsel.exact.world.ModelWorld`: the numpy engine's layout and pre-drawn
noise, sensed and moved with the firmware's own double-precision math, as the c engine's
compiled loop does). Each step it senses; the firmware (the Python model, or the
compiled C behind the same interface) fuses, decides, steers and predicts; the world applies
the command. Anything with ``step(ids, ranges, bearings) -> StepOutput`` can be driven, which
is what lets verification run the model and the C in lock step on identical inputs.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from lmsel.config import Config
from lmsel.exact.firmware import FirmwareFault, StepOutput
from lmsel.exact.status import Status
from lmsel.exact.world import ModelWorld
from lmsel.tasks import EpisodeResult, Task


def run_firmware_episode(
    config: Config,
    task: Task,
    firmware,
    seed: np.random.SeedSequence,
    on_step: Callable[[int, tuple, StepOutput], None] | None = None,
    on_world: Callable[[ModelWorld], None] | None = None,
) -> EpisodeResult:
    """Run one episode; ``on_step(step, (ids, ranges, bearings), output)`` sees every step.

    A firmware error status ends the episode with :class:`FirmwareFault`.
    """
    cap = task.step_cap(config)
    world = ModelWorld(config, seed, cap)
    firmware.init()
    if on_world is not None:
        on_world(world)
    true_xy = np.empty((cap, 2))
    est_xy = np.empty((cap, 2))
    decision_steps: list[int] = []
    decision_ids: list[int] = []
    accepted: list[bool] = []
    evicted: list[int] = []
    success = False
    step = 0
    for step in range(cap):
        obs = world.sense(step)
        inputs = (obs.ids, obs.ranges, obs.bearings)
        out = firmware.step(*inputs)
        if on_step is not None:
            on_step(step, inputs, out)
        if out.status != Status.OK:
            raise FirmwareFault.of(out.status, f"step {step}")
        decision_steps += [step] * len(out.decision_ids)
        decision_ids += out.decision_ids
        accepted += out.accepted
        evicted += out.evicted
        true_xy[step] = world.x, world.y
        est_xy[step] = float(out.x), float(out.y)
        if out.done:
            success = True
            break
        world.move(step, float(out.v), float(out.w))
    steps = step + 1
    return episode_result(
        task, true_xy[:steps], est_xy[:steps], success, decision_steps, decision_ids, accepted,
        evicted,
    )  # fmt: skip


def episode_result(
    task: Task, true_xy, est_xy, success: bool, decision_steps, decision_ids, accepted,
    evicted=(),
) -> EpisodeResult:  # fmt: skip
    """The result of a firmware-driven episode from its trajectories and decisions;
    ``evicted`` per decision the identity a replacement forgot, or -1 (empty: none)."""
    decision_steps = np.asarray(decision_steps, dtype=int)
    accepted = np.asarray(accepted, dtype=bool)
    n_evicted = int(np.count_nonzero(np.asarray(evicted, dtype=int) >= 0))
    return EpisodeResult(
        task=task.name,
        error=task.error(task.subgoals[-1], true_xy, est_xy),
        success=success,
        steps=len(true_xy),
        decision_steps=decision_steps,
        decision_ids=np.asarray(decision_ids, dtype=int),
        accepted=accepted,
        returns=task.decision_returns(decision_steps, true_xy, est_xy),
        n_integrated=int(np.count_nonzero(accepted)) - n_evicted,
        n_evicted=n_evicted,
    )
