"""The online Monte-Carlo planner (issue 15): its rollouts continue an episode faithfully, it
never reads the episode's future, it is deterministic and picklable, and its bad parameters
are one-line errors."""

import dataclasses
import pickle
import re

import numpy as np
import pytest

from lmsel.config import Config
from lmsel.errors import UserError
from lmsel.evaluation.evaluate import evaluate_selector
from lmsel.evaluation.policies import resolve
from lmsel.native.engine import RolloutStart
from lmsel.native.planner import Future, MonteCarloPlanner
from lmsel.seeding import Purpose, episode_seed
from lmsel.selectors.heuristics import MFirstSelector
from lmsel.tasks import episode as episode_module
from lmsel.tasks import make_task, run_episode
from lmsel.world import EpisodeWorld

CONFIG = Config().with_overrides(**{"world.n_landmarks": 30, "filter.capacity": 4})


class Recording(MFirstSelector):
    """M-first that keeps every decision's context, its filter copied."""

    def reset(self, info):
        self.contexts = []

    def decide(self, context):
        self.contexts.append(dataclasses.replace(context, estimator=context.estimator.copy()))
        return True


@pytest.mark.parametrize("task_name", ["single-goal", "round-trip"])
def test_a_rollout_in_the_true_world_continues_the_episode(task_name):
    """Loaded with the episode's own filter and given the episode's own world, a rollout with
    M-first as the base is the rest of the M-first episode (numpy against C: to 1e-8)."""
    task = make_task(CONFIG, task_name)
    seed = episode_seed(3, Purpose.EVALUATION, 0)
    selector = Recording()
    result = run_episode(CONFIG, task, selector, seed, record=True)
    # the decision that fills the filter: the step's later first sightings are marked only,
    # in the episode as in the rollout (which counts them unseen, then finds the filter full)
    assert result.n_integrated == CONFIG.filter.capacity
    index = result.accepted.size - 1
    context = selector.contexts[index]
    t = context.step
    planner = MonteCarloPlanner(CONFIG, task, MFirstSelector())
    planner._asked = {int(i) for i in result.decision_ids[: index + 1]}
    state = planner._with_landmark(planner._belief_state(context), context)
    world = EpisodeWorld(CONFIG, seed, task.step_cap(CONFIG))
    future = Future(task.step_cap(CONFIG), CONFIG.world.n_landmarks)
    future.landmarks[:] = world.landmarks
    future.motion_noise[:] = world.motion_noise
    future.sensor_noise[:] = world.sensor_noise
    future.decision_uniforms[:] = world.decision_uniforms
    pose = tuple(float(v) for v in result.trace.true_pose[t])
    true_xy, est_xy, done = planner._base_episodes().rollout(RolloutStart(state, pose, t, future))
    assert done == result.success
    assert true_xy.shape[0] == result.steps - t
    np.testing.assert_allclose(true_xy, result.trace.true_pose[t:, :2], rtol=0, atol=1e-8)
    np.testing.assert_allclose(est_xy, result.trace.est_pose[t:, :2], rtol=0, atol=1e-8)


def _decisions(world_class, task, seed, samples=3):
    planner = MonteCarloPlanner(CONFIG, task, MFirstSelector(), samples=samples)
    original = episode_module.EpisodeWorld
    episode_module.EpisodeWorld = world_class
    try:
        result = run_episode(CONFIG, task, planner, seed)
    finally:
        episode_module.EpisodeWorld = original
    return result


