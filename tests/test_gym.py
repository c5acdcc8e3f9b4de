"""lmsel.gym: the Gymnasium environment against the engines' own episodes, bit for bit."""

import math
import subprocess
import sys

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("greenlet")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from lmsel.config import Config  # noqa: E402
from lmsel.errors import ConfigError, InputError  # noqa: E402
from lmsel.evaluation.evaluate import evaluate_selector  # noqa: E402
from lmsel.features import FeatureSpec  # noqa: E402
from lmsel.gym import ENV_ID, LandmarkSelectionEnv, make_vector_env  # noqa: E402
from lmsel.native.engine import FirmwareRunner  # noqa: E402
from lmsel.seeding import Purpose, episode_seed  # noqa: E402
from lmsel.selectors.heuristics import MFirstSelector  # noqa: E402
from lmsel.tasks import make_task, run_episode  # noqa: E402

pytestmark = pytest.mark.xdist_group("gym")  # one c-engine build per worker


def rule(features: np.ndarray, uniforms: np.ndarray) -> bool:
    """A policy of the observation that both accepts and rejects: far from the goal and a
    coin, or a landmark that is far from every integrated one."""
    return bool((features[0] > 0.5 and uniforms[0] < 0.4) or features[-1] > 0.8)


class RulePolicy:
    """``rule`` as an lmsel selector: numpy (``decide``) and firmware (``decide_state``)."""

    name = "rule"

    def __init__(self, features: FeatureSpec, decide=rule):
        self.features = features
        self.rule = decide
        self.seen: list[np.ndarray] = []

    def reset(self, info) -> None:
        pass

    def decide(self, context) -> bool:
        return self.decide_state(self.features(context), context.uniforms)

    def decide_state(self, state, uniforms) -> bool:
        self.seen.append(np.array(state, dtype=float))
        return self.rule(np.asarray(state, dtype=float), uniforms)


def play(env, seed=None, agent=rule):
    """One episode with ``agent(obs, uniforms)``: its observations and the final info."""
    obs, info = env.reset(seed=seed)
    seen = []
    while True:
        seen.append(obs.copy())
        action = int(agent(obs, info["uniforms"])) if info["decision"] >= 0 else 0
        obs, reward, terminated, truncated, info = env.step(action)
        assert not truncated
        if terminated:
            assert reward == -info["error"]
            return seen, info
        assert reward == 0.0


def assert_same_episode(info, result):
    assert info["error"] == result.error  # bit for bit
    assert info["success"] == result.success and info["steps"] == result.steps
    np.testing.assert_array_equal(info["decision_steps"], result.decision_steps)
    np.testing.assert_array_equal(info["accepted"], result.accepted)
    np.testing.assert_array_equal(info["returns"], result.returns)
    assert info["n_integrated"] == result.n_integrated


@pytest.mark.parametrize("engine", ["numpy", "c"])
def test_the_environment_checker_passes(engine):
    check_env(gym.make(ENV_ID, engine=engine).unwrapped)
    made = gym.make(ENV_ID, engine=engine, capacity=5)
    obs, info = made.reset(seed=0)
    assert obs in made.observation_space and info["feature_names"] == ("d_est", "m", "phi", "d_l")
    assert made.unwrapped.config.filter.capacity == 5


@pytest.mark.parametrize(
    ("engine", "task"), [("numpy", "single-goal"), ("exact", "single-goal"), ("c", "round-trip")]
)
def test_a_seed_is_the_episode_lmsel_evaluate_runs(engine, task):
    """Episode i of root seed 7 with a policy taking the same decisions from the observation:
    the same errors as evaluate, and the same episode (decisions, returns) as the engine's."""
    config = Config().with_overrides(**{"task.name": task})
    features = FeatureSpec.for_scenario(4, config, make_task(config))
    evaluation = evaluate_selector(
        config, task, "rule", RulePolicy(features), 3, seed=7, engine=engine
    )
    env = LandmarkSelectionEnv(task=task, engine=engine, seed=7)
    runner = FirmwareRunner(engine, "float") if engine != "numpy" else None
    decided = 0
    for i in range(3):
        policy = RulePolicy(features)
        if runner is None:
            result = run_episode(config, env.task, policy, episode_seed(7, Purpose.EVALUATION, i))
        else:
            result = runner(config, env.task, policy)(episode_seed(7, Purpose.EVALUATION, i))
        seen, info = play(env, seed=i)
        assert info["episode_index"] == i and info["error"] == evaluation.errors[i]
        assert_same_episode(info, result)
        np.testing.assert_array_equal(np.array(seen), np.array(policy.seen))
        decided += int(result.accepted.sum()) * int((~result.accepted).sum())
    assert decided > 0  # the rule accepted and rejected


