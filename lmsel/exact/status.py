"""The status codes of the firmware API: one enum, emitted into the C header from here."""

from __future__ import annotations

from enum import IntEnum


class Status(IntEnum):
    """Every firmware function that can fail returns one of these (LMSEL_<NAME> in C).

    On any error the state is left as it was before the call, except in ``step``, where the
    update batches already fused stay fused (each batch is all-or-nothing) and the step
    returns at the failing phase; the state is then a valid filter state, never a torn one.
    """

    OK = 0
    ERR_NULL = 1  # a NULL pointer argument
    ERR_OBSERVATION = 2  # range or bearing NaN, Inf or outside [0, max_range] x [-pi, pi]
    ERR_ID = 3  # a landmark identity outside [0, N)
    ERR_ORDER = 4  # observations not in strictly ascending identity order
    ERR_COUNT = 5  # more observations than identities, or a negative count
    ERR_DT = 6  # dt <= 0, NaN or Inf
    ERR_CONTROL = 7  # v or w NaN or Inf
    ERR_FULL = 8  # no free landmark slot
    ERR_NOT_INTEGRATED = 9  # an update names a landmark without a slot
    ERR_ALREADY_INTEGRATED = 10  # a landmark added twice
    ERR_DIVERGED = 11  # a covariance lost positive definiteness (Cholesky failed)
    ERR_FINISHED = 12  # step called after the task's last subgoal was reached
    ERR_FEATURES = 13  # a feature came out NaN (only if the state is corrupt)
