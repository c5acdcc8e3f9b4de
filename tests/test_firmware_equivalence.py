"""The compiled C and the exact engine agree on every byte of every step (lmsel verify)."""

import numpy as np
import pytest

from lmsel.config import Config
from lmsel.exact.firmware import FirmwareModel
from lmsel.exact.spec import firmware_spec
from lmsel.exact.status import Status
from lmsel.features import FeatureSpec
from lmsel.native.firmware import CFirmware
from lmsel.native.request import spec_from_request
from lmsel.native.verify import DivergenceError, LockStep, verify
from lmsel.tasks import make_task


@pytest.mark.parametrize("scalar", ["float", "double"])
@pytest.mark.parametrize("task", ["single-goal", "round-trip"])
@pytest.mark.parametrize("capacity", [1, 5, 10, 15])
def test_closed_loop_episodes_are_bit_identical(scalar, task, capacity):
    config = Config().with_overrides(**{"filter.capacity": capacity, "task.name": task})
    spec = spec_from_request(config, None, scalar)
    report = verify(spec, episodes=2 if task == "single-goal" else 1, seed=11)
    assert report.steps > 50 and report.decisions > 0
    if capacity <= 5:  # small filters fill up: the full-capacity path is exercised
        assert report.full_episodes >= 1


def test_a_divergence_is_reported_with_step_field_and_hex():
    spec = spec_from_request(Config().with_overrides(**{"filter.capacity": 3}), None, "float")
    model, compiled = FirmwareModel(spec), CFirmware(spec)
    lock = LockStep(model, compiled)
    lock.init()
    lock.step([], [], [])
    compiled.state.cov[4] = compiled.state.cov[4] * 2  # one covariance element, one step in
    with pytest.raises(DivergenceError, match=r"step 1: state mean\[\d\]: exact 0x.* vs c 0x"):
        lock.step([], [], [])


def _external_spec(config, scalar):
    task = make_task(config)
    features = FeatureSpec.for_scenario(4, config, task)
    return firmware_spec(config, task, features, None, scalar)


def _lock(spec, decide):
    lock = LockStep(FirmwareModel(spec, decide=decide), CFirmware(spec, decide=decide))
    lock.init()
    return lock


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_an_episode_with_no_landmark_ever_in_view(scalar):
    config = Config()
    lock = _lock(_external_spec(config, scalar), decide=lambda landmark, u: True)
    for _ in range(make_task(config).step_cap(config)):
        out = lock.step([], [], [])
        assert out.status == Status.OK
        if out.done:
            break
    assert out.done  # dead reckoning alone reaches the (estimated) goal
    assert lock.model.n_landmarks == 0


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_adversarial_geometry(scalar):
    """A landmark at range ~0, one dead astern at bearing +-pi, and a heading that wraps: the
    robot starts facing exactly pi. Observations are made from the filter's own estimate, so
    they are consistent with the motion."""
    config = Config().with_overrides(
        **{"world.start": [52.0, 15.0], "world.goal": [8.0, 15.0], "filter.capacity": 4}
    )
    spec = _external_spec(config, scalar)
    lock = _lock(spec, decide=lambda landmark, u: True)
    pi = float(spec.numerics.pi)
    landmarks = np.array([[52.0, 15.0], [55.0, 15.0], [52.0, 16.0], [40.0, 15.0]])
    headings = []
    for step in range(80):
        x, y, theta = (float(v) for v in lock.model.mean[:3])
        dx, dy = landmarks[:, 0] - x, landmarks[:, 1] - y
        ranges = np.hypot(dx, dy) + (1e-6 if step == 0 else 0.0)
        bearings = np.arctan2(dy, dx) - theta
        bearings = np.clip(bearings - 2 * np.pi * np.round(bearings / (2 * np.pi)), -pi, pi)
        if step == 0:
            bearings[1] = pi  # dead astern, exactly at the wrap
        visible = ranges <= 12.0
        out = lock.step(np.flatnonzero(visible), ranges[visible], bearings[visible])
        assert out.status == Status.OK
        headings.append(float(out.theta))
    assert lock.model.n_landmarks == 4
    assert min(headings) < -3.0 and max(headings) > 3.0  # the heading crossed +-pi


