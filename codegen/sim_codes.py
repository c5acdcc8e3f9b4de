"""The return codes of ``lmsel_sim_run``, the c engine's compiled episode loop.

Defined here once: ``lmsel_sim.h`` is generated with them (``LMSEL_SIM_<NAME>``, with the
description as its comment), and :mod:`lmsel.native.engine` reads them to drive the loop.
"""

from __future__ import annotations

from lmsel.exact.status import DescribedIntEnum


class SimCode(DescribedIntEnum):
    """What ``lmsel_sim_run`` returns; the caller acts on each."""

    FINISHED = 0, "the task is done, or the step cap is reached"
    NEED_NOISE = 1, "more sensor-noise rows are needed: extend and call again"
    FAULT = 2, "the firmware returned an error (sim->status)"
    NEED_ROOM = 3, "a replacing firmware's decisions may outgrow the arrays: grow them, call again"


SIM_FINISHED, SIM_NEED_NOISE, SIM_FAULT = SimCode.FINISHED, SimCode.NEED_NOISE, SimCode.FAULT
SIM_NEED_ROOM = SimCode.NEED_ROOM
