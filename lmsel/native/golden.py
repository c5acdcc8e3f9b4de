"""Golden episode vectors for the standalone C replay harness (``make test-firmware``).

Recorded during a verified lock-step run, so every expected value is one that the exact
engine and the cffi build already agreed on. Written as a C source of constant arrays, not a
data file, so the same vectors run on a host and on a bare-metal target with no file system.
Per step: the observations (identities and the raw bits of ranges and bearings) and the
expected status, command, estimate, done flag, decisions, and FNV-1a 64-bit hashes of the
bytes of the mean and of the packed covariance (little-endian, as both targets store them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lmsel import __version__
from lmsel.exact.firmware import StepOutput
from lmsel.io import atomic_write_all, text_writer

# What a golden record replays (golden_vectors.h, from codegen/templates/c/golden_vectors.h.j2)
STEP, INIT_AT, PREDICT, OBSERVE, FORGET = 0, 1, 2, 3, 4
FNV_OFFSET = 0xCBF29CE484222325
FNV_PRIME = 0x100000001B3


def fnv1a64(data: bytes) -> int:
    h = FNV_OFFSET
    for byte in data:
        h = ((h ^ byte) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
    return h


def harness_files() -> tuple[str, ...]:
    """The files :meth:`GoldenRecorder.write` puts beside the vectors (replay.c, ...)."""
    from lmsel.codegen.backends import C_BACKEND

    return tuple(C_BACKEND.check_files)


class GoldenRecorder:
    def __init__(self, scalar: str):
        self.scalar = scalar
        self.dtype = np.dtype(np.float32 if scalar == "float" else np.float64)
        self.bits = np.uint32 if scalar == "float" else np.uint64
        self.steps: list[tuple] = []
        self.ids: list[int] = []
        self.ranges: list[int] = []
        self.bearings: list[int] = []
        self.decision_ids: list[int] = []
        self.accepted: list[int] = []
        self.evicted: list[int] = []  # per decision: the landmark a replacement forgot, or -1

    def _bits(self, value) -> int:
        return int(np.asarray(value, dtype=self.dtype).view(self.bits))

    def record(
        self,
        episode: int,
        step: int,
        inputs,
        out: StepOutput,
        state: dict,
        kind: int = STEP,
        args=(0, 0, 0),
        allow: int = 0,
    ) -> None:
        """One call: a whole step (kind STEP), or a replay's init_at, predict or observe
        (their scalar arguments in ``args``; observe's goal in args[0:2])."""
        ids, ranges, bearings = inputs
        obs_start, dec_start = len(self.ids), len(self.decision_ids)
        self.ids += [int(i) for i in ids]
        self.ranges += [self._bits(self.dtype.type(r)) for r in ranges]
        self.bearings += [self._bits(self.dtype.type(b)) for b in bearings]
        self.decision_ids += list(out.decision_ids)
        self.accepted += [int(a) for a in out.accepted]
        self.evicted += [int(e) for e in out.evicted]
        self.steps.append(
            (
                episode,
                step,
                len(ids),
                obs_start,
                int(out.status),
                *(self._bits(v) for v in (out.v, out.w, out.x, out.y, out.theta)),
                int(out.done),
                len(out.decision_ids),
                dec_start,
                fnv1a64(state["mean"]),
                fnv1a64(state["cov"]),
                kind,
                *(self._bits(self.dtype.type(a)) for a in args),
                int(allow),
            )
        )

    def record_status(self, episode: int, step: int, status, state: dict, kind: int, args) -> None:
        """A call that returns only a status (init_at, predict, forget: its landmark index
        in args[0], exact in the scalar type)."""
        zero = self.dtype.type(0)
        out = StepOutput(status, zero, zero, zero, zero, zero, False)
        self.record(episode, step, ((), (), ()), out, state, kind, args)

    def c_source(self) -> str:
        bits_type = "uint32_t" if self.scalar == "float" else "uint64_t"
        width = 8 if self.scalar == "float" else 16
        suffix = "u" if self.scalar == "float" else "ull"

        def hexes(values, w, s):
            return (
                ",\n    ".join(
                    ", ".join(f"0x{v:0{w}x}{s}" for v in values[i : i + 6])
                    for i in range(0, len(values), 6)
                )
                or "0"
            )

        def ints(values):
            return (
                ",\n    ".join(
                    ", ".join(str(v) for v in values[i : i + 16]) for i in range(0, len(values), 16)
                )
                or "0"
            )

        rows = []
        for row in self.steps:
            e, s, count, obs, status, v, w, x, y, th, done, n_dec, dec, hm, hc = row[:15]
            kind, a0, a1, a2, allow = row[15:]
            rows.append(
                f"    {{{e}, {s}, {count}, {obs}, {status}, "
                + ", ".join(f"0x{b:0{width}x}{suffix}" for b in (v, w, x, y, th))
                + f", {done}, {n_dec}, {dec}, 0x{hm:016x}ull, 0x{hc:016x}ull, {kind}, "
                + "{"
                + ", ".join(f"0x{b:0{width}x}{suffix}" for b in (a0, a1, a2))
                + f"}}, {allow}}}"
            )
        table = ",\n".join(rows)
        return f"""/* Golden vectors for replay.c, recorded by lmsel {__version__} during a
 * verified lock-step run ({self.scalar}). DO NOT EDIT: regenerate with `make test-firmware`. */
#include "golden_vectors.h"

const uint32_t golden_step_count = {len(self.steps)}u;
const golden_step golden_steps[] = {{
{table}
}};
const int32_t golden_ids[] = {{
    {ints(self.ids)}
}};
const {bits_type} golden_range_bits[] = {{
    {hexes(self.ranges, width, suffix)}
}};
const {bits_type} golden_bearing_bits[] = {{
    {hexes(self.bearings, width, suffix)}
}};
const int16_t golden_decision_ids[] = {{
    {ints(self.decision_ids)}
}};
const uint8_t golden_accepted[] = {{
    {ints(self.accepted)}
}};
const int16_t golden_evicted[] = {{
    {ints(self.evicted)}
}};
"""

    def files(self, name: str, prefix: str = "lmsel") -> dict[str, str]:
        """The vectors as file ``name`` and the harness that replays them (replay.c,
        golden_vectors.h; for an export of that symbol ``prefix``), file name -> text: one
        folder of them and the firmware's build one binary."""
        from lmsel.codegen.generate import render_check, with_prefix

        return with_prefix(render_check(), prefix) | {name: self.c_source()}

    def write(self, path: Path, prefix: str = "lmsel") -> Path:
        """Write the vectors to ``path`` and their harness beside it (:meth:`files`), all of
        them or none (a full disk leaves the earlier ones)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        files = self.files(path.name, prefix).items()
        atomic_write_all([(path.parent / name, text_writer(text)) for name, text in files])
        return path
