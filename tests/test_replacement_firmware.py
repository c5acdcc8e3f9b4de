"""The replacement decision in the firmware (issue 17): the exact model and the C, in step."""

import numpy as np
import pytest

from lmsel.config import Config
from lmsel.exact.firmware import FirmwareModel
from lmsel.exact.spec import ExportError, FirmwareReplacement, firmware_spec
from lmsel.features import REPLACEMENT_FEATURES, FeatureSpec, distance_behind
from lmsel.native.engine import FusedEngine
from lmsel.native.firmware import CFirmware
from lmsel.native.verify import verify
from lmsel.seeding import Purpose, episode_seed
from lmsel.tasks import make_task

CAPACITY = 4


def _networks(bias: float = -14.0):
    """An accept network that always accepts (M-first while a slot is free) and a replacement
    network that evicts when the candidate lies far enough behind (b_max, input 3), so that
    full filters replace on a rule the test can read; at ``bias`` -4 nearly always."""
    accept = np.zeros(19)
    accept[-1] = 5.0
    replace = np.zeros(19)
    replace[3] = 20.0  # hidden 0 reads b_max
    replace[12] = bias  # hidden 0's bias
    replace[15] = 10.0  # the output reads hidden 0
    replace[18] = -5.0
    return accept, replace


def _spec(task_name="single-goal", scalar="double", bias=-14.0):
    config = Config().with_overrides(**{"filter.capacity": CAPACITY})
    task = make_task(config, task_name)
    accept, replace = _networks(bias)
    features = FeatureSpec.for_scenario(4, config, task)
    replacing = FirmwareReplacement(
        "behind", FeatureSpec.for_scenario(REPLACEMENT_FEATURES, config, task), tuple(replace)
    )
    return firmware_spec(config, task, features, accept, scalar, "hand-built",
                         replacement=replacing)  # fmt: skip


@pytest.mark.parametrize("task_name", ["single-goal", "round-trip"])
@pytest.mark.parametrize("scalar", ["float", "double"])
def test_the_model_and_the_c_replace_alike_byte_for_byte(task_name, scalar):
    """Every step's state, outputs (evicted identities included) and the compiled episode
    loop's state hashes agree, with forget calls interleaved too."""
    spec = _spec(task_name, scalar)
    report = verify(spec, episodes=2, seed=3, forget_episodes=1)
    assert report.evicted > 0 and report.full_episodes == 2


def test_an_episode_may_decide_more_often_than_there_are_landmarks():
    """An evicted landmark comes up again, so the c engine's decision arrays grow
    (SIM_NEED_ROOM) and keep every decision, as the exact engine records them."""
    from lmsel.exact.episode import run_firmware_episode

    spec = _spec(bias=-4.0)
    seed = episode_seed(0, Purpose.EVALUATION, 0)
    fused = FusedEngine(spec).run(seed)
    exact = run_firmware_episode(spec.config, spec.task, FirmwareModel(spec), seed)
    assert len(fused.accepted) > 2 * spec.n_ids
    assert fused.decision_ids.tolist() == exact.decision_ids.tolist()
    assert fused.n_evicted == exact.n_evicted > spec.n_ids
    assert fused.n_integrated == exact.n_integrated == CAPACITY


def test_an_external_decide_is_accept_only():
    """Only the built-in selector replaces: with a decide function a full filter rejects, as in
    every other build, in the model and in the C."""
    from lmsel.exact.episode import run_firmware_episode

    spec = _spec()
    seed = episode_seed(0, Purpose.EVALUATION, 1)

    def always(landmark, features):
        return True

    for firmware in (FirmwareModel(spec, decide=always), CFirmware(spec, decide=always)):
        result = run_firmware_episode(spec.config, spec.task, firmware, seed)
        assert result.n_evicted == 0 and len(result.accepted) == CAPACITY


def test_the_candidate_is_the_landmark_farthest_behind_as_the_numpy_engine_names_it():
    model = FirmwareModel(_spec())
    rng = np.random.default_rng(np.random.SeedSequence(11))
    for _ in range(50):
        model.n_landmarks = CAPACITY
        model.mean[: 3 + 2 * CAPACITY] = rng.uniform(-20, 20, 3 + 2 * CAPACITY)
        x, y = model.mean[0], model.mean[1]
        goal = tuple(rng.uniform(-20, 20, 2))
        positions = model.mean[3 : 3 + 2 * CAPACITY].reshape(CAPACITY, 2)
        behind = distance_behind(float(x), float(y), goal, positions)
        slot, distance = model.farthest_behind(x, y, goal)
        assert slot == int(np.argmax(behind))
        assert distance == pytest.approx(behind.max(), rel=1e-12, abs=1e-12)
    model.mean[3:5] = model.mean[5:7]  # a tie: the first slot
    model.mean[:2] = 0.0
    assert model.farthest_behind(model.mean[0], model.mean[1], (0.0, 0.0)) == (0, 0.0)


