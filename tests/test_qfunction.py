import math

import numpy as np
import pytest
from knn_reference import bits, canonical_pair

from lmsel.learning.qfunction import (
    ACCEPT,
    BUFFER_TREE_MIN,
    REJECT,
    KnnQ,
    _largest_square_within,
    squared_distances,
)


def params_of(q: KnnQ) -> dict:
    return dict(k=q.k, k_min=q.k_min, radius=q.radius, r_prior=q.r_prior)


def check_against_brute_force(q: KnnQ, rng, queries: int = 40) -> None:
    """query and query_one give the canonical value's bits for every state and action."""
    states = rng.random((queries, q.dim))
    batched = q.query(states)
    arrays = q.to_arrays()
    for i, state in enumerate(states):
        expected = canonical_pair(arrays, state, **params_of(q))
        assert bits(batched[i]) == bits(expected)
        assert bits(q.query_one(state)) == bits(expected)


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
        arrays = q.to_arrays()
        for state in states[:10]:
            assert bits(q.query_one(state)) == bits(canonical_pair(arrays, state, **params_of(q)))
    # the same members, summed in another insertion order: equal to rounding
    np.testing.assert_allclose(answers[0], answers[1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(answers[0], answers[2], rtol=1e-12, atol=1e-12)


# -- query_one against query, bit for bit -----------------------------------------------------


def _bits(values) -> list[bytes]:
    """The float64 bytes of each value: -0.0 differs from 0.0, a NaN equals one of its bits."""
    return [np.float64(v).tobytes() for v in values]


def _data(rng, kind: str, n: int, dim: int) -> np.ndarray:
    if kind == "uniform":
        return rng.random((n, dim))
    # Few distinct states on a coarse grid: exact duplicates, and many equal distances from
    # a state (on the grid or not), so ties at the k-th distance are common.
    return rng.integers(0, 5, size=(n, dim)) / 4.0


def _structure(rng, name: str, kind: str):
    """A KnnQ of the named structure (see the parametrisation), filled with ``kind`` data."""
    dim = 2 if kind == "grid" else 4
    params = dict(k=50, k_min=10, radius=0.35, r_prior=-7.25)
    sizes, static_only_buffer = {
        "empty": ([], False),
        "fewer than k": ([30], False),
        "fewer than k, buffered": ([20, 25], False),
        "tree below k + 1, buffered": ([40, 30], False),
        "tree": ([3000], False),
        "tree and scanned buffer": ([3000, 280], False),
        "tree and buffer tree": ([2600, BUFFER_TREE_MIN + 300], False),
        "scanned buffer, no tree": ([400], True),
        "buffer tree, no tree": ([BUFFER_TREE_MIN + 200], True),
        "k = 1, tree and buffer": ([500, 40], False),
        "k_min = 0, tree and buffer": ([800, 60], False),
        "k above the buffer tree's size": ([300, BUFFER_TREE_MIN + 100], False),
    }[name]
    if sum(sizes) <= 2 * params["k"]:
        params.update(radius=1.2)  # all inside, so that so few points give values
    if name.startswith("k = 1"):
        params.update(k=1, k_min=1, radius=0.05)
    if name.startswith("k_min = 0"):
        params.update(k_min=0, radius=0.08)  # empty neighbourhoods: 0 / 0
    if name.startswith("k above"):
        params.update(k=BUFFER_TREE_MIN + 200)  # the buffer tree answers fewer than k + 1
    q = KnnQ(dim, rebuild_fraction=10.0, **params)
    for size in sizes:
        q.insert(_data(rng, kind, size, dim), rng.random(size) < 0.5, rng.normal(size=size))
    if static_only_buffer:  # every point in the buffer (as a policy file may store it)
        arrays = q.to_arrays()
        arrays["static_count"] = np.array(0)
        q = KnnQ.from_arrays(arrays, dim=dim, rebuild_fraction=10.0, **params)
    return q


def _states(rng, q: KnnQ, kind: str, n: int) -> np.ndarray:
    """Random states, stored points exactly, points just at the radius, far-away states."""
    dim = q.dim
    parts = [rng.uniform(-0.1, 1.1, size=(n, dim))]
    if kind == "grid":
        parts.append(_data(rng, kind, n, dim))
    if q.total:
        stored = q.to_arrays()["points"]
        picked = stored[rng.integers(0, len(stored), n)]
        parts.append(picked)
        offset = np.zeros((n, dim))
        offset[np.arange(n), rng.integers(0, dim, n)] = q.radius * rng.choice([-1.0, 1.0], n)
        parts.append(picked + offset)  # at the radius, up to rounding
    parts.append(np.full((3, dim), 5.0))  # no neighbour at all
    return np.concatenate(parts)


STRUCTURES = [
    "empty",
    "fewer than k",
    "fewer than k, buffered",
    "tree below k + 1, buffered",
    "tree",
    "tree and scanned buffer",
    "tree and buffer tree",
    "scanned buffer, no tree",
    "buffer tree, no tree",
    "k = 1, tree and buffer",
    "k_min = 0, tree and buffer",
    "k above the buffer tree's size",
]


@pytest.mark.parametrize("kind", ["uniform", "grid"])
@pytest.mark.parametrize("name", STRUCTURES)
def test_query_one_is_bit_identical_to_query(name, kind, monkeypatch):
    """query_one returns the float64 bits of query(states)[i] for every state, whatever the
    structure, and both are the canonical value's bits."""
    rng = np.random.default_rng([STRUCTURES.index(name), len(kind)])
    q = _structure(rng, name, kind)
    buffered = q.total - q.static_count
    expected_layout = {
        "empty": q.total == 0,
        "fewer than k": 0 < q.total <= q.k and not buffered,
        "fewer than k, buffered": q.total <= q.k and buffered and q.static_count,
        "tree below k + 1, buffered": q.static_count <= q.k < q.total and buffered,
        "tree": q.static_count > q.k and not buffered,
        "tree and scanned buffer": q.static_count > q.k and 0 < buffered < BUFFER_TREE_MIN,
        "tree and buffer tree": q.static_count > q.k and buffered >= BUFFER_TREE_MIN,
        "scanned buffer, no tree": q.static_count == 0 and 0 < buffered < BUFFER_TREE_MIN,
        "buffer tree, no tree": q.static_count == 0 and buffered >= BUFFER_TREE_MIN,
        "k above the buffer tree's size": BUFFER_TREE_MIN <= buffered <= q.k < q.total,
    }
    assert expected_layout.get(name, q.static_count > q.k and buffered)
    states = _states(rng, q, kind, 40 if q.k > 1000 else 300)
    ties = []
    settle = KnnQ._settle
    with monkeypatch.context() as patch:
        patch.setattr(KnnQ, "_settle", lambda self, *a: ties.append(1) or settle(self, *a))
        answers = [q.query_one(state) for state in states]  # first: it builds the buffer tree
    expected = q.query(states)
    arrays = q.to_arrays()
    for i, (state, got, row) in enumerate(zip(states, answers, expected, strict=True)):
        assert type(got[0]) is float and type(got[1]) is float
        assert _bits(got) == _bits(row), (state, got, tuple(row))
        assert got == tuple(row) or np.isnan(row).any()  # the same, as floats too
        if i % 3 == 0:  # and the canonical value (by brute force: a third of the states)
            assert bits(got) == bits(canonical_pair(arrays, state, **params_of(q)))
    values = expected[np.isfinite(expected)]
    assert (values != q.r_prior).any() or name == "empty"
    if kind == "grid" and min(q.size(REJECT), q.size(ACCEPT)) > 10 * q.k:
        assert ties  # query_one met ties at the k-th distance, settled canonically
    if name.startswith("k_min = 0") and q.total:
        assert np.isnan(expected).any()  # 0 / 0 where no point is inside the radius


def test_squared_distances_are_sequential_sums_in_index_order():
    """The canonical squared distance: ((s0 - p0)^2 + (s1 - p1)^2) + ..., in this order (a
    pairwise or reordered sum differs in the last bits for some of these)."""
    rng = np.random.default_rng(8)
    for dim in (1, 2, 4, 5, 8, 9):
        points = rng.random((500, dim)) * 10.0 ** rng.integers(-6, 3, dim)
        states = rng.random((3, dim))
        got = squared_distances(points.T.copy(), states, np.arange(500)[None].repeat(3, 0))
        for row, state in zip(got, states, strict=True):
            expected = []
            for p in points:
                total = 0.0
                for d in range(dim):
                    diff = float(state[d]) - float(p[d])
                    total += diff * diff
                expected.append(total)
            assert bits(row) == bits(expected)
        assert np.array_equal(got, squared_distances(points.T.copy(), states, None))


def test_the_bit_comparison_detects_one_ulp():
    """The equivalence test fails on a one-ulp difference, or on the sign of a zero."""
    x = 0.1 + 0.2
    assert _bits([x]) != _bits([np.nextafter(x, np.inf)])
    assert _bits([0.0]) != _bits([-0.0])
    assert _bits([float("nan")]) == _bits([float("nan")])


@pytest.mark.parametrize(
    "name", ["tree", "tree and scanned buffer", "tree and buffer tree", "scanned buffer, no tree"]
)
def test_a_non_finite_state_has_no_neighbour(name):
    """Its squared distances are NaN or inf, so no point is within the radius: r_prior, from
    query_one and query alike (scipy's trees, which refuse such a state, are not asked)."""
    rng = np.random.default_rng(11)
    q = _structure(rng, name, "uniform")
    good = np.full(q.dim, 0.5)
    for bad in (np.nan, np.inf, -np.inf):
        state = good.copy()
        state[1] = bad
        assert q.query_one(state) == (q.r_prior, q.r_prior)
        batch = q.query(np.array([good, state, good]))
        assert bits(batch[1]) == bits([q.r_prior] * 2)
        assert bits(batch[0]) == bits(batch[2]) == bits(q.query_one(good))


def test_the_scan_compares_squares_as_query_compares_roots():
    """query_one's scan keeps sqrt(d2) <= radius as d2 <= _largest_square_within(radius); half
    of all radii need more than radius * radius for it."""
    rng = np.random.default_rng(2)
    for radius in (0.15, 0.35, 1.2, *rng.uniform(1e-6, 5.0, 2000)):
        x = _largest_square_within(radius)
        assert math.sqrt(x) <= radius < math.sqrt(math.nextafter(x, math.inf))


def test_a_scanned_point_whose_root_rounds_onto_the_radius_counts():
    """A buffered point with radius**2 < d2 but sqrt(d2) == radius is inside for query; so it
    is for query_one, whose scan compares squares (a bound of radius * radius would lose it)."""
    radius = 0.35
    rng = np.random.default_rng(4)
    edge = None
    while edge is None:
        a = rng.uniform(0.05, 0.3)
        b = math.sqrt(radius * radius - a * a)
        for step in range(-4, 5):  # b, a few ulps either way
            c = b + step * math.ulp(b)
            if radius * radius < a * a + c * c <= _largest_square_within(radius):
                edge = (a, c)
    q = KnnQ(2, k=5, k_min=1, radius=radius, r_prior=-1.0, rebuild_fraction=100.0)
    q.insert(rng.uniform(0.8, 1.0, size=(20, 2)), np.ones(20, bool), np.zeros(20))  # the tree
    q.insert(np.array([edge, (0.1, 0.1)]), np.ones(2, bool), np.array([1.0, 0.0]))  # buffered
    assert q.static_count == 20 and q.total == 22
    origin = np.zeros(2)
    assert q.query(origin[None])[0, ACCEPT] == 0.5  # both buffered points are inside
    assert _bits(q.query_one(origin)) == _bits(q.query(origin[None])[0])


# -- the canonical definition ------------------------------------------------------------------


def _classify(q: KnnQ) -> str:
    buffered = q.total - q.static_count
    if not buffered:
        return "no buffer (right after a rebuild)"
    return "buffer tree" if buffered >= BUFFER_TREE_MIN else "scanned buffer"


@pytest.mark.parametrize("kind", ["uniform", "grid"])
def test_a_stream_of_inserts_stays_canonical_in_every_buffer_state(kind):
    """Inserts of random sizes, each followed by queries compared bit for bit with the brute
    force: empty, right after each rebuild, with a scanned buffer and with a buffer tree."""
    rng = np.random.default_rng(21 + len(kind))
    dim = 2 if kind == "grid" else 4
    q = KnnQ(dim, k=30, k_min=5, radius=0.3 if kind == "grid" else 0.25, r_prior=-2.0,
             rebuild_fraction=0.35)  # fmt: skip
    checked: dict[str, int] = {}
    for state in rng.random((3, dim)):  # empty
        assert q.query_one(state) == (-2.0, -2.0)
    while q.total < 14_000:  # the buffer passes BUFFER_TREE_MIN from 5851 static points on
        n = int(rng.choice([1, 7, 60, 400, 400]))
        points = _data(rng, kind, n, dim)
        q.insert(points, rng.random(n) < 0.4, rng.normal(size=n))
        arrays = q.to_arrays()
        states = np.concatenate([rng.uniform(-0.1, 1.1, (2, dim)), points[:1]])
        expected = [canonical_pair(arrays, s, **params_of(q)) for s in states]
        got_one = [q.query_one(s) for s in states]
        got_batch = q.query(states)
        for e, one, batch in zip(expected, got_one, got_batch, strict=True):
            assert bits(one) == bits(e) and bits(batch) == bits(e)
        checked[_classify(q)] = checked.get(_classify(q), 0) + 1
    assert set(checked) == {"no buffer (right after a rebuild)", "scanned buffer", "buffer tree"}
    assert min(checked.values()) >= 2, checked


def test_a_tie_at_the_kth_takes_every_tied_point():
    """k = 3: two points nearer, then three at one distance (exact squares): all five count.
    Without the tie, only the k nearest count."""
    state = np.array([0.5, 0.5])
    near = [(0.625, 0.5), (0.5, 0.75)]  # squared distances 1/64, 1/16
    tied = [(0.875, 0.5), (0.5, 0.125), (0.125, 0.5)]  # 9/64 each
    far = [(0.5, 0.9375)]  # 49/256
    returns = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0]
    for static in (True, False):
        q = KnnQ(2, k=3, k_min=1, radius=0.45, r_prior=0.0, rebuild_fraction=0.0 if static else 99)
        if not static:
            q.insert(np.array([(0.0, 0.0)]), [True], [0.0])  # the tree: far away
            returns_ = [0.0, *returns]
        else:
            returns_ = returns
        q.insert(np.array(near + tied + far), np.ones(6, bool), np.array(returns))
        assert q.query_one(state)[ACCEPT] == (1.0 + 2.0 + 4.0 + 8.0 + 16.0) / 5
        arrays = q.to_arrays()
        assert list(arrays["returns"]) == returns_
        assert bits(q.query_one(state)) == bits(canonical_pair(arrays, state, **params_of(q)))
    q = KnnQ(2, k=3, k_min=1, radius=0.45, r_prior=0.0)
    q.insert(np.array(near + tied[:1] + far), np.ones(4, bool), np.array([1.0, 2.0, 4.0, 32.0]))
    assert q.query_one(state)[ACCEPT] == (1.0 + 2.0 + 4.0) / 3


def test_k_min_counts_the_members_ties_included():
    """found >= k_min gives the mean, found = k_min - 1 the prior; with ties found can pass k,
    so a k_min above k is met only by a tie; k_min <= 0 with no member is 0 / 0."""
    state = np.array([0.5, 0.5])
    points = np.array([(0.625, 0.5), (0.875, 0.5), (0.5, 0.125), (0.125, 0.5)])  # 1 + 3 tied
    returns = np.array([1.0, 2.0, 3.0, 4.0])

    def value(k, k_min, n=4):
        q = KnnQ(2, k=k, k_min=k_min, radius=0.45, r_prior=-5.0)
        q.insert(points[:n], np.zeros(n, bool), returns[:n])
        got = q.query_one(state)
        assert bits(got) == bits(canonical_pair(q.to_arrays(), state, **params_of(q)))
        return got[REJECT], got[ACCEPT]

    assert value(2, 4) == (2.5, -5.0)  # k = 2 ties with three more: 4 members
    assert value(2, 5) == (-5.0, -5.0)
    assert value(4, 4) == (2.5, -5.0)
    assert value(3, 4, n=3) == (-5.0, -5.0)  # 3 points, 3 < k_min
    assert value(3, 3, n=3) == (2.0, -5.0)
    reject, accept = value(2, 0)
    assert reject == 2.5 and math.isnan(accept)  # no accept point: 0 / 0
    with np.errstate(invalid="ignore"):
        assert bits([accept]) == bits([np.float64(0.0) / np.float64(0.0)])


def test_a_tree_point_whose_root_rounds_onto_the_radius_counts():
    """radius**2 < d2 <= _largest_square_within(radius): sqrt(d2) == radius, inside. In the
    static tree too, whose (scipy's) distance bound is strict: it is asked a little further."""
    radius = 0.35
    rng = np.random.default_rng(4)
    edge = None
    while edge is None:
        a = rng.uniform(0.05, 0.3)
        b = math.sqrt(radius * radius - a * a)
        for step in range(-4, 5):
            c = b + step * math.ulp(b)
            if radius * radius < a * a + c * c <= _largest_square_within(radius):
                edge = (a, c)
    q = KnnQ(2, k=5, k_min=1, radius=radius, r_prior=-1.0)
    q.insert(np.array([edge, (0.1, 0.1)]), np.ones(2, bool), np.array([1.0, 0.0]))
    assert q.static_count == 2  # both in the tree
    origin = np.zeros(2)
    assert q.query_one(origin)[ACCEPT] == 0.5
    assert bits(q.query(origin[None])[0]) == bits(q.query_one(origin))
