"""A logged segment replayed through a firmware (the exact model or the compiled C).

The firmware starts at the segment's Vicon pose (``init_at``); per period, each motion is
``predict(v, w, dt)`` then ``observe(frame, goal, allow_selection)``, as in
:func:`lmsel.tasks.replay.run_replay` for the numpy engine. The features' bounds are the
firmware's constants (its policy's), not rescaled per segment as the numpy evaluation does.
``on_call(name, output)`` sees every call, which is how the lock-step check compares the model
and the C after each one.
"""

from __future__ import annotations

import numpy as np

from lmsel.exact.firmware import FirmwareFault
from lmsel.exact.status import Status
from lmsel.tasks.replay import Segment


def run_replay_firmware(segment: Segment, firmware, on_call=None) -> dict:
    status = firmware.init_at(*segment.initial_pose)
    if status != Status.OK:
        raise FirmwareFault(Status(status), "init_at")
    est_xy = np.empty((segment.periods, 2))
    for k in range(segment.periods):
        for motion in segment.motions[k]:
            if motion.dt > 0:
                status = firmware.predict(motion.v, motion.w, motion.dt)
                if on_call is not None:
                    on_call("predict", status)
                if status != Status.OK:
                    raise FirmwareFault.of(status, f"segment {segment.index} period {k}")
            if motion.frame is None:
                continue
            frame = motion.frame
            out = firmware.observe(
                frame.ids, frame.ranges, frame.bearings, segment.subgoal,
                k < segment.selection_periods,
            )  # fmt: skip
            if on_call is not None:
                on_call("observe", out)
            if out.status != Status.OK:
                raise FirmwareFault.of(out.status, f"segment {segment.index} period {k}")
        est_xy[k] = [float(v) for v in firmware.mean_xy()]
    after = slice(segment.selection_periods, None)
    error = float(np.mean(np.hypot(*(segment.true_xy[after] - est_xy[after]).T)))
    return {"error": error, "est_xy": est_xy}
