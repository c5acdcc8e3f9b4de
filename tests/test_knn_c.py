"""The k-NN Q-function in C (lmsel.native.knn.CKnnQ) against KnnQ and the brute force, bit for
bit: streams of inserts and queries in every buffer state, both actions, ties, k_min edges;
the arrays and the static/buffer split; eq. 14's decision against KnnPolicy.decide_state."""

import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from knn_reference import bits, canonical_pair

from lmsel.learning.knn_policy import KnnPolicy
from lmsel.learning.qfunction import BUFFER_TREE_MIN, KnnQ, _largest_square_within
from lmsel.native.knn import CKnnQ, largest_square_within, render
from lmsel.tasks import EpisodeInfo

pytestmark = pytest.mark.xdist_group("knn-c")  # one build of each dimension per worker
TEMPLATES = Path(__file__).resolve().parent.parent / "codegen" / "templates" / "c"


def both(dim: int, **params) -> tuple[KnnQ, CKnnQ]:
    return KnnQ(dim, **params), CKnnQ(dim, **params)


def params_of(q) -> dict:
    return dict(k=q.k, k_min=q.k_min, radius=q.radius, r_prior=q.r_prior)


def data(rng, kind: str, n: int, dim: int) -> np.ndarray:
    if kind == "uniform":
        return rng.random((n, dim))
    return rng.integers(0, 5, size=(n, dim)) / 4.0  # duplicates, and ties at the k-th


def states_for(rng, q: KnnQ, n: int) -> np.ndarray:
    """Random states (some outside the unit cube), stored points exactly, points moved by the
    radius along one axis (at the radius, up to rounding), and one far away."""
    parts = [rng.uniform(-0.1, 1.1, (n, q.dim))]
    if q.total:
        stored = q.to_arrays()["points"][rng.integers(0, q.total, n)]
        offset = np.zeros((n, q.dim))
        offset[np.arange(n), rng.integers(0, q.dim, n)] = q.radius * rng.choice([-1.0, 1.0], n)
        parts += [stored, stored + offset]
    parts.append(np.full((1, q.dim), 7.0))
    return np.concatenate(parts)


def same_arrays(a: dict, b: dict) -> bool:
    return all(
        a[name].dtype == b[name].dtype
        and a[name].shape == b[name].shape
        and a[name].tobytes() == b[name].tobytes()
        for name in ("points", "actions", "returns", "static_count")
    )


def check(python: KnnQ, native: CKnnQ, states: np.ndarray, brute: int = 0) -> None:
    """C and Python agree bit for bit on every state (query_one and query), and with the
    brute force on the first ``brute`` states; their arrays are the same."""
    assert native.total == python.total and native.static_count == python.static_count
    arrays = python.to_arrays()
    assert same_arrays(native.to_arrays(), arrays)
    batch_c, batch_py = native.query(states), python.query(states)
    assert bits(batch_c.ravel()) == bits(batch_py.ravel())
    for i, state in enumerate(states):
        one = native.query_one(state)
        assert type(one[0]) is float and type(one[1]) is float
        assert bits(one) == bits(python.query_one(state)), state
        assert bits(one) == bits(batch_c[i])
        if i < brute:
            assert bits(one) == bits(canonical_pair(arrays, state, **params_of(python)))


@pytest.mark.parametrize("kind", ["uniform", "grid"])
def test_streams_of_inserts_and_queries_agree_in_every_buffer_state(kind):
    """KnnQ's rebuild rule: the split, the arrays and every value are the same after each
    insert; the C's buffer goes through empty, small, and above BUFFER_TREE_MIN (where KnnQ
    switches to a buffer tree)."""
    rng = np.random.default_rng([3, len(kind)])
    dim = 2 if kind == "grid" else 4
    python, native = both(dim, k=30, k_min=5, radius=0.3, r_prior=-2.5, rebuild_fraction=0.35)
    check(python, native, rng.random((5, dim)))  # empty
    seen = set()
    while python.total < 14_000:
        n = int(rng.choice([1, 5, 60, 400, 400]))
        batch = (data(rng, kind, n, dim), rng.random(n) < 0.45, rng.normal(size=n))
        python.insert(*batch)
        native.insert(*batch)
        buffered = python.total - python.static_count
        seen.add("none" if not buffered else "tree" if buffered >= BUFFER_TREE_MIN else "scan")
        check(python, native, states_for(rng, python, 2), brute=2)
    assert seen == {"none", "scan", "tree"}