def test_a_bad_observation_is_refused_alone_and_the_rest_of_the_frame_is_used():
    """Each bad observation is reported in obs_status with its reason, in C and model alike,
    and the frame is processed as if it had not been there: the same state, byte for byte,
    as the frame without it."""
    spec = spec_from_request(Config(), None, "float")
    good = ([4, 9, 20], [3.0, 5.0, 7.0], [0.1, -0.4, 1.0])
    bad = {
        Status.ERR_OBSERVATION: [(12, np.nan, 0.0), (12, 1.0, np.inf), (12, 1e3, 0.0),
                                 (12, -1.0, 0.0), (12, 1.0, 3.2)],
        Status.ERR_ID: [(spec.n_ids, 1.0, 0.0), (-1, 1.0, 0.0)],
        Status.ERR_ORDER: [(9, 2.0, 0.0), (2, 2.0, 0.0)],  # a duplicate, one out of order
    }  # fmt: skip
    for status, cases in bad.items():
        for landmark, rng, bearing in cases:
            at = 2  # after 9: 2 is out of order there, 9 a duplicate
            frame = [list(v) for v in good]
            for values, extra in zip(frame, (landmark, rng, bearing), strict=True):
                values.insert(at, extra)
            clean = FirmwareModel(spec)
            expected = clean.step(*good)
            for engine in (FirmwareModel(spec), CFirmware(spec)):
                out = engine.step(*frame)
                assert out.status == Status.OK
                assert out.obs_status == [0, 0, int(status), 0], (engine, landmark, rng)
                assert out.n_refused == 1
                assert out.decision_ids == expected.decision_ids
                assert engine.snapshot() == clean.snapshot()
    for engine in (FirmwareModel(spec), CFirmware(spec)):  # only the count fails a call
        before = engine.snapshot()
        too_many = list(range(spec.n_ids + 1))
        assert engine.step(too_many, [1.0] * len(too_many), [0.0] * len(too_many)).status == (
            Status.ERR_COUNT
        )
        assert engine.snapshot() == before


def test_evaluate_engines_exact_and_c_give_identical_errors():
    from lmsel.evaluation.evaluate import evaluate_policy
    from lmsel.native.request import reference_policy_path

    config = Config().with_overrides(**{"filter.capacity": 5})
    policy = str(reference_policy_path())
    exact = evaluate_policy(config, "single-goal", policy, 3, 4, engine="exact")
    c = evaluate_policy(config, "single-goal", policy, 3, 4, engine="c")
    numpy_engine = evaluate_policy(config, "single-goal", policy, 3, 4)
    assert exact.errors.tobytes() == c.errors.tobytes()
    assert np.allclose(exact.errors, numpy_engine.errors, atol=0.05)


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_compiled_loop_draws_sensor_noise_in_chunks_without_changing_it(scalar):
    """The c engine extends the sensor noise as the episode goes; the values are those of one
    full draw (the exact engine's), so results and per-step state hashes are identical."""
    from lmsel.exact.episode import run_firmware_episode
    from lmsel.native.engine import FusedEngine
    from lmsel.native.golden import fnv1a64
    from lmsel.seeding import Purpose, episode_seed

    spec = spec_from_request(Config().with_overrides(**{"filter.capacity": 4}), None, scalar)
    engine = FusedEngine(spec)
    engine.first_rows = 7  # force many extensions
    model = FirmwareModel(spec)
    seed = episode_seed(3, Purpose.EVALUATION, 1)
    hashes = []

    def on_step(step, inputs, out):
        state = model.snapshot()
        hashes.append(fnv1a64(state["mean"] + state["cov"]))

    expected = run_firmware_episode(spec.config, spec.task, model, seed, on_step)
    got, got_hashes = engine.run(seed, hashes=True)
    assert got.steps == expected.steps > 7
    assert got.error == expected.error
    assert got_hashes.tolist() == hashes


def test_training_on_the_exact_and_c_engines_is_bit_identical(tmp_path):
    """k-NN training: on the exact engine the Python KnnQ decides (called back from the
    firmware's model), on the c engine the k-NN C decides inside the compiled loop. Enough
    episodes that the trees are rebuilt several times: the same Q arrays, the same errors."""
    from lmsel.learning.policy_file import load_policy
    from lmsel.learning.training import TrainingSpec, train
    from lmsel.native.engine import FirmwareRunner

    config = Config().with_overrides(
        **{
            "filter.capacity": 4,
            "learning.episodes": 40,
            "learning.calibration_episodes": 5,
            "learning.k": 8,
            "learning.k_min": 3,
        }
    )
    arrays, errors = {}, {}
    for engine in ("exact", "c"):
        spec = TrainingSpec(config, "single-goal", 2, 1, tmp_path / engine, FirmwareRunner(engine))
        (path,) = train(spec, jobs=1, quiet=True)
        q = load_policy(path.parent).q.to_arrays()
        arrays[engine] = {k: np.asarray(v).tobytes() for k, v in q.items()}
        errors[engine] = np.load(path.parent / "training_errors.npy").tobytes()
    assert arrays["exact"] == arrays["c"]
    assert errors["exact"] == errors["c"]
    assert len(arrays["c"]["returns"]) > 100


