"""The status codes of the firmware API: one enum, emitted into the C header from here.

Each member carries its one-line ``description``; the generated ``lmsel.h`` prints it as the
comment of ``LMSEL_<NAME>``, and the class docstring below lists it, so the meaning of a
status is written once.
"""

from __future__ import annotations

from enum import IntEnum


class DescribedIntEnum(IntEnum):
    """An IntEnum whose members are declared ``NAME = value, "description"``."""

    description: str

    def __new__(cls, value: int, description: str):
        member = int.__new__(cls, value)
        member._value_ = value
        member.description = description
        return member

    @classmethod
    def table(cls) -> str:
        """The members as a reST list, for docstrings."""
        return "\n".join(f"* ``{m.name}`` = {m.value}: {m.description}" for m in cls)


class Status(DescribedIntEnum):
    """Every firmware function that can fail returns one of these (LMSEL_<NAME> in C).

    On any error the state is left as it was before the call, except in ``step``, where the
    update batches already fused stay fused (each batch is all-or-nothing) and the step
    returns at the failing phase; the state is then a valid filter state, never a torn one.
    ``init_at`` reports a start pose that is NaN, Inf or has |theta| > pi as ERR_OBSERVATION,
    and then too keeps the state it had. ``predict`` computes the whole prediction before it
    writes any of it: one whose mean or covariance would hold a NaN or Inf (a speed, turn or
    step that overflows the scalar, or a turn beyond the angle functions' reach) is
    ERR_OVERFLOW. ``update`` fuses its observations in batches of ``LMSEL_UPDATE_BATCH``,
    each all-or-nothing: when a later batch fails, the ones before it stay fused.

    ``step``, ``step_external`` and ``observe`` screen each observation alone: one with a bad
    identity (ERR_ID), one not above the last accepted identity (a duplicate or out of order,
    ERR_ORDER) or a bad range or bearing (ERR_OBSERVATION) is refused in the output's
    ``obs_status`` and the rest of the frame is used; the call then returns OK. Only a bad
    count, NULL arrays or a NaN or Inf goal (ERR_GOAL) fail the whole call, before it
    changes the state. ``update`` screens nothing: one bad observation fails it whole.
    """

    OK = 0, "success"
    ERR_NULL = 1, "a NULL pointer, or no selector (no network, no decide)"
    ERR_OBSERVATION = 2, "range/bearing NaN, Inf or outside [0, max range] x [-pi, pi]"
    ERR_ID = 3, "a landmark identity outside [0, N)"
    ERR_ORDER = 4, "identities not strictly ascending"
    ERR_COUNT = 5, "a count < 0 or > N (more observations than identities)"
    ERR_DT = 6, "dt <= 0, NaN, Inf, or so small that the noise's sqrt(period / dt) overflows"
    ERR_CONTROL = 7, "v or w NaN or Inf"
    ERR_FULL = 8, "no free landmark slot"
    ERR_NOT_INTEGRATED = 9, "an update or forget names a landmark without a slot"
    ERR_ALREADY_INTEGRATED = 10, "a landmark added twice"
    ERR_DIVERGED = 11, "a covariance lost positive definiteness (Cholesky failed)"
    ERR_FINISHED = 12, "called after the task's last subgoal was reached"
    ERR_FEATURES = 13, "a feature came out NaN (only if the state is corrupt)"
    ERR_OVERFLOW = 14, "a prediction came out NaN or Inf (v, w or dt too large for the scalar)"
    ERR_GOAL = 15, "the goal NaN or Inf"


Status.__doc__ = (
    Status.__doc__.rstrip()
    + "\n\n    Members:\n\n"
    + "\n".join("    " + line for line in Status.table().splitlines())
)