def test_a_replacing_firmware_request_that_cannot_be_built_is_one_line():
    config = Config().with_overrides(**{"filter.capacity": CAPACITY})
    task = make_task(config)
    features = FeatureSpec.for_scenario(4, config, task)
    replace = FeatureSpec.for_scenario(REPLACEMENT_FEATURES, config, task)
    accept, theta = _networks()
    cases = [
        (None, FirmwareReplacement("behind", replace, tuple(theta)), "needs the accept"),
        (accept, FirmwareReplacement("ahead", replace, tuple(theta)), "proposer must be"),
        (accept, FirmwareReplacement("behind", replace, tuple(theta[:5])), "has 5 parameters"),
    ]
    for accept_theta, replacing, message in cases:
        with pytest.raises(ExportError, match=message) as caught:
            firmware_spec(config, task, features, accept_theta, replacement=replacing)
        assert "\n" not in str(caught.value)
    shifted = FeatureSpec(replace.names, replace.low, (*replace.high[:2], 99.0, replace.high[3]))
    with pytest.raises(ExportError, match="replacement decision normalises d_l"):
        firmware_spec(config, task, features, accept,
                      replacement=FirmwareReplacement("behind", shifted, tuple(theta)))  # fmt: skip


def test_the_fingerprint_of_an_accept_only_firmware_is_unchanged_by_replacement_support():
    """The replacement is recorded only when built in, so older firmwares keep their
    fingerprints (and golden copies); the replacement network's bits change it."""
    spec = _spec()
    accept_only = firmware_spec(spec.config, spec.task, spec.features, spec.theta, "double",
                                "hand-built")  # fmt: skip
    assert "replacement" not in accept_only.describe()
    other = FirmwareReplacement(
        "behind", spec.replacement.features, tuple(np.asarray(spec.replacement.theta) + 1.0)
    )
    changed = firmware_spec(spec.config, spec.task, spec.features, spec.theta, "double",
                            "hand-built", replacement=other)  # fmt: skip
    assert len({accept_only.fingerprint(), spec.fingerprint(), changed.fingerprint()}) == 3


def test_a_replacing_firmware_replays_real_data_byte_for_byte():
    """lmsel_observe with its own goal and the built-in selector replaces on replayed MRCLAM
    segments too (the real-data filter's gate and robust update compiled in), call by call
    equal to the exact engine."""
    from pathlib import Path

    from lmsel.config import load
    from lmsel.native.verify import verify_replay
    from lmsel.tasks.replay import cut_run
    from lmsel.world.mrclam import load_run

    root = Path(__file__).parent.parent
    config = load(root / "configs" / "mrclam-firmware-check.toml").with_overrides(
        **{"filter.capacity": 3}
    )
    task = make_task(config, "round-trip")
    accept, replace = _networks(bias=-4.0)
    features = FeatureSpec.for_scenario(4, config, task)
    replacing = FirmwareReplacement(
        "behind", FeatureSpec.for_scenario(REPLACEMENT_FEATURES, config, task), tuple(replace)
    )
    data = root / "tests" / "data" / "mrclam-excerpt"
    for scalar in ("float", "double"):
        spec = firmware_spec(config, task, features, accept, scalar, "hand-built",
                             replacement=replacing)  # fmt: skip
        cut = cut_run(load_run(data), spec.config, 10.0, 1.0 / 3.0, data)
        report = verify_replay(spec, cut)
        assert report.episodes >= 1 and report.evicted > 0


def test_verify_says_when_no_episode_took_the_replacement_path(tmp_path, capsys):
    """A bit-identical verdict covers the paths the episodes took; a replacing build whose
    episodes never replaced did not compare its replacement path, and verify says so."""
    import json
    from importlib import resources

    from lmsel.cli import main

    shipped = resources.files("lmsel.data") / "replacing_policy.json"
    record = json.loads(shipped.read_text())
    record["replacement"]["parameters"]["b2"] = (-1024.0).hex()  # never evicts
    never = tmp_path / "never.json"
    never.write_text(json.dumps(record))
    for path, noted in ((never, True), (shipped, False)):
        argv = ["verify", "--policy", str(path), "--capacity", "5", "--episodes", "2"]
        assert main([*argv, "--forget-episodes", "1"]) == 0
        out = capsys.readouterr().out
        assert ("0 of them replacing" in out) == noted
        assert ("replacement path was not compared" in out) == noted
