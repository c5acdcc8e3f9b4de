"""Removing a landmark slot (issue 17, item 1): the marginal in the numpy engine, the exact
model and the C alike, bit for bit between the last two.

Removal deletes the slot's rows and columns (the marginal of a Gaussian in covariance form);
the later slots move down one, the freed capacity takes the next landmark, and the identity
is unseen again: its next observation is a new first sighting.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, unscented_transform
from scipy import stats
from test_ukf_filterpy import ATOL, RTOL, busy_filter, circular_mean_fn, residual_fn

from lmsel.angles import wrap
from lmsel.config import Config
from lmsel.engines import LANDMARK_UNSEEN
from lmsel.errors import InputError
from lmsel.exact.firmware import FirmwareModel
from lmsel.exact.status import Status
from lmsel.native.firmware import CFirmware
from lmsel.native.request import spec_from_request
from lmsel.native.verify import LockStep, verify
from lmsel.slam import UkfSlam, models


def kept_rows(f: UkfSlam, slot: int) -> list[int]:
    return [i for i in range(f.dim) if i not in (3 + 2 * slot, 4 + 2 * slot)]


@pytest.mark.parametrize("slot", [0, 2, 4])
def test_removal_is_the_marginal_of_the_full_gaussian(slot):
    """Against filterpy's full-state unscented transform of the Gaussian through the map that
    drops the slot (exact for a linear map), to 1e-12; and the tail is zero again."""
    f = busy_filter(5, seed=slot)
    n = f.dim
    x, p = f.mean[:n].copy(), f.cov[:n, :n].copy()
    keep = kept_rows(f, slot)
    points = MerweScaledSigmaPoints(n, alpha=1.0, beta=f.beta, kappa=f.spread - n)
    sigmas = points.sigma_points(x, p)
    mean, cov = unscented_transform(
        sigmas[:, keep], points.Wm, points.Wc,
        mean_fn=circular_mean_fn([2]), residual_fn=residual_fn([2]),
    )  # fmt: skip
    ids_after = [i for i in f.slot_ids if i != f.slot_ids[slot]]
    assert f.remove_landmark(f.slot_ids[slot]) == slot
    np.testing.assert_allclose(f.mean[: n - 2], mean, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(f.cov[: n - 2, : n - 2], cov, rtol=RTOL, atol=ATOL)
    assert f.slot_ids == ids_after and f.n_landmarks == 4
    assert f.slot_of == {landmark: s for s, landmark in enumerate(ids_after)}
    assert not f.mean[n - 2 :].any() and not f.cov[n - 2 :].any() and not f.cov[:, n - 2 :].any()


def test_removal_matches_the_information_form_marginal():
    """The same marginal the long way: the Schur complement of the information matrix."""
    f = busy_filter(4, seed=9)
    n = f.dim
    info = np.linalg.inv(f.cov[:n, :n])
    keep, drop = kept_rows(f, 1), [5, 6]
    schur = info[np.ix_(keep, keep)] - info[np.ix_(keep, drop)] @ np.linalg.solve(
        info[np.ix_(drop, drop)], info[np.ix_(drop, keep)]
    )
    f.remove_landmark(f.slot_ids[1])
    np.testing.assert_allclose(np.linalg.inv(schur), f.cov[: n - 2, : n - 2], rtol=1e-8, atol=1e-12)


def test_the_filter_after_a_removal_is_the_filter_of_the_marginal():
    """Later predicts and updates on the reduced filter equal those of a filter started from
    the marginal directly (the slot tables are consistent after the shift)."""
    f = busy_filter(4, seed=3)
    gone = f.slot_ids[1]
    keep = kept_rows(f, 1)
    g = UkfSlam.from_config(Config().with_overrides(**{"filter.update_batch": 2}), capacity=6)
    g.mean[: len(keep)] = f.mean[keep]
    g.cov[: len(keep), : len(keep)] = f.cov[np.ix_(keep, keep)]
    g.slot_ids = [i for i in f.slot_ids if i != gone]
    g.slot_of = {landmark: s for s, landmark in enumerate(g.slot_ids)}
    g.n_landmarks = 3
    f.remove_landmark(gone)
    for filt in (f, g):
        filt.predict(0.7, 0.1, 0.5)
        seen = np.array(sorted(g.slot_ids))
        filt.update(seen, np.array([4.0, 5.0, 6.0]), np.array([0.3, 1.0, -2.0]))
        filt.add_landmark(gone, 5.0, 1.0)
    assert f.slot_ids == g.slot_ids == [0, 2, 3, 1]
    np.testing.assert_array_equal(f.mean, g.mean)
    np.testing.assert_array_equal(f.cov, g.cov)


def test_adding_then_removing_restores_every_byte():
    f = busy_filter(3, seed=1)
    mean, cov = f.mean.copy(), f.cov.copy()
    f.add_landmark(17, 4.0, 0.5)
    f.remove_landmark(17)
    assert f.mean.tobytes() == mean.tobytes() and f.cov.tobytes() == cov.tobytes()
    assert f.slot_ids == [0, 1, 2] and 17 not in f.slot_of


def test_a_full_filter_reuses_the_freed_slot():
    f = busy_filter(5, seed=2)  # capacity 7
    f.add_landmark(10, 3.0, 0.1)
    f.add_landmark(11, 3.0, 0.2)
    assert f.is_full
    f.remove_landmark(2)
    assert not f.is_full and f.add_landmark(12, 4.0, -0.4) == 6 and f.is_full
    assert f.slot_ids == [0, 1, 3, 4, 10, 11, 12]


def test_an_unknown_landmark_is_an_error_and_changes_nothing():
    f = busy_filter(3, seed=4)
    mean, cov = f.mean.copy(), f.cov.copy()
    for landmark in (7, -1):
        with pytest.raises(InputError, match=f"landmark {landmark} is not integrated"):
            f.remove_landmark(landmark)
    assert f.mean.tobytes() == mean.tobytes() and f.cov.tobytes() == cov.tobytes()
    assert f.slot_ids == [0, 1, 2]


def _lock(scalar: str, capacity: int = 4) -> LockStep:
    spec = spec_from_request(Config().with_overrides(**{"filter.capacity": capacity}), None, scalar)
    lock = LockStep(FirmwareModel(spec), CFirmware(spec))
    lock.init()
    for i, (r, b) in enumerate([(3.0, 0.2), (4.0, -1.0), (5.0, 2.0), (6.0, 0.5)][:capacity]):
        assert lock.add_landmark(3 * i, r, b) == Status.OK
        assert lock.predict(0.5, 0.1, 0.5) == Status.OK
    assert lock.update([0, 3, 6], [3.1, 4.2, 5.0], [0.1, -1.1, 1.9]) == Status.OK
    return lock


@pytest.mark.parametrize("scalar", ["float", "double"])
@pytest.mark.parametrize("slot", [0, 1, 3])
def test_the_model_deletes_the_rows_and_columns_and_the_c_agrees_bit_for_bit(scalar, slot):
    """LockStep compares every byte of the C's state with the model's after each call."""
    lock = _lock(scalar)
    model = lock.model
    n = model.dim
    keep = [i for i in range(n) if i not in (3 + 2 * slot, 4 + 2 * slot)]
    before = model.full(list(range(n)), list(range(n)))
    mean, ids = model.mean[:n].copy(), [int(i) for i in model.slot_id]
    assert lock.forget(ids[slot]) == Status.OK
    assert model.full(list(range(n - 2)), list(range(n - 2))).tobytes() == (
        before[np.ix_(keep, keep)].tobytes()
    )
    assert model.mean[: n - 2].tobytes() == mean[keep].tobytes()
    assert not model.mean[n - 2 :].any() and not model.cov[(n - 2) * (n - 1) // 2 :].any()
    assert [int(i) for i in model.slot_id] == [i for i in ids if i != ids[slot]] + [-1]
    assert model.status[ids[slot]] == LANDMARK_UNSEEN
    assert lock.add_landmark(40, 4.0, 0.3) == Status.OK  # the freed slot takes the next one
    assert int(model.slot_id[3]) == 40 and model.status[40] == 3


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_forget_of_an_unknown_identity_returns_its_status_and_changes_nothing(scalar):
    lock = _lock(scalar)
    before = (lock.model.snapshot(), lock.compiled.snapshot())
    statuses = [lock.forget(landmark) for landmark in (1, -1, lock.model.spec.n_ids, 10**6)]
    assert statuses == [Status.ERR_NOT_INTEGRATED, Status.ERR_ID, Status.ERR_ID, Status.ERR_ID]
    assert (lock.model.snapshot(), lock.compiled.snapshot()) == before
    assert lock.forget(3) == Status.OK and lock.forget(3) == Status.ERR_NOT_INTEGRATED
    assert lock.compiled.lib.lmsel_forget(lock.compiled.ffi.NULL, 0) == Status.ERR_NULL


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_a_forgotten_landmark_seen_again_is_a_new_first_sighting(scalar):
    """Decided: forgetting frees the identity, so the selector is asked about it again."""
    lock = _lock(scalar)
    model, c = lock.model, lock.compiled
    assert lock.forget(3) == Status.OK
    goal = (20.0, 0.0)
    outputs = [e.observe([3], [4.0], [-1.0], goal, True) for e in (model, c)]
    assert outputs[0].decision_ids == outputs[1].decision_ids == [3]
    assert model.snapshot() == c.snapshot() and model.status[3] != LANDMARK_UNSEEN


@pytest.mark.parametrize("scalar", ["float", "double"])
def test_closed_loop_episodes_with_forget_are_bit_identical(scalar):
    """The verifier's forget episodes: exact and C compared after every step and forget."""
    spec = spec_from_request(Config(), None, scalar)
    report = verify(spec, 0, 3, forget_episodes=2)
    assert report.episodes == 0 and report.forget_episodes == 2 and report.forget_steps > 0
    assert 0 < report.forgotten < report.forgets  # some removed, some unknown identities