def test_a_k_nn_policy_evaluates_alike_with_c_and_python_decisions(tmp_path):
    """Greedy evaluation of a trained k-NN policy on the c engine (decisions in the k-NN C,
    from a copy of the policy's KnnQ) against the exact engine (the KnnQ itself)."""
    from lmsel.evaluation.evaluate import evaluate_policy
    from lmsel.learning.training import TrainingSpec, train

    config = Config().with_overrides(
        **{"filter.capacity": 4, "learning.episodes": 30, "learning.calibration_episodes": 5}
    )
    (path,) = train(TrainingSpec(config, "single-goal", 4, 1, tmp_path), jobs=1, quiet=True)
    exact = evaluate_policy(config, "single-goal", str(path.parent), 5, 6, engine="exact")
    c = evaluate_policy(config, "single-goal", str(path.parent), 5, 6, engine="c")
    assert exact.errors.tobytes() == c.errors.tobytes()


def test_a_k_nn_copied_into_c_refuses_to_go_stale():
    """A KnnQ that learns after the c engine copied it would be decided on with old points."""
    from lmsel.features import FeatureSpec
    from lmsel.learning.knn_policy import KnnPolicy
    from lmsel.learning.qfunction import KnnQ
    from lmsel.native.engine import FirmwareRunner
    from lmsel.seeding import Purpose, episode_seed
    from lmsel.tasks import make_task

    config = Config().with_overrides(**{"filter.capacity": 3})
    task = make_task(config, "single-goal")
    q = KnnQ(4, k=5, k_min=2, radius=0.1)
    policy = KnnPolicy("p", q, FeatureSpec.for_scenario(4, config, task), 30.0, record=True)
    episode = FirmwareRunner("c")(config, task, policy)
    episode(episode_seed(0, Purpose.TRAINING, 0))
    q.insert(np.array(policy.states), np.array(policy.actions), np.zeros(len(policy.actions)))
    with pytest.raises(RuntimeError, match="copied into C"):
        episode(episode_seed(0, Purpose.TRAINING, 1))


def test_information_gain_is_refused_by_the_firmware_engines(monkeypatch):
    from lmsel.errors import UserError
    from lmsel.evaluation.evaluate import evaluate
    from lmsel.selectors import calibration

    monkeypatch.setattr(calibration, "information_gain_threshold", lambda *a, **k: 0.5)
    for engine in ("exact", "c"):
        with pytest.raises(UserError, match="'information-gain' is not among them"):
            evaluate(Config(), "single-goal", "information-gain", 2, 0, engine=engine)


def _gated_config(**extra):
    return Config().with_overrides(**{"filter.gate_probability": 0.999, **extra})


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_the_innovation_gate_refuses_mislabelled_observations_alike_in_c_and_model(scalar):
    """A landmark reported 4 m from where it is (a data-association error) is refused and
    counted by both, in the middle of a joint batch; the consistent ones are still fused."""
    config = _gated_config(**{"filter.capacity": 4})
    lock = _lock(_external_spec(config, scalar), decide=lambda landmark, u: True)
    landmarks = np.array([[12.0, 15.0], [10.0, 18.0], [10.0, 12.0], [14.0, 16.0]])
    fused_steps = 0
    outliers = []
    for step in range(30):
        x, y, theta = (float(v) for v in lock.model.mean[:3])
        dx, dy = landmarks[:, 0] - x, landmarks[:, 1] - y
        ranges = np.hypot(dx, dy)
        bearings = np.arctan2(dy, dx) - theta
        bearings = bearings - 2 * np.pi * np.round(bearings / (2 * np.pi))
        if step >= 5 and step % 3 == 0 and lock.model.status[1] >= 0:
            ranges[1] += 4.0  # the mislabelled target
            outliers.append(ranges[1] <= config.sensor.max_range)
        visible = ranges <= config.sensor.max_range
        before = lock.model.n_gated
        out = lock.step(np.flatnonzero(visible), ranges[visible], bearings[visible])
        assert out.status == Status.OK
        fused_steps += lock.model.n_gated == before
    assert lock.model.n_gated > 0
    assert lock.model.n_gated == sum(outliers)
    assert lock.compiled.state.n_gated == lock.model.n_gated
    assert fused_steps > 0


