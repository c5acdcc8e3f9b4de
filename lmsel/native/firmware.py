"""The compiled firmware behind the interface of :class:`lmsel.exact.firmware.FirmwareModel`.

``init``, ``step``, ``observe``, ``predict``, ``update``, ``add_landmark``, ``forget`` and
``snapshot`` mean exactly what they mean for the model, so that the episode driver and the
lock-step verifier treat the two alike. An external selector (a
Python callable ``decide(landmark, features) -> bool``) is called back from C through cffi's
``extern "Python"``.
"""

from __future__ import annotations

import numpy as np

from lmsel.exact.firmware import StepOutput
from lmsel.exact.status import Status
from lmsel.native.build import NativeModule, build

_REGISTERED: set[int] = set()


def _register_callback(native: NativeModule) -> None:
    if id(native.ffi) in _REGISTERED:
        return
    ffi = native.ffi
    count = native.spec.feature_count
    dtype = native.spec.numerics.dtype

    @ffi.def_extern(name="lmsel_python_decide")
    def _decide(user, landmark, features):
        # cffi prints an exception raised here and returns 0 ("reject"), and the C goes on:
        # a Ctrl-C or SIGTERM arriving in a decision was a traceback, and the command went
        # on to exit 0. The exception is kept instead, the C told to reject until it
        # returns, and raised then (CFirmware.raise_pending).
        firmware = ffi.from_handle(user)
        if firmware.pending is not None:
            return 0
        try:
            values = np.frombuffer(ffi.buffer(features, count * dtype.itemsize), dtype=dtype)
            return 1 if firmware.decide(int(landmark), values.copy()) else 0
        except BaseException as exc:  # raised again once the C returns
            firmware.pending = exc
            return 0

    _REGISTERED.add(id(native.ffi))