def test_the_planner_never_reads_the_episode_future():
    """A world whose noise differs from step t* on: every decision up to t* is the same."""
    task = make_task(CONFIG, "single-goal")
    seed = episode_seed(5, Purpose.EVALUATION, 1)
    first = _decisions(EpisodeWorld, task, seed)
    assert first.accepted.size >= 3
    change = int(first.decision_steps[first.accepted.size // 2])

    class OtherFuture(EpisodeWorld):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            other = np.random.default_rng(99)
            self.motion_noise[change + 1 :] = other.standard_normal(
                self.motion_noise[change + 1 :].shape
            )
            self.sensor_noise[change + 1 :] = other.standard_normal(
                self.sensor_noise[change + 1 :].shape
            )

    second = _decisions(OtherFuture, task, seed)
    upto = first.decision_steps <= change
    assert upto.sum() >= 2
    n = int(upto.sum())
    np.testing.assert_array_equal(second.decision_ids[:n], first.decision_ids[:n])
    np.testing.assert_array_equal(second.accepted[:n], first.accepted[:n])
    assert (second.error != first.error) or not np.array_equal(
        second.decision_ids, first.decision_ids
    ), "the changed future changed nothing: the test proves nothing"


def test_the_planner_is_deterministic_and_pickles():
    """Same seed, same decisions: twice in one process, after pickling (no compiled engine
    travels), and split over two workers."""
    task = make_task(CONFIG, "single-goal")
    planner = MonteCarloPlanner(CONFIG, task, MFirstSelector(), samples=2)
    seed = episode_seed(0, Purpose.EVALUATION, 2)
    a = run_episode(CONFIG, task, planner, seed)
    b = run_episode(CONFIG, task, pickle.loads(pickle.dumps(planner)), seed)
    np.testing.assert_array_equal(a.accepted, b.accepted)
    assert a.error == b.error
    one = evaluate_selector(CONFIG, "single-goal", "planner", planner, 4, seed=0, jobs=1)
    two = evaluate_selector(CONFIG, "single-goal", "planner", planner, 4, seed=0, jobs=2)
    np.testing.assert_array_equal(one.errors, two.errors)


def test_the_planner_beats_its_base():
    """Over M-first, the planner's first evaluation episodes (N = 30, M = 4) are better on
    average than M-first's: planning is worth its cost, or this fails."""
    planner = resolve("planner:samples=4:margin=0", CONFIG, "single-goal", 0).members[0][1]
    planned = evaluate_selector(CONFIG, "single-goal", "planner", planner, 4, seed=0)
    base = evaluate_selector(CONFIG, "single-goal", "m-first", MFirstSelector(), 4, seed=0)
    assert planned.errors.mean() < base.errors.mean()


@pytest.mark.parametrize(
    "spec, message",
    [
        ("planner:samples=0", "samples must be an integer in [1, 4096], got '0'"),
        ("planner:samples=x", "samples must be an integer in [1, 4096], got 'x'"),
        ("planner:seed=-1", "seed must be an integer in [0, 1e+09], got '-1'"),
        ("planner:margin=-1", "margin must be a number in [0, 100], got '-1'"),
        ("planner:margin=nan", "margin must be a number in [0, 100], got 'nan'"),
        ("planner:depth=3", "key one of samples, seed, margin, got 'depth=3'"),
        ("planner:samples=2:samples=3", "samples given twice"),
        ("planner:base=spread", "whose base is a compressed or a k-NN policy"),
        ("planner:base=all", "a base that accepts or rejects"),
        ("planner:base=", "base= names no policy"),
        ("planner:base=oracle", "not the oracle"),
        ("planner:base=planner", "not the planner"),
    ],
)
def test_bad_planner_parameters_are_one_line_errors(spec, message):
    with pytest.raises(UserError, match=re.escape(message)) as error:
        resolve(spec, CONFIG, "single-goal", 0)
    assert "\n" not in str(error.value)


def test_the_planner_runs_from_the_command_line(tmp_path, capsys):
    from lmsel.cli import main

    out = tmp_path / "planner.json"
    config = tmp_path / "two-calibration-episodes.toml"
    config.write_text("[learning]\ncalibration_episodes = 2\n")
    code = main([
        "evaluate", "--task", "single-goal", "--landmarks", "30", "--capacity", "4",
        "--episodes", "2", "--policy", "m-first,planner:samples=2:seed=1", "--out", str(out),
        "--config", str(config),
    ])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "planner[samples=2,seed=1]" in printed
    assert "tuning planner[samples=2,seed=1]: margin=" in printed  # on 2 calibration episodes
    assert out.exists()