@pytest.mark.parametrize("task", ["single-goal", "round-trip"])
def test_always_accepting_is_m_first_bit_for_bit(task):
    config = Config().with_overrides(**{"task.name": task, "filter.capacity": 5})
    env = LandmarkSelectionEnv(config)
    for i in (0, 1):
        _, info = play(env, seed=i, agent=lambda obs, uniforms: True)
        seed = episode_seed(0, Purpose.EVALUATION, i)
        assert_same_episode(info, run_episode(config, env.task, MFirstSelector(), seed))


def test_always_accepting_on_the_c_engine_is_the_firmwares_m_first():
    config = Config()
    env = LandmarkSelectionEnv(engine="c", scalar="double")
    features = FeatureSpec.for_scenario(4, config, env.task)
    episode = FirmwareRunner("c", "double")(
        config, env.task, RulePolicy(features, decide=lambda state, uniforms: True)
    )
    for i in (0, 1):
        _, info = play(env, seed=i, agent=lambda obs, uniforms: True)
        result = episode(episode_seed(0, Purpose.EVALUATION, i))
        assert_same_episode(info, result)
        assert result.n_integrated == config.filter.capacity


def test_training_episodes_and_unseeded_resets():
    """purpose/run address lmsel train's episodes; a reset without a seed plays the next."""
    env = LandmarkSelectionEnv(purpose="training", run=2, seed=3)
    first, _ = env.reset(seed=5)
    _, info = env.reset()
    assert info["episode_index"] == 6
    config = Config()
    features = FeatureSpec.for_scenario(4, config, env.task)
    policy = RulePolicy(features)
    run_episode(config, env.task, policy, episode_seed(3, Purpose.TRAINING, 5, run=2))
    np.testing.assert_array_equal(first, policy.seen[0])


def test_a_reset_in_the_middle_of_an_episode_starts_a_clean_one():
    for engine in ("numpy", "c"):
        env = LandmarkSelectionEnv(engine=engine)
        _, whole = play(env, seed=4)
        env.reset(seed=9)
        env.step(1)  # abandoned after one decision
        _, again = play(env, seed=4)
        assert again["error"] == whole["error"]
        np.testing.assert_array_equal(again["accepted"], whole["accepted"])
        env.close()


def test_an_episode_without_decisions_ends_at_its_first_step():
    env = LandmarkSelectionEnv(landmarks=0, capacity=1)
    obs, info = env.reset(seed=0)
    assert info["decision"] == -1 and not obs.any()
    obs, reward, terminated, _, info = env.step(1)
    assert terminated and reward == -info["error"] and len(info["accepted"]) == 0
    assert math.isfinite(reward)


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"capacity": 0}, "filter.capacity"),
        ({"landmarks": -1}, "world.n_landmarks"),
        ({"features": 3}, "learning.features"),
        ({"task": "loop"}, "task.name"),
        ({"engine": "gpu"}, "engine"),
        ({"scalar": "half"}, "scalar"),
        ({"seed": -1}, "seed"),
        ({"purpose": "test"}, "purpose"),
        ({"run": 1.5}, "run"),
        ({"index_stride": 0}, "index_stride"),
        ({"config": "/nonexistent/lmsel.toml"}, "/nonexistent/lmsel.toml"),
        ({"config": 3}, "config"),
    ],
)
def test_bad_config_values_are_one_line_errors(options, named):
    with pytest.raises(ConfigError) as error:
        LandmarkSelectionEnv(**options)
    message = str(error.value)
    assert "\n" not in message and message.startswith(named)


def test_numpy_integers_are_sizes_too():
    env = LandmarkSelectionEnv(landmarks=np.int32(20), capacity=np.int64(3), features=np.int8(2))
    assert (env.config.world.n_landmarks, env.config.filter.capacity) == (20, 3)
    assert env.config.learning.features == 2 and type(env.config.filter.capacity) is int
    with pytest.raises(ConfigError, match=r"filter\.capacity"):
        LandmarkSelectionEnv(capacity=np.bool_(True))