class CFirmware:
    """One firmware instance in C memory (an ``lmsel_state``)."""

    def __init__(self, spec_or_native, decide=None, sanitize: bool = False):
        native = spec_or_native
        if not isinstance(native, NativeModule):
            native = build(spec_or_native, sanitize=sanitize)
        self.native = native
        self.spec = native.spec
        self.ffi, self.lib = native.ffi, native.lib
        self.T = self.spec.numerics.T
        self.decide = decide
        self.pending: BaseException | None = None  # raised in a callback, for raise_pending
        ffi = self.ffi
        self.state = ffi.new("lmsel_state *")
        self.out = ffi.new("lmsel_output *")
        n = self.spec.n_ids
        self._ids = np.zeros(n, dtype=np.int32)
        self._ranges = np.zeros(n, dtype=self.T)
        self._bearings = np.zeros(n, dtype=self.T)
        self._ids_p = ffi.cast("int32_t *", ffi.from_buffer(self._ids))
        self._ranges_p = ffi.cast("lmsel_scalar *", ffi.from_buffer(self._ranges))
        self._bearings_p = ffi.cast("lmsel_scalar *", ffi.from_buffer(self._bearings))
        if decide is not None:
            _register_callback(native)
            self._handle = ffi.new_handle(self)
        self.init()

    def init(self) -> None:
        self.lib.lmsel_init(self.state)

    def raise_pending(self) -> None:
        """After a C call that may have called ``decide`` back: raise what it raised."""
        if self.pending is not None:
            exc, self.pending = self.pending, None
            raise exc

    def callback(self) -> tuple:
        """``(decide, user)``, the last arguments of every C entry point that takes an
        external selector: the cffi callback and this instance's handle (``decide`` is
        called back with it), or two NULLs when the built-in network decides."""
        if self.decide is None:
            return self.ffi.NULL, self.ffi.NULL
        return self.lib.lmsel_python_decide, self._handle

    def init_at(self, x, y, theta) -> Status:
        return Status(self.lib.lmsel_init_at(self.state, self.T(x), self.T(y), self.T(theta)))

    def observe(self, ids, ranges, bearings, goal, allow_selection: bool) -> StepOutput:
        """lmsel_observe: fuse and decide, no controller."""
        count = len(ids)
        if count > self.spec.n_ids:
            return StepOutput(Status.ERR_COUNT, self.T(0), self.T(0), *[self.T(0)] * 3, False)
        self._ids[:count] = ids
        self._ranges[:count] = ranges
        self._bearings[:count] = bearings
        goal_c = self.ffi.new("lmsel_scalar[2]", [float(goal[0]), float(goal[1])])
        decide, user = self.callback()
        status = self.lib.lmsel_observe(
            self.state, count, self._ids_p, self._ranges_p, self._bearings_p, goal_c,
            int(bool(allow_selection)), decide, user, self.out,
        )  # fmt: skip
        self.raise_pending()
        return self._output(status)

    def mean_xy(self):
        return self.T(self.state.mean[0]), self.T(self.state.mean[1])

    def predict(self, v, w, dt) -> Status:
        return Status(self.lib.lmsel_predict(self.state, self.T(v), self.T(w), self.T(dt)))

    def update(self, ids, ranges, bearings) -> Status:
        """lmsel_update: fuse observations of integrated landmarks, no selection."""
        count = len(ids)
        if count > self.spec.n_ids:  # the C would refuse it too; the buffers cannot hold it
            return Status.ERR_COUNT
        self._ids[:count] = ids
        self._ranges[:count] = ranges
        self._bearings[:count] = bearings
        return Status(
            self.lib.lmsel_update(self.state, count, self._ids_p, self._ranges_p, self._bearings_p)
        )

    def add_landmark(self, landmark, rng, bearing) -> Status:
        return Status(
            self.lib.lmsel_add_landmark(self.state, int(landmark), self.T(rng), self.T(bearing))
        )

    def forget(self, landmark) -> Status:
        """lmsel_forget: marginalise an integrated landmark out, freeing its slot."""
        return Status(self.lib.lmsel_forget(self.state, int(landmark)))

    def step(self, ids, ranges, bearings) -> StepOutput:
        count = len(ids)
        if count > self.spec.n_ids:  # the C would refuse it too; the buffers cannot hold it
            return StepOutput(Status.ERR_COUNT, self.T(0), self.T(0), *[self.T(0)] * 3, False)
        self._ids[:count] = ids
        self._ranges[:count] = ranges
        self._bearings[:count] = bearings
        out = self.out
        if self.decide is None:
            status = self.lib.lmsel_step(
                self.state, count, self._ids_p, self._ranges_p, self._bearings_p, out
            )
        else:
            status = self.lib.lmsel_step_external(
                self.state,
                count,
                self._ids_p,
                self._ranges_p,
                self._bearings_p,
                self.lib.lmsel_python_decide,
                self._handle,
                out,
            )
            self.raise_pending()
        return self._output(status)

    def _output(self, status) -> StepOutput:
        out, T = self.out, self.T
        decisions = out.n_decisions
        return StepOutput(
            Status(status),
            T(out.v),
            T(out.w),
            T(out.x),
            T(out.y),
            T(out.theta),
            bool(out.done),
            [int(out.decision_id[i]) for i in range(decisions)],
            [bool(out.accepted[i]) for i in range(decisions)],
            [int(out.obs_status[i]) for i in range(out.n_observations)],
            [int(out.evicted_id[i]) if self.spec.replaces else -1 for i in range(decisions)],
        )

    def snapshot(self) -> dict[str, bytes]:
        st, ffi, T = self.state, self.ffi, self.T
        return {
            "mean": bytes(ffi.buffer(st.mean)),
            "cov": bytes(ffi.buffer(st.cov)),
            "n_landmarks": np.int32(st.n_landmarks).tobytes(),
            "slot_id": bytes(ffi.buffer(st.slot_id)),
            "status": bytes(ffi.buffer(st.status)),
            "v": T(st.v).tobytes(),
            "w": T(st.w).tobytes(),
            "travelled": T(st.travelled).tobytes(),
            "leg": np.int32(st.leg).tobytes(),
            "n_gated": np.uint32(st.n_gated).tobytes(),
            **({"rng": np.uint64(st.rng).tobytes()} if self.spec.has_builtin_rng else {}),
        }

    def seed(self, seed: int) -> Status:
        """lmsel_seed: restart the built-in random selector's generator."""
        return Status(self.lib.lmsel_seed(self.state, int(seed)))
