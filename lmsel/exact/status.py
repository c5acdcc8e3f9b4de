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
    ``init_at`` reports a start pose that is NaN, Inf or has |theta| > pi as ERR_OBSERVATION.

    ``step``, ``step_external`` and ``observe`` screen each observation alone: one with a bad
    identity (ERR_ID), one not above the last accepted identity (a duplicate or out of order,
    ERR_ORDER) or a bad range or bearing (ERR_OBSERVATION) is refused in the output's
    ``obs_status`` and the rest of the frame is used; the call then returns OK. Only a bad
    count or NULL arrays fail the whole call. ``update`` stays all-or-nothing.
    """

    OK = 0, "success"
    ERR_NULL = 1, "a NULL pointer, or no selector (no network, no decide)"
    ERR_OBSERVATION = 2, "range/bearing NaN, Inf or outside [0, max range] x [-pi, pi]"
    ERR_ID = 3, "a landmark identity outside [0, N)"
    ERR_ORDER = 4, "identities not strictly ascending"
    ERR_COUNT = 5, "a count < 0 or > N (more observations than identities)"
    ERR_DT = 6, "dt <= 0, NaN or Inf"
    ERR_CONTROL = 7, "v or w NaN or Inf"
    ERR_FULL = 8, "no free landmark slot"
    ERR_NOT_INTEGRATED = 9, "an update or forget names a landmark without a slot"
    ERR_ALREADY_INTEGRATED = 10, "a landmark added twice"
    ERR_DIVERGED = 11, "a covariance lost positive definiteness (Cholesky failed)"
    ERR_FINISHED = 12, "called after the task's last subgoal was reached"
    ERR_FEATURES = 13, "a feature came out NaN (only if the state is corrupt)"


Status.__doc__ = (
    Status.__doc__.rstrip()
    + "\n\n    Members:\n\n"
    + "\n".join("    " + line for line in Status.table().splitlines())
)