def test_bad_actions_steps_and_seeds_are_one_line_errors():
    env = LandmarkSelectionEnv()
    with pytest.raises(InputError, match="call reset"):
        env.step(1)
    env.reset(seed=0)
    for action in (2, -1, 0.5, "1", None):
        with pytest.raises(InputError, match=r"^action: must be 0 \(reject\) or 1 \(accept\)"):
            env.step(action)
    env.step(np.int64(1))  # numpy integers are actions too
    with pytest.raises(ConfigError, match=r"^seed: must be an integer >= 0, got -3$"):
        env.reset(seed=-3)
    for big in (2**63, 10**100):  # beyond what `lmsel evaluate --seed` replays
        with pytest.raises(ConfigError, match=r"^seed: must be <= 9223372036854775807"):
            LandmarkSelectionEnv(seed=big)


@pytest.mark.parametrize("make", ["sync", "async", "make_vec", "make_vec sync, strided"])
def test_a_vector_environment_plays_consecutive_episodes(make):
    """Two sub-environments reset with seed 10 play 10, 12, ... and 11, 13, ...: each
    episode the one a single environment plays with that seed. gym.make_vec's default is
    the same vector (its sync mode without index_stride played each episode twice)."""
    vector = {
        "sync": lambda: make_vector_env(2, asynchronous=False, capacity=3),
        "async": lambda: make_vector_env(2, asynchronous=True, capacity=3),
        "make_vec": lambda: gym.make_vec(ENV_ID, num_envs=2, capacity=3),
        "make_vec sync, strided": lambda: gym.make_vec(
            ENV_ID, num_envs=2, vectorization_mode="sync", capacity=3, index_stride=2
        ),
    }[make]()
    single = LandmarkSelectionEnv(capacity=3)
    expected = {i: play(single, seed=i, agent=lambda o, u: True)[1]["error"] for i in range(10, 14)}
    vector.reset(seed=10)
    finished: dict[int, float] = {}
    for _ in range(200):
        _, reward, terminated, _, infos = vector.step(np.ones(2, dtype=np.int64))
        for k in np.flatnonzero(terminated):
            assert int(infos["episode_index"][k]) not in finished  # no episode played twice
            finished[int(infos["episode_index"][k])] = float(infos["error"][k])
            assert reward[k] == -infos["error"][k]
        if len(finished) >= 4:
            break
    vector.close()
    assert {i: finished[i] for i in expected} == expected
    made = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync")
    observations, _ = made.reset(seed=0)
    assert observations.shape == (2, 4)
    made.close()


def test_the_core_package_needs_no_gymnasium():
    """lmsel and its CLI import and run with gymnasium unavailable; lmsel.gym says what to
    install, in one line."""
    code = (
        "import sys; sys.modules['gymnasium'] = None\n"
        "import lmsel.cli, lmsel.evaluation.evaluate, lmsel.learning.training\n"
        "try:\n    import lmsel.gym\nexcept ModuleNotFoundError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "lmsel.gym needs gymnasium: pip install 'lmsel[gym]'"


def test_an_episode_that_raised_is_over_until_the_next_reset():
    from lmsel.gym.episodes import PausedEpisode

    def diverges(seed):
        raise FloatingPointError("the filter diverged")

    paused = PausedEpisode(diverges, None)
    with pytest.raises(FloatingPointError):
        paused.start()
    with pytest.raises(InputError, match=r"^step: the episode ended with an error; call reset"):
        paused.answer(True)
    paused.abandon()  # nothing left to run


def test_render_mode_none_is_accepted_and_another_is_one_line():
    """gym.make(ENV_ID, render_mode=None), as Gymnasium's tools pass it, was a raw TypeError
    (an unexpected keyword); a mode this environment cannot render is one ConfigError line."""
    env = gym.make(ENV_ID, render_mode=None, capacity=3)
    env.reset(seed=0)
    env.close()
    with pytest.raises(ConfigError, match=r"^render_mode: this environment renders nothing"):
        LandmarkSelectionEnv(render_mode="rgb_array")
