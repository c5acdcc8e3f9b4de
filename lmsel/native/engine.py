"""The c engine: whole episodes in compiled C, world included.

Python draws the episode's noise (the same SeedSequence streams as every other engine) and
hands the arrays to ``lmsel_sim_run``, which senses, runs the firmware step and moves the
robot until the task ends. Sensor noise, the largest draw, is drawn in chunks as the episode
needs it; the values are those of one full draw. The world is the one of
:mod:`lmsel.exact.world`, so an episode here is bit-identical to the exact engine's
(``lmsel verify`` checks it, per-step state hashes included).

Selectors: the firmware's built-in selector (the network of a compressed policy, or an
exported heuristic); a firmware heuristic (``heuristic``: the C's ready-made
``lmsel_decide_heuristic``, its random coin the world's reserved uniform of the landmark); a
k-NN policy, whose decisions (eq. 14) the k-NN C makes in place
(:class:`lmsel.native.knn.EpisodeDecisions`), so that a training episode never leaves C; or
any Python callable ``decide(landmark, features, uniforms) -> bool`` called back from C at
each first sighting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lmsel.codegen.sim_codes import SIM_FAULT, SIM_NEED_NOISE, SIM_NEED_ROOM
from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.exact.episode import episode_result, run_firmware_episode
from lmsel.exact.firmware import FirmwareFault, FirmwareModel
from lmsel.exact.selectors import (
    FirmwareHeuristic,
    HeuristicSelector,
    heuristic_of,
    not_on_firmware,
)
from lmsel.exact.spec import FirmwareSpec, firmware_replacement, firmware_spec, heuristic_spec
from lmsel.exact.status import Status
from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.qfunction import KnnQ
from lmsel.native.build import NativeModule, build
from lmsel.native.firmware import CFirmware
from lmsel.native.knn import CKnnQ, EpisodeDecisions
from lmsel.tasks import EpisodeInfo
from lmsel.tasks.selection import replaces
from lmsel.world import EpisodeWorld
from lmsel.world.motion import advance, true_velocities


class FusedEngine:
    """Runs episodes of one firmware configuration entirely in C."""

    def __init__(
        self,
        spec: FirmwareSpec,
        native: NativeModule | None = None,
        decide=None,
        heuristic: FirmwareHeuristic | None = None,
        knn: EpisodeDecisions | None = None,
    ):
        """At most one of: ``decide(landmark, features, uniforms)``, a Python selector called
        back from C; ``heuristic``, a firmware heuristic; ``knn``, k-NN decisions made in C.
        With none, the firmware's built-in selector decides."""
        if sum(x is not None for x in (decide, heuristic, knn)) > 1:
            raise ValueError("one of a Python decide, a heuristic or the C k-NN decisions")
        self.spec = spec
        self.decide = decide
        self.knn = knn
        self._world = None
        external = None
        if decide is not None:

            def external(landmark, features):
                return self.decide(landmark, features, self._world.decision_uniforms[landmark])

        self.firmware = CFirmware(native or build(spec), decide=external)
        self.ffi, self.lib = self.firmware.ffi, self.firmware.lib
        self.heuristic = heuristic
        self.sim = self.ffi.new("lmsel_sim *")
        self.config: Config = spec.config
        self.task = spec.task
        self.cap = self.task.step_cap(self.config)
        nominal = self.task.route_length / (self.config.robot.max_speed * self.config.robot.dt)
        # sensor noise is drawn for slightly more than a nominal run, then in quarter steps
        self.first_rows = math.ceil(1.05 * nominal) + 5
        self.true_xy = np.zeros((self.cap, 2))
        self.est_xy = np.zeros((self.cap, 2))
        # one decision per landmark at most, unless the firmware replaces (an evicted landmark
        # comes up again): then the loop asks for room (SIM_NEED_ROOM) and the arrays grow
        self._decision_arrays(spec.n_ids * (2 if spec.replaces else 1))
        self.hashes = np.zeros(self.cap, dtype=np.uint64)
        # (decide, user) for lmsel_sim_run
        if knn is not None:  # the k-NN C's function and struct, cast into this module's types
            self.selector = (
                self.ffi.cast("lmsel_decide_fn", knn.decide_address),
                self.ffi.cast("void *", knn.user_address),
            )
        elif heuristic is not None:
            self.selector = self._selector(heuristic)
        else:
            self.selector = self.firmware.callback()

    def _selector(self, heuristic: FirmwareHeuristic):
        """An lmsel_selector reading this firmware's state, its coins the episode's
        (``self.coins``, refilled by ``run``): (decide, user) for lmsel_sim_run."""
        ffi, lib, num = self.ffi, self.lib, self.spec.numerics
        selector = ffi.new("lmsel_selector *")
        status = lib.lmsel_selector_init(
            selector, int(heuristic.kind), self.firmware.state, float(num.round(heuristic.spacing)),
            float(num.round(heuristic.probability)), heuristic.seed,
        )  # fmt: skip
        if status != Status.OK:
            raise FirmwareFault(Status(status), "lmsel_selector_init")
        self.coins = np.zeros(self.spec.n_ids)
        selector.coins = self._ptr("double *", self.coins)
        return ffi.addressof(lib, "lmsel_decide_heuristic"), selector

    def _decision_arrays(self, room: int) -> None:
        """Room for ``room`` decisions, keeping those made so far."""
        arrays = {"decision_step": np.int32, "decision_id": np.int16, "accepted": np.uint8,
                  "decision_evicted": np.int16}  # fmt: skip
        for name, dtype in arrays.items():
            grown = np.zeros(room, dtype=dtype)
            old = getattr(self, name, None)
            if old is not None:
                grown[: old.shape[0]] = old
            setattr(self, name, grown)

    def _ptr(self, ctype: str, array: np.ndarray):
        return self.ffi.cast(ctype, self.ffi.from_buffer(array))

    def run(self, seed: np.random.SeedSequence, hashes: bool = False, on_world=None):
        """One episode; returns its EpisodeResult (and the per-step state hashes if asked).
        ``on_world(world)`` is called once the episode's world is drawn, before it runs."""
        world = EpisodeWorld(self.config, seed, self.cap, sensor_rows=self.first_rows)
        self._enter(world, on_world)
        self.firmware.init()
        self._place(world.pose, 0)
        code = self._loop(world, hashes)
        if code == SIM_FAULT:
            raise FirmwareFault.of(self.sim.status, f"step {self.sim.step}")
        steps, decisions = self.sim.step, self.sim.n_decisions
        result = episode_result(
            self.task,
            self.true_xy[:steps].copy(),
            self.est_xy[:steps].copy(),
            bool(self.sim.done),
            self.decision_step[:decisions],
            self.decision_id[:decisions],
            self.accepted[:decisions].astype(bool),
            self.decision_evicted[:decisions],
        )
        return (result, self.hashes[:steps].copy()) if hashes else result

    def rollout(self, start: RolloutStart, on_world=None) -> tuple[np.ndarray, np.ndarray, bool]:
        """The rest of an episode from the middle of step ``start.step``, right after a
        decision (an online planner's rollout): the firmware state is ``start.state``, the
        true pose ``start.pose``, the world ``start.world`` (its noise rows from
        ``start.step`` on are the future's; it must hold all ``cap`` rows).

        The rest of step t is the firmware's step without observations (subgoal, control,
        predict) and the world's move with noise row t; then the loop runs from step t + 1.
        Returns the true and estimated positions of steps t..end, and whether the task ended.
        """
        t, sim, ffi = start.step, self.sim, self.ffi
        world = start.world
        if world.sensor_noise.shape[0] < self.cap:
            raise ValueError("a rollout's world holds the sensor noise of every step")
        self._enter(world, on_world)
        ffi.memmove(self.firmware.state, start.state, ffi.sizeof("lmsel_state"))
        out = self.firmware.out
        null = ffi.NULL
        decide, user = self.selector
        status = self.lib.lmsel_step_external(
            self.firmware.state, 0, null, null, null, decide, user, out
        )
        self.firmware.raise_pending()
        if status != Status.OK:
            raise FirmwareFault.of(status, f"rollout at step {t}")
        self.true_xy[t] = start.pose[:2]
        self.est_xy[t] = out.x, out.y
        if out.done:
            return self.true_xy[t : t + 1].copy(), self.est_xy[t : t + 1].copy(), True
        n_speed, n_turn = world.motion_noise[t]
        robot = self.config.robot
        v_true, w_true = true_velocities(robot, out.v, out.w, float(n_speed), float(n_turn))
        self._place(advance(*start.pose, v_true, w_true, robot.dt), t + 1)
        if self._loop(world, hashes=False) == SIM_FAULT:
            raise FirmwareFault.of(sim.status, f"rollout step {sim.step}")
        end = sim.step
        return self.true_xy[t:end].copy(), self.est_xy[t:end].copy(), bool(sim.done)

    def _enter(self, world, on_world) -> None:
        """Make ``world`` the episode's (its coins the heuristic's) and tell ``on_world``."""
        self._world = world
        if on_world is not None:
            on_world(world)
        if self.heuristic is not None:
            self.coins[:] = world.decision_uniforms[:, 0]

    def _place(self, pose, step: int) -> None:
        """The simulator at ``step`` with true ``pose``, no decisions made yet."""
        sim = self.sim
        sim.x, sim.y, sim.theta = pose
        sim.step, sim.cap, sim.status, sim.done, sim.n_decisions = step, self.cap, 0, 0, 0

    def _loop(self, world, hashes: bool) -> int:
        """Run the C loop until the episode ends or faults, giving it noise and room for
        decisions as it asks; returns the last code."""
        sim = self.sim
        decide, user = self.selector
        landmarks = np.ascontiguousarray(world.landmarks)
        motion = np.ascontiguousarray(world.motion_noise)
        while True:
            sim.rows_available = world.sensor_noise.shape[0]
            sim.decision_room = self.accepted.shape[0]
            code = self.lib.lmsel_sim_run(
                self.firmware.state,
                sim,
                self._ptr("double *", landmarks),
                self._ptr("double *", motion),
                self._ptr("double *", world.sensor_noise),
                decide,
                user,
                self._ptr("double *", self.true_xy),
                self._ptr("double *", self.est_xy),
                self._ptr("int32_t *", self.decision_step),
                self._ptr("int16_t *", self.decision_id),
                self._ptr("uint8_t *", self.accepted),
                self._ptr("int16_t *", self.decision_evicted),
                self._ptr("uint64_t *", self.hashes) if hashes else self.ffi.NULL,
            )
            self.firmware.raise_pending()
            if code == SIM_NEED_ROOM:
                self._decision_arrays(2 * self.accepted.shape[0])
            elif code == SIM_NEED_NOISE:
                rows = world.sensor_noise.shape[0]
                world.extend_sensor_noise(rows + max(rows // 4, 16))
            else:
                return code


@dataclass(frozen=True)
class RolloutStart:
    """Where :meth:`FusedEngine.rollout` starts: the bytes of an ``lmsel_state`` in the middle
    of ``step`` (after a decision), the true pose then, and the world to continue in (an
    object with ``landmarks``, ``motion_noise``, ``sensor_noise`` of every step and
    ``decision_uniforms``)."""

    state: bytes
    pose: tuple[float, float, float]
    step: int
    world: object


def episode_info(config: Config, task) -> EpisodeInfo:
    return EpisodeInfo(
        capacity=config.filter.capacity,
        n_landmarks=config.world.n_landmarks,
        selection_length=task.first_leg_length,
        task=task.name,
    )


def runner_for(engine: str, scalar: str | None) -> FirmwareRunner | None:
    """What runs ``--engine``'s episodes: None for the numpy engine (the research code's own
    episode loop; ``scalar`` is not read), else the firmware's engine in ``scalar``."""
    return None if engine == "numpy" else FirmwareRunner(engine, scalar)


@dataclass(frozen=True)
class FirmwareRunner:
    """A picklable factory of episode functions on the exact or the c engine.

    ``runner(config, task, selector)`` returns ``seed -> EpisodeResult``. A compressed policy
    runs as the firmware's built-in network; a k-NN policy decides in the k-NN C on the c
    engine (:class:`_FusedKnnEpisodes`) and through ``decide_state(features, uniforms)``,
    called back at each first sighting with the features the firmware computed, on the exact
    engine (as any other selector with ``decide_state``); the heuristics none, all, m-first,
    equidistant and random run as the firmware's own (``lmsel_decide_heuristic``, twin
    :class:`HeuristicSelector`), the random coin the landmark's reserved uniform as on the
    numpy engine. Information gain needs the research engine's filter and is refused.
    """

    engine: str  # "exact" or "c"
    scalar: str = "float"

    @property
    def name(self) -> str:
        return f"{self.engine}-{self.scalar}"

    @property
    def qfunction(self):
        """The Q-function class a training on this engine learns in: the k-NN C on the c
        engine (its decisions are made in C), the Python KnnQ on the exact engine. The two
        give the same bits."""
        return CKnnQ if self.engine == "c" else KnnQ

    def __call__(self, config: Config, task, selector):
        from lmsel.compression.mlp_policy import ReplacingMlpPolicy

        if replaces(selector) and not isinstance(selector, ReplacingMlpPolicy):
            raise UserError(
                f"--engine {self.engine}: {getattr(selector, 'name', selector)!r} replaces "
                "landmarks, which the firmware does only as a compressed policy's built-in "
                "replacement network (use --engine numpy, or compress the policy)"
            )
        heuristic = heuristic_of(config, task, selector)
        if heuristic is not None:
            spec = heuristic_spec(config, task, heuristic, self.scalar, built_in=False)
        else:
            spec, decide = self._firmware(config, task, selector)
        info = episode_info(config, task)
        if self.engine == "c" and isinstance(selector, KnnPolicy):
            decisions = EpisodeDecisions(
                CKnnQ.twin_of(selector.q), spec.n_ids, self.scalar, selector.record
            )
            return _FusedKnnEpisodes(FusedEngine(spec, knn=decisions), selector, info)
        if self.engine == "c":
            if heuristic is not None:
                return FusedEpisodes(FusedEngine(spec, heuristic=heuristic), selector, info)
            return FusedEpisodes(FusedEngine(spec, decide=decide), selector, info)
        if heuristic is not None:
            return _HeuristicModelEpisodes(config, task, spec, heuristic, selector, info)
        return _ModelEpisodes(config, task, spec, decide, selector, info)

    def _firmware(self, config: Config, task, selector):
        """The firmware spec of ``selector`` and its ``decide(landmark, features, uniforms)``
        (None: the built-in network decides)."""
        from lmsel.compression.mlp_policy import MlpPolicy

        if isinstance(selector, MlpPolicy):
            spec = firmware_spec(
                config, task, selector.features, selector.theta, self.scalar, selector.name,
                replacement=firmware_replacement(selector),
            )  # fmt: skip
            return spec, None
        if hasattr(selector, "decide_state"):
            spec = firmware_spec(config, task, selector.features, None, self.scalar, selector.name)

            def decide(landmark, features, uniforms):
                return selector.decide_state(features, uniforms)

            return spec, decide
        raise UserError(not_on_firmware(self.engine, getattr(selector, "name", selector)))


class FusedEpisodes:
    """``seed -> EpisodeResult`` on the c engine: the selector reset, then the episode in C."""

    def __init__(self, engine: FusedEngine, selector, info: EpisodeInfo):
        self.engine, self.selector, self.info = engine, selector, info

    def __call__(self, seed: np.random.SeedSequence):
        self.selector.reset(self.info)
        return self.engine.run(seed)

    def rollout(self, start: RolloutStart):
        """The rest of an episode from ``start`` (:meth:`FusedEngine.rollout`)."""
        self.selector.reset(self.info)
        return self.engine.rollout(start)


class _FusedKnnEpisodes:
    """``seed -> EpisodeResult`` of a k-NN policy on the c engine, its decisions made in C: the
    policy supplies epsilon and the accept probability, and receives what it would have
    recorded."""

    def __init__(self, engine: FusedEngine, policy: KnnPolicy, info: EpisodeInfo):
        self.engine, self.policy, self.info = engine, policy, info
        self._copied_total = policy.q.total  # of a KnnQ copied into C: it must not learn on

    def _check_not_stale(self) -> None:
        q = self.policy.q
        if q is not self.engine.knn.q and q.total != self._copied_total:
            raise RuntimeError(
                "the policy's KnnQ learned after it was copied into C: on the c engine, learn "
                "in a CKnnQ (FirmwareRunner.qfunction)"
            )

    def _on_world(self, world) -> None:
        policy = self.policy
        self.engine.knn.start(world.decision_uniforms, policy.epsilon, policy.accept_probability)

    def __call__(self, seed: np.random.SeedSequence):
        self._check_not_stale()
        self.policy.reset(self.info)
        result = self.engine.run(seed, on_world=self._on_world)
        states, actions = self.engine.knn.finish()
        if self.policy.record:
            self.policy.states, self.policy.actions = states, actions
        return result

    def rollout(self, start: RolloutStart):
        """The rest of an episode from ``start`` (:meth:`FusedEngine.rollout`); its decisions
        are not recorded."""
        self._check_not_stale()
        self.policy.reset(self.info)
        positions = self.engine.rollout(start, on_world=self._on_world)
        self.engine.knn.finish()
        return positions


class _ModelEpisodes:
    """``seed -> EpisodeResult`` on the exact engine (the firmware's Python model).

    The model calls ``decide(landmark, features)``; the selector also needs the landmark's
    decision uniforms, which belong to the episode's world: ``uniforms`` holds the current
    episode's, set when its world is made."""

    def __init__(self, config: Config, task, spec: FirmwareSpec, decide, selector, info):
        self.config, self.task, self.selector, self.info = config, task, selector, info
        self.decide = decide  # decide(landmark, features, uniforms), or None for the network
        self.uniforms: np.ndarray | None = None
        self.model = FirmwareModel(spec, decide=None if decide is None else self._decide)

    def _decide(self, landmark, features):
        return self.decide(landmark, features, self.uniforms[landmark])

    def _on_world(self, world) -> None:
        self.uniforms = world.decision_uniforms

    def __call__(self, seed: np.random.SeedSequence):
        self.selector.reset(self.info)
        return run_firmware_episode(
            self.config, self.task, self.model, seed, on_world=self._on_world
        )


class _HeuristicModelEpisodes(_ModelEpisodes):
    """``seed -> EpisodeResult`` of a firmware heuristic on the exact engine: the model with
    :class:`HeuristicSelector` (``lmsel_decide_heuristic``'s twin) as its external selector,
    its coins the episode world's reserved uniforms, as the c engine passes them."""

    def __init__(self, config: Config, task, spec: FirmwareSpec, heuristic, selector, info):
        super().__init__(config, task, spec, None, selector, info)
        self.heuristic = HeuristicSelector(
            heuristic.kind, self.model, heuristic.spacing, heuristic.probability, heuristic.seed
        )
        self.model.decide = self.heuristic.decide

    def _on_world(self, world) -> None:
        super()._on_world(world)
        self.heuristic.coins = world.decision_uniforms[:, 0]