STRUCTURES = {  # name: (point counts inserted one batch each, KnnQ parameters)
    "fewer than k": ([30], dict(radius=1.2)),
    "fewer than k, buffered": ([20, 25], dict(radius=1.2)),
    "tree and buffer": ([3000, 280], {}),
    "tree and large buffer": ([2600, BUFFER_TREE_MIN + 300], {}),
    "k = 1": ([500, 40], dict(k=1, k_min=1, radius=0.05)),
    "k_min = 0": ([800, 60], dict(k_min=0, radius=0.08)),
    "k_min above k": ([800, 60], dict(k=5, k_min=12)),
    "k above the buffer": ([300, BUFFER_TREE_MIN + 100], dict(k=BUFFER_TREE_MIN + 200)),
}


@pytest.mark.parametrize("kind", ["uniform", "grid"])
@pytest.mark.parametrize("name", sorted(STRUCTURES))
def test_structures_and_parameters_agree_with_the_brute_force(name, kind):
    rng = np.random.default_rng([sorted(STRUCTURES).index(name), len(kind)])
    dim = 2 if kind == "grid" else 4
    sizes, extra = STRUCTURES[name]
    params = dict(k=50, k_min=10, radius=0.35, r_prior=-7.25, rebuild_fraction=10.0) | extra
    python, native = both(dim, **params)
    for n in sizes:
        batch = (data(rng, kind, n, dim), rng.random(n) < 0.5, rng.normal(size=n))
        python.insert(*batch)
        native.insert(*batch)
    assert python.static_count > 0 and (python.total > python.static_count) == (len(sizes) > 1)
    states = states_for(rng, python, 40)
    check(python, native, states, brute=25)
    values = native.query(states)
    if name == "k_min = 0":
        assert np.isnan(values).any()  # 0 / 0 where nothing is within the radius
    elif name == "k_min above k":  # met only through ties, which the grid has
        assert (values != params["r_prior"]).any() == (kind == "grid")
    else:
        assert (values != params["r_prior"]).any()


def _scaled(rng, scale: str, n: int) -> tuple[np.ndarray, float]:
    """Points (n, 4) and a radius where a search's bounds have least room: neighbours a few
    ulps apart, a large offset (a float box is 2^16 wide there), squares that underflow, flat
    dimensions and subnormal steps, extents beyond DBL_MAX, and (``outside``) buffered points
    far outside the static points' boxes."""
    if scale == "ulps":
        return 1.0 + rng.integers(0, 40, (n, 4)) * 2.0**-52, 1e-14
    if scale == "offset":
        return 1e12 + rng.random((n, 4)) * 1e-3, 2e-4
    if scale == "underflow":
        return rng.random((n, 4)) * 1e-160, 3e-161
    if scale == "flat":
        points = rng.random((n, 4))
        points[:, 1] = 0.25
        points[:, 3] = rng.integers(0, 2, n) * 2.0**-1070  # subnormal steps
        return points, 0.2
    if scale == "overflow":
        points = rng.random((n, 4)) * 1e-3
        points[rng.random(n) < 0.2] *= rng.choice([-1.7e305, 1.7e305], (4,))  # extent > DBL_MAX
        return points, 4.0
    return rng.random((n, 4)) * 3.0 - 1.0, 0.35  # "outside": buffered far beyond the static


@pytest.mark.parametrize("scale", ["ulps", "offset", "underflow", "flat", "overflow", "outside"])
def test_the_search_skips_no_member_at_any_scale(scale):
    """The C skips a node by the bound of its box (floats rounded outwards): it must hold
    through every rounding, so states on stored points and one ulp beside them, at extreme
    scales, give KnnQ's and the brute force's bits, static and buffered points alike."""
    rng = np.random.default_rng([11, len(scale)])
    static_n = 40 if scale == "overflow" else 1500  # one leaf holds the huge and the small
    points, radius = _scaled(rng, scale, static_n)
    python, native = both(4, k=8, k_min=2, radius=radius, r_prior=-3.0, rebuild_fraction=10.0)
    for batch_points in (points, _scaled(rng, scale, 120)[0] * (2.5 if scale == "outside" else 1)):
        n = len(batch_points)
        batch = (batch_points, rng.random(n) < 0.5, rng.normal(size=n))
        python.insert(*batch)
        native.insert(*batch)
    assert 0 < python.static_count < python.total  # static and buffered points both queried
    stored = python.to_arrays()["points"][rng.integers(0, python.total, 30)]
    states = np.concatenate(
        [stored, np.nextafter(stored, np.inf), np.nextafter(stored, -np.inf), stored + radius / 3]
    )
    with np.errstate(over="ignore"):  # "overflow": squared distances beyond DBL_MAX are inf
        check(python, native, states, brute=len(states))
    values = native.query(states)
    assert (values != -3.0).any()  # some states have members: the test is not vacuous


