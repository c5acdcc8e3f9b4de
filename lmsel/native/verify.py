"""Lock-step verification: the compiled C against the exact engine, every byte of every step.

Both firmwares receive the same observations from one world (:mod:`lmsel.exact.world`).
After each step the outputs (status, command, estimate, decisions) and the whole state
(mean, packed covariance, slot table, identity table, command, distance, leg) must be
identical bytes; the first difference stops the run with the step, the field and both
values in hex. Because the outputs agree, the world moves identically, so the comparison
holds over whole closed-loop episodes.

Each episode is then run once more in the c engine's compiled loop (world and firmware in C)
and must give the same steps, decisions, error and per-step state hashes.

``LockStep`` also drives the pieces of a step (``predict``, ``update``, ``add_landmark``,
``forget``) on both, compared the same way, for the API calls a closed loop does not make on
its own. ``verify(..., forget_episodes=F)`` adds F closed-loop episodes in which a forget
call follows every ``FORGET_PERIOD``-th step (:func:`forget_target`: integrated landmarks,
and now and then an identity out of range or without a slot); the compiled loop knows no
forget, so those episodes are compared call by call only.

The same run can record golden vectors (:mod:`lmsel.native.golden`) for the standalone C
replay harness.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lmsel.exact.episode import run_firmware_episode
from lmsel.exact.firmware import FirmwareModel, StepOutput
from lmsel.exact.spec import FirmwareSpec
from lmsel.native.engine import FusedEngine
from lmsel.native.firmware import CFirmware
from lmsel.native.golden import FORGET, INIT_AT, OBSERVE, PREDICT, fnv1a64
from lmsel.seeding import Purpose, episode_seed

OUTPUT_FIELDS = (
    "status", "v", "w", "x", "y", "theta", "done", "decision_ids", "accepted", "obs_status",
    "evicted",
)  # fmt: skip


class DivergenceError(AssertionError):
    """The C and the model disagree; the message names episode, step, field and values."""


def describe_value(data: bytes, dtype: np.dtype, index: int | None = None) -> str:
    """A value as its float.hex and its raw bits, e.g. ``0x1.8p+1 (0x40400000)``."""
    values = np.frombuffer(data, dtype=dtype)
    value = values[index or 0]
    if np.issubdtype(dtype, np.floating):
        bits = value.view(np.uint32 if dtype.itemsize == 4 else np.uint64)
        return f"{float(value).hex()} (0x{int(bits):0{dtype.itemsize * 2}x})"
    return str(int(value))


STATE_DTYPES = {
    "mean": "scalar",
    "cov": "scalar",
    "v": "scalar",
    "w": "scalar",
    "travelled": "scalar",
    "n_landmarks": np.int32,
    "slot_id": np.int32,
    "status": "slot",
    "leg": np.int32,
    "n_gated": np.uint32,
    "rng": np.uint64,  # the built-in random selector's generator (export --selector random)
}


def first_difference(
    a: dict[str, bytes], b: dict[str, bytes], scalar: np.dtype, slot: np.dtype
) -> str | None:
    for name in a:
        if a[name] == b[name]:
            continue
        kind = STATE_DTYPES[name]
        dtype = np.dtype(scalar if kind == "scalar" else slot if kind == "slot" else kind)
        left = np.frombuffer(a[name], dtype=dtype)
        right = np.frombuffer(b[name], dtype=dtype)
        index = 0
        for i in range(len(left)):
            if left[i : i + 1].tobytes() != right[i : i + 1].tobytes():
                index = i
                break
        where = f"{name}[{index}]" if len(left) > 1 else name
        return (
            f"{where}: exact {describe_value(a[name], dtype, index)} vs "
            f"c {describe_value(b[name], dtype, index)}"
        )
    return None


def _output_bytes(out: StepOutput) -> dict[str, object]:
    return {
        "status": int(out.status),
        "v": out.v.tobytes(),
        "w": out.w.tobytes(),
        "x": out.x.tobytes(),
        "y": out.y.tobytes(),
        "theta": out.theta.tobytes(),
        "done": bool(out.done),
        "decision_ids": list(out.decision_ids),
        "accepted": list(out.accepted),
        "obs_status": list(out.obs_status),
        "evicted": list(out.evicted),
    }


class LockStep:
    """Steps the model and the C together and compares everything after each step."""

    def __init__(self, model: FirmwareModel, compiled: CFirmware, episode: int = 0):
        self.model, self.compiled = model, compiled
        self.episode = episode
        self.step_index = 0
        self.dtype = np.dtype(model.spec.numerics.dtype)

    def init(self) -> None:
        self.model.init()
        self.compiled.init()
        self.step_index = 0
        self._compare_state("init")

    def _compare_state(self, when: str) -> None:
        problem = first_difference(
            self.model.snapshot(), self.compiled.snapshot(), self.dtype, self.model.spec.slot_dtype
        )
        if problem:
            raise DivergenceError(f"episode {self.episode} step {when}: state {problem}")

    def step(self, ids, ranges, bearings) -> StepOutput:
        expected = self.model.step(ids, ranges, bearings)
        got = self.compiled.step(ids, ranges, bearings)
        a, b = _output_bytes(expected), _output_bytes(got)
        for name in OUTPUT_FIELDS:
            if a[name] != b[name]:
                if isinstance(a[name], bytes):
                    values = (
                        describe_value(a[name], self.dtype),
                        describe_value(b[name], self.dtype),
                    )
                else:
                    values = (a[name], b[name])
                raise DivergenceError(
                    f"episode {self.episode} step {self.step_index}: output {name}: "
                    f"exact {values[0]} vs c {values[1]}"
                )
        self._compare_state(str(self.step_index))
        self.step_index += 1
        return expected

    def _status_call(self, name: str, *args):
        """One call that returns a status, on both; the statuses and then the states must be
        equal."""
        a, b = getattr(self.model, name)(*args), getattr(self.compiled, name)(*args)
        if a != b:
            raise DivergenceError(
                f"episode {self.episode} call {self.step_index}: {name} status exact {a!r} vs "
                f"c {b!r}"
            )
        self._compare_state(str(self.step_index))
        self.step_index += 1
        return a

    def predict(self, v, w, dt):
        return self._status_call("predict", v, w, dt)

    def update(self, ids, ranges, bearings):
        """lmsel_update against FirmwareModel.update."""
        return self._status_call("update", ids, ranges, bearings)

    def add_landmark(self, landmark, rng, bearing):
        return self._status_call("add_landmark", landmark, rng, bearing)

    def forget(self, landmark):
        """lmsel_forget against FirmwareModel.forget."""
        return self._status_call("forget", landmark)


def _compare_fused(episode: int, expected, hashes, got, got_hashes) -> None:
    """The compiled episode loop (world in C) against the lock-step run of the same seed."""
    where = f"episode {episode}: c engine's compiled loop"
    if got.steps != expected.steps:
        raise DivergenceError(f"{where} ran {got.steps} steps, the exact engine {expected.steps}")
    for name in ("decision_steps", "decision_ids", "accepted"):
        if getattr(got, name).tolist() != getattr(expected, name).tolist():
            raise DivergenceError(f"{where}: {name} differ")
    if got.n_evicted != expected.n_evicted:
        raise DivergenceError(f"{where}: {got.n_evicted} evictions, exact {expected.n_evicted}")
    mismatch = np.flatnonzero(np.asarray(hashes, dtype=np.uint64) != got_hashes)
    if mismatch.size:
        step = int(mismatch[0])
        raise DivergenceError(
            f"{where} step {step}: state hash 0x{int(got_hashes[step]):016x}, "
            f"exact 0x{hashes[step]:016x}"
        )
    if got.error != expected.error:
        raise DivergenceError(f"{where}: error {got.error!r} vs exact {expected.error!r}")


class ReplayLockStep(LockStep):
    """The replay calls (init_at, predict, observe) on both firmwares, compared after each,
    and recorded as golden vectors when a recorder is given."""

    def __init__(self, model, compiled, episode: int = 0, recorder=None):
        super().__init__(model, compiled, episode)
        self.recorder = recorder
        self.evicted = 0  # landmarks a replacing firmware forgot in this segment

    def _record_status(self, kind: int, status, args) -> None:
        if self.recorder is not None:
            self.recorder.record_status(
                self.episode, self.step_index, status, self.model.snapshot(), kind, args
            )

    def init_at(self, x, y, theta):
        a, b = self.model.init_at(x, y, theta), self.compiled.init_at(x, y, theta)
        if a != b:
            raise DivergenceError(f"segment {self.episode}: init_at status {a!r} vs {b!r}")
        self._compare_state("init")
        self._record_status(INIT_AT, a, (x, y, theta))
        self.step_index += 1
        return a

    def predict(self, v, w, dt):
        a, b = self.model.predict(v, w, dt), self.compiled.predict(v, w, dt)
        if a != b:
            raise DivergenceError(
                f"segment {self.episode} call {self.step_index}: predict {a!r} vs {b!r}"
            )
        self._compare_state(str(self.step_index))
        self._record_status(PREDICT, a, (v, w, dt))
        self.step_index += 1
        return a

    def observe(self, ids, ranges, bearings, goal, allow):
        expected = self.model.observe(ids, ranges, bearings, goal, allow)
        got = self.compiled.observe(ids, ranges, bearings, goal, allow)
        a, b = _output_bytes(expected), _output_bytes(got)
        for name in OUTPUT_FIELDS:
            if a[name] != b[name]:
                raise DivergenceError(
                    f"segment {self.episode} call {self.step_index}: observe {name} differs"
                )
        self._compare_state(str(self.step_index))
        self.evicted += sum(e >= 0 for e in expected.evicted)
        if self.recorder is not None:
            self.recorder.record(
                self.episode, self.step_index, (ids, ranges, bearings), expected,
                self.model.snapshot(), OBSERVE, (goal[0], goal[1], 0.0), int(bool(allow)),
            )  # fmt: skip
        self.step_index += 1
        return expected

    def mean_xy(self):
        return self.model.mean_xy()


def verify_replay(spec: FirmwareSpec, cut, recorder=None) -> VerifyReport:
    """The model and the C on replayed real segments, every call compared."""
    from lmsel.exact.replay import run_replay_firmware

    model, compiled = FirmwareModel(spec), CFirmware(spec)
    report = VerifyReport()
    for number, segment in enumerate(cut):
        lock = ReplayLockStep(model, compiled, episode=number, recorder=recorder)
        result = run_replay_firmware(segment, lock)
        report.episodes += 1
        report.steps += lock.step_index
        report.gated += model.n_gated
        report.evicted += lock.evicted
        report.full_episodes += int(model.n_landmarks == spec.capacity)
        report.errors.append(result["error"])
    return report


FORGET_PERIOD = 9  # steps between two forget calls in verify's forget episodes


def forget_target(model: FirmwareModel, call: int) -> int:
    """The identity the ``call``-th forget of an episode names: every fourth an unknown one
    (alternately out of range and one without a slot), else an integrated landmark, the slot
    walking by 7 so that first, middle and last slots all go."""
    m, n_ids = model.n_landmarks, model.spec.n_ids
    if call % 4 == 3 or m == 0:
        if call % 8 == 7:
            return n_ids
        free = [i for i in range(n_ids) if model.status[i] < 0]
        return free[0] if free else -1
    return int(model.slot_id[(7 * call) % m])


@dataclass
class VerifyReport:
    episodes: int = 0
    steps: int = 0
    decisions: int = 0
    accepted: int = 0
    evicted: int = 0  # accepted decisions that forgot a landmark (a replacing firmware)
    full_episodes: int = 0  # episodes that filled every slot
    gated: int = 0  # observations refused by the innovation gate
    errors: list[float] = field(default_factory=list)
    forget_episodes: int = 0  # episodes with forget calls, counted apart from the above
    forget_steps: int = 0
    forgets: int = 0  # forget calls compared
    forgotten: int = 0  # of them, landmarks actually removed


def verify(
    spec: FirmwareSpec,
    episodes: int,
    seed: int,
    compiled: CFirmware | None = None,
    recorder=None,
    forget_episodes: int = 0,
) -> VerifyReport:
    """Run ``episodes`` closed-loop episodes in lock step, then ``forget_episodes`` with
    forget calls interleaved (episode indices ``episodes ..``); raises DivergenceError."""
    config, task = spec.config, spec.task
    model = FirmwareModel(spec)
    compiled = compiled or CFirmware(spec)
    fused = FusedEngine(spec, native=compiled.native)
    report = VerifyReport()
    for index in range(episodes):
        lock = LockStep(model, compiled, episode=index)
        hashes = []

        def on_step(step, inputs, out, index=index, hashes=hashes):
            state = model.snapshot()
            hashes.append(fnv1a64(state["mean"] + state["cov"]))
            if recorder is not None:
                recorder.record(index, step, inputs, out, state)

        episode = episode_seed(seed, Purpose.EVALUATION, index)
        result = run_firmware_episode(config, task, lock, episode, on_step)
        _compare_fused(index, result, hashes, *fused.run(episode, hashes=True))
        report.episodes += 1
        report.steps += result.steps
        report.decisions += len(result.accepted)
        report.accepted += int(result.accepted.sum())
        report.evicted += result.n_evicted
        report.full_episodes += int(model.n_landmarks == spec.capacity)
        report.gated += model.n_gated
        report.errors.append(result.error)
    for index in range(episodes, episodes + forget_episodes):
        _verify_forget_episode(config, task, model, compiled, seed, index, recorder, report)
    return report


def _verify_forget_episode(config, task, model, compiled, seed, index, recorder, report) -> None:
    """One closed-loop episode with a forget after every FORGET_PERIOD-th step, on both."""
    lock = LockStep(model, compiled, episode=index)
    calls = [0]

    def on_step(step, inputs, out):
        if recorder is not None:
            recorder.record(index, step, inputs, out, model.snapshot())
        if out.done or step % FORGET_PERIOD != FORGET_PERIOD - 1:
            return
        landmark = forget_target(model, calls[0])
        calls[0] += 1
        status = lock.forget(landmark)
        report.forgets += 1
        report.forgotten += int(status == 0)
        if recorder is not None:
            recorder.record_status(index, step, status, model.snapshot(), FORGET, (landmark, 0, 0))

    result = run_firmware_episode(
        config, task, lock, episode_seed(seed, Purpose.EVALUATION, index), on_step
    )
    report.forget_episodes += 1
    report.forget_steps += result.steps
