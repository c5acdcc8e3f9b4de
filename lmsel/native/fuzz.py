"""Random and garbage calls into the compiled firmware, to run under the sanitizer build.

Each call is one of the API functions with arguments drawn to hit both sides of every check:
valid observations and garbage (NaN, Inf, negative or huge ranges, bearings past pi, ids out
of range, unsorted or repeated ids, too many observations), good and bad commands and dt,
adds to a full filter, forgets of integrated, unknown and out-of-range identities, and the
own math functions on arbitrary bit patterns, predictions of any magnitude (a speed, turn or
dt that overflows the scalar), frames towards a NaN or Inf goal. After every call
the state must be sound: slot counts in range, identity tables consistent, and the mean and
covariance finite (no NaN spreads silently). Run as
``python -m lmsel.native.fuzz --calls 100000`` with the sanitizer runtime preloaded.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from lmsel.config import Config
from lmsel.engines import SCALARS
from lmsel.native.build import build
from lmsel.native.request import spec_from_request


def _garbage(rng: np.random.Generator, size: int, scale: float) -> np.ndarray:
    values = rng.uniform(-scale, scale, size)
    special = rng.random(size)
    values[special < 0.03] = np.nan
    values[(special >= 0.03) & (special < 0.05)] = np.inf
    values[(special >= 0.05) & (special < 0.07)] = -np.inf
    return values


def _extreme(rng: np.random.Generator) -> tuple[float, float, float]:
    """A finite command and dt of any magnitude: speeds and turns up to 1e40 (Inf in float),
    a dt from 1e-320 (subnormal, or 0 in float) to 1e3 s."""
    v, w = rng.choice([-1.0, 1.0], 2) * 10.0 ** rng.uniform(-3, 40, 2)
    return float(v), float(w), float(10.0 ** rng.uniform(-320, 3))


def check_sound(native, state) -> None:
    spec, ffi = native.spec, native.ffi
    m = state.n_landmarks
    assert 0 <= m <= spec.capacity, f"n_landmarks {m}"
    n = 3 + 2 * m
    dtype = spec.numerics.dtype
    mean = np.frombuffer(ffi.buffer(state.mean), dtype=dtype)[:n]
    cov = np.frombuffer(ffi.buffer(state.cov), dtype=dtype)[: n * (n + 1) // 2]
    assert np.isfinite(mean).all(), "mean holds NaN or Inf"
    assert np.isfinite(cov).all(), "covariance holds NaN or Inf"
    status = np.frombuffer(ffi.buffer(state.status), dtype=spec.slot_dtype)
    slots = np.frombuffer(ffi.buffer(state.slot_id), dtype=np.int32)
    for slot in range(m):
        assert status[slots[slot]] == slot, "slot table and identity table disagree"
    assert (slots[m:] == -1).all(), "a free slot names an identity"
    assert (status >= 0).sum() == m, "an identity names a free slot"
    assert (status >= -2).all() and (status < m).all(), "identity table out of range"


def fuzz(calls: int, seed: int, scalar: str = "float", capacity: int = 3, sanitize: bool = True,
         policy: str | None = None):  # fmt: skip
    """``calls`` random calls into the firmware of ``policy`` (default: the reference one; a
    replacing policy's build replaces in every full step); returns the statuses' counts, the
    forget calls' and the replacements made."""
    config = Config().with_overrides(
        **{"filter.capacity": capacity, "world.n_landmarks": 20, "filter.gate_probability": 0.99}
    )
    spec = spec_from_request(config, policy, scalar)
    native = build(spec, sanitize=sanitize)
    ffi, lib = native.ffi, native.lib
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    T = spec.numerics.dtype
    n_ids = spec.n_ids
    state = ffi.new("lmsel_state *")
    out = ffi.new("lmsel_output *")
    ids = np.zeros(2 * n_ids, dtype=np.int32)
    ranges = np.zeros(2 * n_ids, dtype=T)
    bearings = np.zeros(2 * n_ids, dtype=T)
    features = np.zeros(spec.feature_count, dtype=T)
    pointers = [ffi.from_buffer(a) for a in (ids, ranges, bearings, features)]
    ids_p = ffi.cast("int32_t *", pointers[0])
    ranges_p = ffi.cast("lmsel_scalar *", pointers[1])
    bearings_p = ffi.cast("lmsel_scalar *", pointers[2])
    features_p = ffi.cast("lmsel_scalar *", pointers[3])
    accept = ffi.new("int32_t *")
    sin_cos = ffi.new("lmsel_scalar[2]")
    lib.lmsel_init(state)
    counts: dict[int, int] = {}
    forgets: dict[int, int] = {}  # the forget calls' statuses, also in counts
    replaced = 0  # decisions that forgot a landmark for a new one (a replacing build)
    for _ in range(calls):
        kind = rng.integers(0, 11)
        garbage = rng.random() < 0.3
        if kind <= 3:  # a step, mostly plausible
            count = int(rng.integers(0, n_ids + 1)) if rng.random() > 0.01 else n_ids + 3
            chosen = np.sort(rng.choice(n_ids, size=min(count, n_ids), replace=False))
            ids[: len(chosen)] = chosen
            ranges[:count] = rng.uniform(0.0, float(spec.config.sensor.max_range), count)
            bearings[:count] = rng.uniform(-np.pi, np.pi, count)
            if garbage and count:
                where = rng.integers(0, count)
                pick = rng.integers(0, 4)
                if pick == 0:
                    ranges[where] = _garbage(rng, 1, 1e3)[0]
                elif pick == 1:
                    bearings[where] = _garbage(rng, 1, 10.0)[0]
                elif pick == 2:
                    ids[where] = rng.integers(-5, n_ids + 5)
                else:
                    ids[:count] = ids[:count][::-1]
            status = lib.lmsel_step(state, count, ids_p, ranges_p, bearings_p, out)
            if spec.replaces:
                replaced += sum(out.evicted_id[i] >= 0 for i in range(out.n_decisions))
            if status == 12:  # finished: start again
                lib.lmsel_init(state)
            for i in range(out.n_observations):  # refused alone: tallied by their reason
                if out.obs_status[i]:
                    counts[int(out.obs_status[i])] = counts.get(int(out.obs_status[i]), 0) + 1
        elif kind == 4:
            if garbage:
                v, w, dt = _garbage(rng, 3, 3.0) if rng.random() < 0.5 else _extreme(rng)
            else:
                v, w, dt = (*rng.uniform(-1, 1, 2), 0.5)
            status = lib.lmsel_predict(state, v, w, dt)
        elif kind == 5:
            landmark = int(rng.integers(-2, n_ids + 2))
            r, b = _garbage(rng, 2, 20.0) if garbage else (rng.uniform(0, 12), rng.uniform(-3, 3))
            status = lib.lmsel_add_landmark(state, landmark, r, b)
        elif kind == 6:
            count = int(rng.integers(0, 6))
            ids[:count] = np.sort(rng.choice(n_ids, size=count, replace=False))
            ranges[:count] = rng.uniform(0, 12, count)
            bearings[:count] = _garbage(rng, count, 4.0) if garbage else rng.uniform(-3, 3, count)
            status = lib.lmsel_update(state, count, ids_p, ranges_p, bearings_p)
        elif kind == 7:
            r, b = rng.uniform(0, 12), rng.uniform(-3, 3)
            status = lib.lmsel_features(state, r, b, features_p)
            if status == 0:
                lib.lmsel_select(features_p, accept)
        elif kind == 8:
            bits = rng.integers(0, 2**63, dtype=np.int64).astype(np.uint64)
            x = (
                np.array([bits]).view(np.float64)[0]
                if T == np.float64
                else np.array([np.uint32(bits & np.uint64(0xFFFFFFFF))]).view(np.float32)[0]
            )
            lib.lmsel_sincos(x, sin_cos, sin_cos + 1)
            lib.lmsel_atan2(x, rng.normal())
            lib.lmsel_exp(x)
            lib.lmsel_wrap(x)
            status = 0
        elif kind == 9:  # forget: mostly an integrated landmark, else any identity
            m = state.n_landmarks
            if m and rng.random() < 0.7:
                landmark = int(state.slot_id[int(rng.integers(0, m))])
            else:
                landmark = int(rng.integers(-2, n_ids + 2))
            status = lib.lmsel_forget(state, landmark)
            forgets[int(status)] = forgets.get(int(status), 0) + 1
        elif rng.random() < 0.1:
            status = lib.lmsel_init(state)
        else:  # a frame towards a goal, NaN or Inf one time in five
            count = int(rng.integers(0, 4))
            ids[:count] = np.sort(rng.choice(n_ids, size=count, replace=False))
            ranges[:count] = rng.uniform(0, float(spec.config.sensor.max_range), count)
            bearings[:count] = rng.uniform(-np.pi, np.pi, count)
            goal = ffi.new("lmsel_scalar[2]", list(_garbage(rng, 2, 50.0)))
            if rng.random() < 0.2:
                goal[int(rng.integers(0, 2))] = float(rng.choice([np.nan, np.inf, -np.inf]))
            status = lib.lmsel_observe(
                state, count, ids_p, ranges_p, bearings_p, goal, 1, ffi.NULL, ffi.NULL, out
            )
        counts[int(status)] = counts.get(int(status), 0) + 1
        check_sound(native, state)
    return counts, forgets, replaced


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scalar", choices=SCALARS, default="float")
    parser.add_argument("--no-sanitize", action="store_true")
    parser.add_argument("--policy", default=None, help="a compressed policy (default: reference)")
    parser.add_argument(
        "--verify-episodes", type=int, default=0, help="also run lock-step verify episodes"
    )
    args = parser.parse_args(argv)
    counts, forgets, replaced = fuzz(
        args.calls, args.seed, args.scalar, sanitize=not args.no_sanitize, policy=args.policy
    )
    print(f"fuzz: {args.calls} calls, statuses {dict(sorted(counts.items()))}")
    print(f"forget: {sum(forgets.values())} calls, statuses {dict(sorted(forgets.items()))}")
    print(f"replaced: {replaced} landmarks")
    if args.verify_episodes:
        from lmsel.native.firmware import CFirmware
        from lmsel.native.verify import verify

        spec = spec_from_request(Config(), args.policy, args.scalar)
        compiled = CFirmware(build(spec, sanitize=not args.no_sanitize))
        report = verify(
            spec, args.verify_episodes, args.seed, compiled=compiled,
            forget_episodes=args.verify_episodes,
        )  # fmt: skip
        print(
            f"verify: {report.episodes} episodes, {report.steps} steps bit-identical, then "
            f"{report.forget_episodes} with {report.forgets} forget calls"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