def test_thousands_tied_at_the_kth_are_all_members():
    """Exact duplicates far beyond k (the C's kept points outgrow their first allocation)."""
    rng = np.random.default_rng(9)
    python, native = both(2, k=5, k_min=3, radius=0.4, r_prior=0.0, rebuild_fraction=0.2)
    for _ in range(6):
        n = 700
        points = np.where(rng.random((n, 1)) < 0.8, [0.25, 0.5], rng.random((n, 2)))
        batch = (points, rng.random(n) < 0.5, rng.normal(size=n))
        python.insert(*batch)
        native.insert(*batch)
        states = np.array([[0.25, 0.5], [0.3, 0.5], [0.25, 0.75], [0.9, 0.9]])
        check(python, native, states, brute=4)
    assert python.total - python.static_count > 0


@pytest.mark.parametrize("spot", ["distinct", "duplicates"])
def test_a_leaf_that_outgrows_its_slack_keeps_every_point(spot):
    """Buffered points all routed to one leaf (a tiny spot, or one point over and over): its
    block outgrows the slack and moves, more than once, to a block of its own; every value
    stays the brute force's, and the search's bounds grow with the leaf's box."""
    rng = np.random.default_rng(len(spot))
    python, native = both(4, k=20, k_min=4, radius=0.2, r_prior=-1.0, rebuild_fraction=0.5)
    batch = (rng.random((2000, 4)), rng.random(2000) < 0.5, rng.normal(size=2000))
    python.insert(*batch)
    native.insert(*batch)
    centre = np.array([0.3, 0.6, 0.2, 0.8])
    for n in (3, 10, 40, 150, 400):  # 603 buffered: below half of the 2000 static ones
        spread = 1e-9 if spot == "distinct" else 0.0
        points = centre + spread * rng.random((n, 4))
        batch = (points, np.ones(n, dtype=bool), rng.normal(size=n))
        python.insert(*batch)
        native.insert(*batch)
        near = centre + rng.uniform(-0.15, 0.15, (6, 4))
        check(python, native, np.concatenate([near, states_for(rng, python, 4)]), brute=6)
    assert python.static_count == 2000 and python.total == 2603


@pytest.mark.parametrize("static", ["all", "none", "half"])
def test_from_arrays_keeps_the_split_and_later_inserts_rebuild_alike(static):
    """A policy file's arrays with any split (none of it static, as a file may store it) load
    into the same structure; inserts then rebuild at the same points; an empty insert does not
    test the rule (KnnQ.insert returns first)."""
    rng = np.random.default_rng(len(static))
    source = KnnQ(4, rebuild_fraction=10.0)
    source.insert(rng.random((3000, 4)), rng.random(3000) < 0.5, rng.normal(size=3000))
    arrays = source.to_arrays()
    arrays["static_count"] = np.array({"all": 3000, "none": 0, "half": 1500}[static])
    python = KnnQ.from_arrays(arrays, dim=4, r_prior=-1.0)
    native = CKnnQ.from_arrays(arrays, dim=4, r_prior=-1.0)
    check(python, native, states_for(rng, python, 20), brute=10)
    python.insert(np.empty((0, 4)), [], [])
    native.insert(np.empty((0, 4)), [], [])
    assert native.static_count == python.static_count == int(arrays["static_count"])
    for n in (1, 40, 200, 700):
        batch = (rng.random((n, 4)), rng.random(n) < 0.5, rng.normal(size=n))
        python.insert(*batch)
        native.insert(*batch)
        check(python, native, states_for(rng, python, 5))