def test_the_numpy_engine_gates_the_same_way():
    from lmsel.slam import UkfSlam

    config = _gated_config()
    slam = UkfSlam.from_config(config)
    slam.add_landmark(0, 5.0, 0.3)
    slam.add_landmark(1, 6.0, -0.4)
    cov = slam.cov.copy()
    slam.update([0, 1], [5.0 + 4.0, 6.0], [0.3, -0.4])  # landmark 0 is 4 m off: refused
    assert slam.n_gated == 1
    assert not np.array_equal(slam.cov, cov)  # landmark 1 was fused
    slam2 = UkfSlam.from_config(config)
    slam2.add_landmark(0, 5.0, 0.3)
    slam2.add_landmark(1, 6.0, -0.4)
    slam2.update([1], [6.0], [-0.4])
    assert np.allclose(slam.mean, slam2.mean, rtol=0, atol=1e-12)  # as if it was never seen
    assert np.allclose(slam.cov, slam2.cov, rtol=0, atol=1e-12)
    slam3 = UkfSlam.from_config(Config())  # gate off: the outlier is fused
    slam3.add_landmark(0, 5.0, 0.3)
    landmark = slam3.mean[3:5].copy()
    slam3.update([0], [9.0], [0.3])
    assert slam3.n_gated == 0 and np.linalg.norm(slam3.mean[3:5] - landmark) > 1.0


def test_every_documented_failure_of_the_c_api_leaves_the_state_as_it_was():
    """dt <= 0, non-finite controls, a full filter, unknown and repeated identities, and a
    covariance that is no longer positive definite: each returns its status and writes
    nothing (checked byte for byte on the whole state)."""
    spec = spec_from_request(Config().with_overrides(**{"filter.capacity": 2}), None, "float")
    c = CFirmware(spec)
    lib, state = c.lib, c.state
    assert lib.lmsel_add_landmark(state, 0, 3.0, 0.2) == Status.OK
    assert lib.lmsel_add_landmark(state, 1, 4.0, -0.2) == Status.OK

    def unchanged(call, status):
        before = c.snapshot()
        assert call() == status
        assert c.snapshot() == before

    unchanged(lambda: lib.lmsel_predict(state, 1.0, 0.0, 0.0), Status.ERR_DT)
    unchanged(lambda: lib.lmsel_predict(state, 1.0, 0.0, -0.5), Status.ERR_DT)
    unchanged(lambda: lib.lmsel_predict(state, float("nan"), 0.0, 0.5), Status.ERR_CONTROL)
    unchanged(lambda: lib.lmsel_predict(state, 0.0, float("inf"), 0.5), Status.ERR_CONTROL)
    unchanged(lambda: lib.lmsel_add_landmark(state, 2, 3.0, 0.0), Status.ERR_FULL)
    unchanged(lambda: lib.lmsel_add_landmark(state, spec.n_ids, 3.0, 0.0), Status.ERR_ID)
    ids = c.ffi.new("int32_t[1]", [5])
    ranges = c.ffi.new("lmsel_scalar[1]", [3.0])
    bearings = c.ffi.new("lmsel_scalar[1]", [0.0])
    unchanged(lambda: lib.lmsel_update(state, 1, ids, ranges, bearings), Status.ERR_NOT_INTEGRATED)
    unchanged(lambda: lib.lmsel_update(state, -1, ids, ranges, bearings), Status.ERR_COUNT)
    # a covariance that lost positive definiteness: every call that factorises it refuses
    state.cov[0] = -1.0
    unchanged(lambda: lib.lmsel_predict(state, 1.0, 0.0, 0.5), Status.ERR_DIVERGED)
    unchanged(lambda: lib.lmsel_add_landmark(state, 3, 3.0, 0.0), Status.ERR_FULL)
    ids[0] = 0
    unchanged(lambda: lib.lmsel_update(state, 1, ids, ranges, bearings), Status.ERR_DIVERGED)
    c.init()
    assert lib.lmsel_add_landmark(state, 0, 3.0, 0.2) == Status.OK
    state.cov[0] = -1.0
    unchanged(lambda: lib.lmsel_add_landmark(state, 1, 3.0, 0.0), Status.ERR_DIVERGED)
    assert lib.lmsel_add_landmark(state, 0, 3.0, 0.0) == Status.ERR_ALREADY_INTEGRATED