def test_golden_vectors_with_forget_replay_in_the_harness(tmp_path):
    """The standalone harness replays the forget records bit for bit, and fails when one is
    corrupted (its landmark changed)."""
    from lmsel.codegen.generate import write_c
    from replay_check import run_replay

    from lmsel.native.golden import FORGET, GoldenRecorder

    spec = spec_from_request(Config().with_overrides(**{"filter.capacity": 3}), None, "float")
    write_c(spec, tmp_path)
    recorder = GoldenRecorder("float")
    verify(spec, 0, 4, recorder=recorder, forget_episodes=1)
    forgets = [i for i, row in enumerate(recorder.steps) if row[15] == FORGET]
    assert forgets
    for corrupt in (False, True):
        if corrupt:
            row = list(recorder.steps[forgets[0]])
            row[16] = int(np.float32(-1.0).view(np.uint32))  # forget landmark -1: ERR_ID
            recorder.steps[forgets[0]] = tuple(row)
        recorder.write(tmp_path / "check" / "golden_vectors.c")
        result = run_replay(tmp_path, tmp_path / "replay")
        assert (result.returncode == 1) == corrupt, result.stdout
        if corrupt:
            assert "status expected 0 got 3" in result.stdout


STEPS = 25  # of a Monte-Carlo run; the removal is at step 10