def test_insert_broadcasts_and_refuses_non_finite_points():
    python, native = both(3)
    python.insert(np.full((4, 3), 0.5), True, 2.0)  # one action and return for all
    native.insert(np.full((4, 3), 0.5), True, 2.0)
    assert same_arrays(native.to_arrays(), python.to_arrays())
    before = native.to_arrays()
    for bad in (np.nan, np.inf):
        states = np.full((2, 3), 0.25)
        states[1, 2] = bad
        with pytest.raises(ValueError):
            native.insert(states, [True, False], [1.0, 1.0])
    assert same_arrays(native.to_arrays(), before)  # nothing was inserted


def test_a_non_finite_state_has_no_neighbour():
    python, native = both(2, k=3, k_min=1, r_prior=-4.0)
    for q in (python, native):
        q.insert(np.full((10, 2), 0.5), np.arange(10) % 2 == 0, np.ones(10))
    for bad in (np.nan, np.inf, -np.inf):
        state = np.array([0.5, bad])
        assert native.query_one(state) == python.query_one(state) == (-4.0, -4.0)


def test_the_squared_radius_is_the_twin_of_pythons():
    rng = np.random.default_rng(2)
    radii = [0.15, 0.35, 1.2, 0.0, -1.0, 1e-300, *rng.uniform(1e-6, 5.0, 3000)]
    for radius in radii:
        assert largest_square_within(radius).hex() == _largest_square_within(radius).hex()


def test_decisions_are_eq_14_as_knn_policy_decides_them():
    """Over many uniforms, epsilon 0 and above, Q-values tied (both r_prior in sparse regions,
    or exact duplicates with equal returns) and not: the same action, the same Q-values."""
    rng = np.random.default_rng(14)
    python, native = both(4, k=10, k_min=3, radius=0.2, r_prior=-1.0)
    points = rng.random((3000, 4)) * 0.8  # (0.8, 1]^4 stays empty: Q = r_prior, tied
    actions, returns = rng.random(3000) < 0.5, rng.normal(size=3000)
    twins = np.full((40, 4), 0.9)  # a tie by equal means: equal returns of both actions
    for q in (python, native):
        q.insert(points, actions, returns)
        q.insert(twins, np.arange(40) % 2 == 0, np.full(40, 0.5))
    states = np.concatenate([rng.random((300, 4)), np.full((20, 4), 0.95), twins[:20]])
    counts = {"tied": 0, "explored": 0, "greedy": 0}
    for epsilon in (0.0, 0.1, 0.5, 1.0):
        # decide_state takes the features computed: the spec is not read
        policy = KnnPolicy("knn", python, None, expected_visible=16.0, epsilon=epsilon)
        policy.reset(EpisodeInfo(capacity=5, n_landmarks=50, selection_length=10.0, task="t"))
        accept_probability = min(1.0, 5 / 16.0)
        for state in states:
            uniforms = rng.random(3)
            if rng.random() < 0.1:  # on the branch points exactly
                uniforms[1] = 1.0 - epsilon
                uniforms[2] = accept_probability
            accept, q_reject, q_accept = native.decide(state, uniforms, epsilon, accept_probability)
            assert accept is policy.decide_state(state, uniforms)
            assert bits([q_reject, q_accept]) == bits(python.query_one(state))
            if q_reject == q_accept:
                counts["tied"] += 1
            elif uniforms[1] >= 1.0 - epsilon:
                counts["explored"] += 1
            else:
                counts["greedy"] += 1
    assert min(counts.values()) > 50, counts


def test_knn_policy_runs_on_the_c_twin():
    """CKnnQ has KnnQ's query_one, so KnnPolicy runs on it with the same decisions."""
    rng = np.random.default_rng(6)
    python, native = both(2, k=8, k_min=2, radius=0.3)
    batch = (rng.random((500, 2)), rng.random(500) < 0.5, rng.normal(size=500))
    python.insert(*batch)
    native.insert(*batch)
    info = EpisodeInfo(capacity=3, n_landmarks=20, selection_length=5.0, task="t")
    policies = [KnnPolicy("p", q, None, 9.0, epsilon=0.2, record=True) for q in (python, native)]
    for policy in policies:
        policy.reset(info)
    for state in rng.random((200, 2)):
        uniforms = rng.random(3)
        assert policies[0].decide_state(state, uniforms) == policies[1].decide_state(
            state, uniforms
        )
    assert policies[0].actions == policies[1].actions