# finite arguments whose prediction overflows the scalar, per scalar: (v, w, dt)
OVERFLOWING = {
    "float": [(0.0, 2e4, 1.0), (1e10, 0.0, 0.5), (1.0, 0.0, 1e30), (3e38, 3e38, 1.0)],
    "double": [(0.0, 1e300, 1.0), (1e200, 0.0, 0.5), (1.0, 0.0, 1e300), (1e308, 1e308, 1.0)],
}
SUBNORMAL_DT = {"float": 1e-40, "double": 1e-310}


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_hostile_finite_arguments_are_refused_alike_and_change_nothing(scalar):
    """Found by a hunt through the C API: finite arguments that drove the filter to NaN with
    LMSEL_OK (a subnormal dt, a turn beyond the angle functions' reach, a speed or dt whose
    square overflows), a NaN goal that lost the frame's first sightings for good, init_at's
    bad pose after the reset, lmsel_features with a NaN range. The C and the model return
    the same status, and neither changes its state (the C byte for byte)."""
    spec = spec_from_request(Config(), None, scalar)
    model, c = FirmwareModel(spec), CFirmware(spec)
    ffi, lib = c.ffi, c.lib
    for engine in (model, c):
        assert engine.init_at(3.0, 4.0, 0.5) == Status.OK
        assert engine.add_landmark(0, 4.0, 0.2) == Status.OK
        assert engine.predict(0.4, 0.1, 0.05) == Status.OK

    def refused(call, status):
        before = (c.snapshot(), model.snapshot())
        assert call(c) == status and call(model) == status
        assert (c.snapshot(), model.snapshot()) == before

    refused(lambda e: e.predict(0.0, 0.0, SUBNORMAL_DT[scalar]), Status.ERR_DT)
    for v, w, dt in OVERFLOWING[scalar]:
        refused(lambda e, v=v, w=w, dt=dt: e.predict(v, w, dt), Status.ERR_OVERFLOW)
    refused(lambda e: e.init_at(1.0, 2.0, 4.0), Status.ERR_OBSERVATION)
    refused(lambda e: e.init_at(float("nan"), 2.0, 0.0), Status.ERR_OBSERVATION)
    for goal in [(float("nan"), 15.0), (52.0, float("inf"))]:
        refused(lambda e, g=goal: e.observe([3, 4], [2.0, 3.0], [0.1, 0.2], g, True).status,
                Status.ERR_GOAL)  # fmt: skip
    # the first sightings of the refused frame are still new: offered on a good goal
    for engine in (model, c):
        out = engine.observe([3, 4], [2.0, 3.0], [0.1, 0.2], (52.0, 15.0), True)
        assert out.status == Status.OK and sorted(out.decision_ids) == [3, 4]
    assert c.snapshot() == model.snapshot()
    features = ffi.new("lmsel_scalar[]", spec.feature_count)
    for rng, bearing in [(float("nan"), 0.1), (2.0, float("inf")), (-1.0, 0.0), (1e30, 0.0)]:
        before = c.snapshot()
        assert lib.lmsel_features(c.state, rng, bearing, features) == Status.ERR_OBSERVATION
        assert c.snapshot() == before


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_the_landmark_walk_is_bit_identical_in_c_and_model_and_adds_its_variance(scalar):
    """filter.landmark_noise: each prediction adds rate * dt to every landmark's x and y
    variance and to nothing else, in the C as in the model, byte for byte; closed-loop
    episodes and forgets stay bit-identical with it."""
    config = Config().with_overrides(**{"filter.landmark_noise": 1e-3})
    spec = spec_from_request(config, None, scalar)
    assert spec.has_landmark_noise
    assert not spec_from_request(Config(), None, scalar).has_landmark_noise
    model, c = FirmwareModel(spec), CFirmware(spec)
    for engine in (model, c):
        assert engine.add_landmark(0, 4.0, 0.2) == Status.OK
        assert engine.add_landmark(1, 5.0, -0.3) == Status.OK
    before = model.cov.copy()
    for engine in (model, c):
        assert engine.predict(0.0, 0.0, 0.5) == Status.OK  # standing still: only the walk
    assert c.snapshot() == model.snapshot()
    T = spec.numerics.dtype.type
    walk = T(spec.constants()["LANDMARK_VAR_RATE"]) * T(0.5)
    diagonal = [i * (i + 1) // 2 + i for i in range(3, 7)]
    assert (model.cov[diagonal] == before[diagonal] + walk).all() and walk > 0
    others = [i * (i + 1) // 2 + j for i in range(4, 7) for j in range(3, i)]  # off-diagonal
    assert (model.cov[others] == before[others]).all()
    report = verify(spec, episodes=2, seed=1, forget_episodes=1)
    assert report.accepted > 0


def test_forget_on_a_state_never_initialised_writes_nothing():
    """A zeroed state (a static lmsel_state before lmsel_init) names slot 0 for every
    identity; lmsel_forget took that as integrated and wrote before the state's start."""
    c = CFirmware(spec_from_request(Config(), None, "float"))
    ffi, lib = c.ffi, c.lib
    arena = ffi.new("char[]", 3 * ffi.sizeof("lmsel_state"))  # the state amid guard bytes
    state = ffi.cast("lmsel_state *", arena + ffi.sizeof("lmsel_state"))
    before = bytes(ffi.buffer(arena))
    for landmark in (7, 8, 0):
        assert lib.lmsel_forget(state, landmark) == Status.ERR_NOT_INTEGRATED
    assert bytes(ffi.buffer(arena)) == before


@pytest.mark.parametrize("scalar", ["float", "double"])
@pytest.mark.parametrize("gate", [0.0, 0.999])
def test_lmsel_update_and_the_step_pieces_are_bit_identical_in_c_and_model(scalar, gate):
    """lmsel_update (and lmsel_predict, lmsel_add_landmark) called directly, in lock step
    with FirmwareModel.update: joint batches of up to update_batch and a remainder, gated
    outliers, and each documented refusal (not integrated, order, identity, count, a bad
    observation), every state byte compared after every call."""
    config = Config().with_overrides(
        **{"filter.capacity": 6, "filter.gate_probability": gate, "world.n_landmarks": 12}
    )
    spec = _external_spec(config, scalar)
    lock = _lock(spec, decide=lambda landmark, u: True)
    rng = np.random.default_rng(5)
    # beside the 6 m the robot drives from (8, 15): in range, outliers included, and never
    # at range 0
    side = rng.choice([-1.0, 1.0], size=12)
    landmarks = np.column_stack(
        [rng.uniform(7.0, 15.0, 12), 15.0 + side * rng.uniform(1.5, 2.5, 12)]
    )

    def observe(ids):
        x, y, theta = (float(v) for v in lock.model.mean[:3])
        dx, dy = landmarks[ids, 0] - x, landmarks[ids, 1] - y
        ranges = np.hypot(dx, dy) + rng.normal(0.0, 0.05, len(ids))
        bearings = np.arctan2(dy, dx) - theta + rng.normal(0.0, 0.01, len(ids))
        return ranges, bearings - 2 * np.pi * np.round(bearings / (2 * np.pi))

    integrated = [0, 2, 3, 5, 7, 8]
    for landmark, r, b in zip(integrated, *observe(integrated), strict=True):
        assert lock.add_landmark(landmark, r, b) == Status.OK
    assert lock.add_landmark(9, *[v[0] for v in observe([9])]) == Status.ERR_FULL
    assert spec.update_batch < len(integrated)
    seen = []
    for call in range(40):
        assert lock.predict(0.3, 0.05 * np.sin(call), 0.5) == Status.OK
        ids = sorted(rng.choice(integrated, size=rng.integers(1, 7), replace=False).tolist())
        ranges, bearings = observe(ids)
        if call % 5 == 1:
            ranges[0] += 4.0  # an outlier: gated (or fused, gate off)
        seen.append(lock.update(ids, ranges, bearings))
        gated = lock.model.n_gated
    bad = {
        Status.ERR_NOT_INTEGRATED: ([2, 4], [3.0, 3.0], [0.1, 0.2]),
        Status.ERR_ORDER: ([3, 2], [3.0, 3.0], [0.1, 0.2]),
        Status.ERR_ID: ([2, 12], [3.0, 3.0], [0.1, 0.2]),
        Status.ERR_OBSERVATION: ([2], [np.nan], [0.1]),
        Status.ERR_COUNT: (list(range(13)), [3.0] * 13, [0.0] * 13),
    }
    for status, args in bad.items():
        before = lock.model.snapshot()
        assert lock.update(*args) == status
        assert lock.model.snapshot() == before
    assert lock.update([], [], []) == Status.OK
    assert seen.count(Status.OK) == len(seen)
    assert (gated > 0) == (gate > 0) and lock.compiled.state.n_gated == gated