def _nees_runs(runs: int, remove: bool, seed: int) -> np.ndarray:
    """Matched-model Monte Carlo: the truth moves and is sensed with exactly the noise the
    filter assumes; 4 landmarks integrated, then (when ``remove``) two of them forgotten at
    step 10; the pose NEES at the last step (STEPS) of each run."""
    config = Config()
    rng = np.random.default_rng(seed)
    nees = np.empty(runs)
    for run in range(runs):
        f = UkfSlam.from_config(config, capacity=4)
        noise = f.noise
        true = f.mean[:3] + rng.normal(size=3) * np.sqrt(np.diag(f.cov[:3, :3]))
        radius, angle = rng.uniform(3, 8, 4), rng.uniform(-math.pi, math.pi, 4)
        landmarks = true[:2] + radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
        for step in range(STEPS):
            ids = np.arange(4)
            d = landmarks - true[:2]
            ranges = np.hypot(d[:, 0], d[:, 1]) + noise.range_noise * rng.normal(size=4)
            bearings = np.arctan2(d[:, 1], d[:, 0]) - true[2]
            bearings = wrap(bearings + noise.bearing_noise * rng.normal(size=4))
            if step == 0:
                for j in ids:
                    f.add_landmark(int(j), ranges[j], bearings[j])
            else:
                seen = np.array([j for j in ids if j in f.slot_of])
                f.update(seen, ranges[seen], bearings[seen])
            if remove and step == 10:
                f.remove_landmark(1)
                f.remove_landmark(3)
            v, w = 0.8, 0.3 * math.sin(0.2 * step)
            std_v, std_w = noise.control_std(v, w)
            noisy = np.array([[*true, std_v * rng.normal(), std_w * rng.normal()]])
            true = models.motion(noisy, v, w, config.robot.dt)[0]
            f.predict(v, w, config.robot.dt)
        error = true - f.mean[:3]
        error[2] = (error[2] + math.pi) % (2 * math.pi) - math.pi
        nees[run] = error @ np.linalg.solve(f.cov[:3, :3], error)
    return nees


def test_removal_leaves_the_filter_consistent_in_matched_model_monte_carlo():
    """The pose NEES averaged over 100 runs lies in the two-sided 99% chi-square band of
    a consistent filter (3 dof), with and without removal, and the two do not differ
    significantly (Mann-Whitney, alpha 0.01). A removal that left the filter overconfident
    fails the band (measured: the kept covariance halved gives a mean NEES of about 5.1)."""
    runs = 100
    low, high = (stats.chi2.ppf(q, 3 * runs) / runs for q in (0.005, 0.995))
    kept = _nees_runs(runs, remove=False, seed=1)
    removed = _nees_runs(runs, remove=True, seed=1)
    for nees in (kept, removed):
        assert low <= nees.mean() <= high, (nees.mean(), low, high)
    assert stats.mannwhitneyu(kept, removed).pvalue > 0.01