# -- the C source ------------------------------------------------------------------------------


def test_every_c_function_names_its_python_twin():
    """A one-line comment directly above each function (definitions and prototypes)."""
    for template in ("knn.c.j2", "knn.h.j2"):
        lines = (TEMPLATES / template).read_text().splitlines()
        functions = 0
        for i, line in enumerate(lines):
            if re.match(r"^(static\s+)?[a-z_][\w \*]*\b(lmsel|knn)_\w+\(", line):
                functions += 1
                above = lines[i - 1]
                assert re.fullmatch(r"/\* twin: lmsel(\.\w+)+ \*/", above), (template, line)
        assert functions >= 10, template


def test_the_c_compiles_cleanly_under_the_firmware_warnings(tmp_path):
    """-Werror with the Makefile's firmware warnings and -Wconversion, in every dimension the
    features come in (and the largest state the C is made for)."""
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        pytest.skip("no C compiler")
    flags = "-std=c99 -O2 -ffp-contract=off -fno-fast-math -Wall -Wextra -Wpedantic"
    flags += " -Wdouble-promotion -Wfloat-conversion -Wshadow -Wconversion -Werror"
    for dim in (2, 4, 5, 8):
        for name, text in render(dim).items():
            (tmp_path / name).write_text(text)
        result = subprocess.run(
            [compiler, *flags.split(), "-c", str(tmp_path / "lmsel_knn.c"), "-o", os.devnull],
            capture_output=True,
            text=True,
        )
        assert result.returncode == 0, result.stderr


def test_a_stream_under_address_and_undefined_sanitizers():
    """The selfcheck stream (inserts, rebuilds, queries, a reload) through the ASan+UBSan
    build: no memory error, and no value differs from KnnQ."""
    libs = [
        subprocess.run(
            ["gcc", f"-print-file-name={lib}"], capture_output=True, text=True, check=True
        ).stdout.strip()
        for lib in ("libasan.so", "libubsan.so")
    ]
    if not all(os.path.isabs(lib) for lib in libs):
        pytest.skip("no sanitizer runtime")
    env = dict(os.environ, LD_PRELOAD=":".join(libs), ASAN_OPTIONS="detect_leaks=0")
    result = subprocess.run(
        [sys.executable, "-m", "lmsel.native.knn", "--points", "3000", "--sanitize"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "knn selfcheck: 0 differing values" in result.stdout


def test_radius_and_k_are_refused_like_knnq():
    for params in (dict(radius=5.0), dict(radius=math.inf)):
        with pytest.raises(ValueError):
            KnnQ(2, **params)
        with pytest.raises(ValueError):
            CKnnQ(2, **params)
    with pytest.raises(ValueError):
        CKnnQ(2, k=0)


def test_episode_decisions_refuse_a_landmark_outside_the_episode():
    """The C selector of the c engine: a landmark id out of range, or more decisions than
    recording room, is a status after the episode (every later decision rejects), not a
    write out of bounds."""
    from lmsel.native.knn import EpisodeDecisions

    q = CKnnQ(2, k=3, k_min=1, radius=0.1)
    decisions = EpisodeDecisions(q, 2, "double", record=True)
    ffi = q._ffi
    decide = ffi.cast("int(*)(void *, int32_t, const double *)", decisions.decide_address)
    user = ffi.cast("void *", decisions.user_address)
    features = ffi.new("double[2]", [0.5, 0.5])
    decisions.start(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.99]]), 0.0, 0.5)
    assert decide(user, 0, features) == 1  # tied values: the coin 0 < 0.5 accepts
    assert decide(user, 1, features) == 0  # the coin 0.99 rejects
    states, actions = decisions.finish()
    assert actions == [True, False] and [s.tolist() for s in states] == [[0.5, 0.5]] * 2
    for bad in (2, -1):
        decisions.start(np.zeros((2, 3)), 0.0, 0.5)
        assert decide(user, bad, features) == 0
        assert decide(user, 0, features) == 0  # after an error every decision rejects
        with pytest.raises(ValueError):
            decisions.finish()
    decisions.start(np.zeros((2, 3)), 0.0, 0.5)
    assert [decide(user, 0, features) for _ in range(3)] == [1, 1, 0]  # room for 2 only
    with pytest.raises(ValueError):
        decisions.finish()
