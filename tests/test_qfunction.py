import numpy as np
import pytest

from lmsel.learning.qfunction import ACCEPT, BUFFER_TREE_MIN, REJECT, KnnQ


def brute_force(q: KnnQ, action: int, state: np.ndarray) -> float:
    points, returns = q.points(action), q.returns(action)
    if not len(points):
        return q.r_prior
    distances = np.sqrt(((points - state) ** 2).sum(axis=1))
    inside = np.sort(distances[distances <= q.radius])
    if inside.size > q.k:  # the k nearest, and every point tied with the k-th
        chosen = distances <= inside[q.k - 1]
    else:
        chosen = distances <= q.radius
    return float(returns[chosen].mean()) if chosen.sum() >= q.k_min else q.r_prior


def check_against_brute_force(q: KnnQ, rng, queries: int = 40) -> None:
    states = rng.random((queries, q.dim))
    batched = q.query(states)
    for i, state in enumerate(states):
        for action in (REJECT, ACCEPT):
            expected = brute_force(q, action, state)
            assert batched[i, action] == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert q.query_one(state) == pytest.approx(tuple(batched[i]), rel=1e-12)


@pytest.mark.parametrize("sizes", [[300], [5000, 400], [6000, 500, 60]])
def test_queries_equal_brute_force_with_and_without_a_buffer(sizes):
    rng = np.random.default_rng(sum(sizes))
    q = KnnQ(4, k=50, k_min=10, radius=0.15, r_prior=-9.0)
    for size in sizes:
        q.insert(rng.random((size, 4)), rng.random(size) < 0.5, rng.normal(size=size))
    assert (q.total > q.static_count) == (len(sizes) > 1)  # a buffer is pending
    check_against_brute_force(q, rng)


def test_the_buffer_tree_path_is_exact():
    rng = np.random.default_rng(3)
    q = KnnQ(2, k=20, k_min=5, radius=0.05, r_prior=0.0, rebuild_fraction=50.0)
    q.insert(rng.random((100, 2)), rng.random(100) < 0.5, rng.normal(size=100))  # first build
    q.insert(rng.random((3000, 2)), rng.random(3000) < 0.5, rng.normal(size=3000))  # buffered
    assert q.total - q.static_count >= BUFFER_TREE_MIN
    check_against_brute_force(q, rng, queries=60)


def test_actions_never_mix():
    q = KnnQ(2, k=5, k_min=1, radius=0.5, r_prior=0.0)
    q.insert(np.full((5, 2), 0.5), np.zeros(5, bool), np.full(5, -1.0))
    q.insert(np.full((5, 2), 0.5), np.ones(5, bool), np.full(5, -3.0))
    assert q.query_one(np.array([0.5, 0.5])) == (-1.0, -3.0)


def test_sparse_regions_return_the_prior():
    q = KnnQ(2, k=50, k_min=10, radius=0.1, r_prior=-3.5)
    q.insert(np.full((9, 2), 0.5), np.ones(9, bool), np.zeros(9))
    assert q.query_one(np.array([0.5, 0.5])) == (-3.5, -3.5)  # 9 < k_min accept points
    q.insert(np.full((1, 2), 0.5), np.ones(1, bool), np.ones(1))
    assert q.query_one(np.array([0.5, 0.5]))[ACCEPT] == pytest.approx(0.1)
    assert q.query_one(np.array([0.9, 0.9]))[ACCEPT] == -3.5  # outside the radius
    assert q.query_one(np.array([0.5, 0.5]))[REJECT] == -3.5  # no reject point at all


def test_rebuilds_are_rare_and_the_state_round_trips():
    rng = np.random.default_rng(0)
    q = KnnQ(3, rebuild_fraction=0.1)
    rebuilds = 0
    for _ in range(300):  # 300 "episodes" of 20 decisions
        before = q.static_count
        q.insert(rng.random((20, 3)), rng.random(20) < 0.4, rng.normal(size=20))
        rebuilds += q.static_count != before
        assert q.total - q.static_count <= 0.1 * q.static_count
    assert rebuilds < 100  # not one per episode (300)
    restored = KnnQ.from_arrays(q.to_arrays(), dim=3)
    states = rng.random((50, 3))
    assert np.array_equal(q.query(states), restored.query(states))
    assert restored.static_count == q.static_count and restored.total == q.total


def test_ties_are_averaged_whatever_the_insertion_order():
    """Many exact duplicates (as in the 2-D feature set): the k-th nearest is tied with far
    more than k points; the value must be their mean, whatever order they were stored in."""
    rng = np.random.default_rng(5)
    grid = rng.integers(0, 4, size=(3000, 2)) / 4.0  # 16 distinct states, ~190 copies each
    actions = rng.random(3000) < 0.5
    returns = rng.normal(size=3000)
    states = rng.random((30, 2)) * 0.8
    answers = []
    for permutation in (np.arange(3000), rng.permutation(3000), rng.permutation(3000)):
        q = KnnQ(2, k=50, k_min=10, radius=0.3, r_prior=0.0)
        for chunk in np.array_split(permutation, 7):  # tree plus buffer
            q.insert(grid[chunk], actions[chunk], returns[chunk])
        answers.append(q.query(states))
        for state in states[:10]:
            for action in (REJECT, ACCEPT):
                assert q.query_one(state)[action] == pytest.approx(
                    brute_force(q, action, state), rel=1e-9, abs=1e-12
                )
    np.testing.assert_allclose(answers[0], answers[1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(answers[0], answers[2], rtol=1e-12, atol=1e-12)
