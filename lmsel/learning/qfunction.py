"""The k-NN Q-function of the paper (sec. 5.2, "Function Approximation").

Normalised states labelled with an action (reject = 0, accept = 1) and a Monte-Carlo return.
``Q(s, a)`` is the unweighted mean return of the k nearest points of action a within
``radius`` of s; with fewer than ``k_min`` inside the radius it is ``r_prior``.

The value is defined without reference to any search structure (the C twin,
``lmsel.native.knn.CKnnQ``, computes the same bits with a kd-tree of its own):

* the squared distance of a point p to a state s is the sequential double sum over the state
  dimensions, in index order, of (s_d - p_d)^2 (:func:`squared_distances`);
* p is within the radius if that is at most ``_largest_square_within(radius)``, the largest
  double whose square root is at most the radius;
* the k nearest are the in-radius points of the action ordered by (squared distance,
  insertion index); if the (k + 1)-th has the squared distance of the k-th, all points at
  most that far are taken. Together: the members are the in-radius points whose squared
  distance is at most D, the k-th smallest in-radius squared distance (every in-radius point
  when fewer than k are), a set that depends neither on ties nor on any order (exact
  duplicates are common: every first sighting of one step shares its 2-D state);
* Q is the sum of the members' returns in ascending insertion index, a plain sequential
  double sum from 0.0, divided by their number ``found``, if ``found >= k_min``; else
  ``r_prior`` (with ``k_min <= 0`` and no member: the machine's 0.0 / 0, a NaN).

Layout. The paper keeps one kd-tree per action. Here both actions share one
``scipy.spatial.cKDTree`` over (state, ACTION_GAP * action): the gap of 10 is far beyond any
radius on the unit cube, so no neighbour ever crosses actions and the tree is exactly one tree
per action, but a decision asks for Q(s, reject) and Q(s, accept) in one call. The trees only
propose candidates: their distances are scipy's, so every candidate's squared distance is
computed again the canonical way, and a tree's proposal is widened to a ball whenever its
(k + 1) nearest cannot prove that no member was left out (:meth:`KnnQ._tree_candidates`).

Insertion is cheap: the tree is static and new points go to a buffer, searched by a scan (or,
above BUFFER_TREE_MIN points, through a kd-tree of its own, built once per insert). The tree is
rebuilt over all points once the buffer holds more than ``rebuild_fraction`` of the tree, so a
run of E episodes rebuilds O(log E) times instead of E times. Points are kept in insertion
order with the tree/buffer split, which is what a policy file or a checkpoint stores, so a
resumed run searches exactly the same structures as an uninterrupted one.

A decision asks for one state (``query_one``, called back from C thousands of times a second
in training and evaluation), and for one state the batch machinery of ``query`` costs more
than the k-query itself; so it has a path of its own. Both return the canonical bits.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from typing import TYPE_CHECKING

import numpy as np

from lmsel.config import KNN_RADIUS_LIMIT

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

REJECT, ACCEPT = 0, 1
ACTIONS = (REJECT, ACCEPT)
ACTION_GAP = 2 * KNN_RADIUS_LIMIT  # distance between the two actions' copies of the state space
BUFFER_TREE_MIN = 2048  # a buffer this large is searched through a kd-tree of its own
LEAF_SIZE = 32  # measured: 5-10% faster k=50 queries than the default 16
# A tree's distances are scipy's, not the canonical ones: they are trusted only to within this
# relative margin (the rounding of either is below 1e-14 relative) and absolute one (underflow).
REACH_RELATIVE, REACH_ABSOLUTE = 1e-9, 1e-12
_ACCEPT_ROW = np.array([[False], [True]])  # query points of one state: reject, then accept


class KnnQ:
    def __init__(
        self,
        dim: int,
        k: int = 50,
        k_min: int = 10,
        radius: float = 0.15,
        r_prior: float = 0.0,
        rebuild_fraction: float = 0.1,
    ):
        if radius >= KNN_RADIUS_LIMIT:
            raise ValueError(f"radius must be below {KNN_RADIUS_LIMIT}")
        self.dim, self.k, self.k_min = dim, k, k_min
        self.radius, self.r_prior, self.rebuild_fraction = radius, float(r_prior), rebuild_fraction
        # Column-major (dim + 1, capacity): row `dim` holds ACTION_GAP * action, and the
        # buffer scan reads one contiguous row per dimension.
        self._columns = np.empty((dim + 1, 256))
        self._returns = np.empty(256)
        self._count = 0
        self._static = 0
        self._tree = None  # scipy.spatial.cKDTree, or None
        self._buffer_tree = None
        # k as the list 1..k + 1 of neighbours to return: scipy then neither builds it per
        # call nor squeezes a k = 1 answer.
        self._nearest = np.arange(1, k + 2)
        # One state's two query points, (state, 0) and (state, ACTION_GAP), state left zero.
        self._query_pair = np.zeros((2, dim + 1))
        self._query_pair[1, dim] = ACTION_GAP
        # The largest squared distance whose square root is within the radius: the canonical
        # test of "within the radius" compares squares.
        self._squared_radius = _largest_square_within(radius)
        # A tree is asked for neighbours within this (scipy's) distance: beyond every point
        # that is canonically within the radius.
        self._reach = _reach(self._squared_radius)

    # -- data ------------------------------------------------------------------------------

    @property
    def total(self) -> int:
        return self._count

    @property
    def static_count(self) -> int:
        return self._static

    def _actions(self) -> np.ndarray:
        return (self._columns[self.dim, : self._count] > 0).astype(np.int8)

    def size(self, action: int) -> int:
        return int((self._actions() == action).sum())

    def points(self, action: int) -> np.ndarray:
        """(count, dim) points of one action, in insertion order."""
        mask = self._actions() == action
        return self._columns[: self.dim, : self._count][:, mask].T

    def returns(self, action: int) -> np.ndarray:
        return self._returns[: self._count][self._actions() == action]

    def insert(self, states: np.ndarray, actions: np.ndarray, returns: np.ndarray) -> None:
        """Add labelled points (rows of ``states``), then rebuild the tree if the buffer is full."""
        states = np.asarray(states, dtype=float).reshape(-1, self.dim)
        new = states.shape[0]
        if not new:
            return
        count = self._count
        if count + new > self._returns.size:
            capacity = max(2 * self._returns.size, count + new)
            self._columns = _grow_columns(self._columns, capacity)
            self._returns = _grow(self._returns, capacity)
        self._columns[: self.dim, count : count + new] = states.T
        self._columns[self.dim, count : count + new] = ACTION_GAP * np.asarray(actions, dtype=bool)
        self._returns[count : count + new] = np.asarray(returns, dtype=float)
        self._count = count + new
        self._buffer_tree = None
        if self._count - self._static > self.rebuild_fraction * self._static:
            self._static = self._count
            self._tree = _tree(self._columns[:, : self._count])

    # -- queries ---------------------------------------------------------------------------

    def query_one(self, state: np.ndarray) -> tuple[float, float]:
        """(Q(s, reject), Q(s, accept)) for one state: what a decision costs; the same bits
        as ``query(state[None])[0]``."""
        reject, accept = self._values(np.asarray(state, dtype=float).reshape(1, self.dim)).tolist()
        return reject, accept

    def query(self, states: np.ndarray) -> np.ndarray:
        """Q-values, shape (q, 2): column 0 reject, column 1 accept, for q states."""
        states = np.asarray(states, dtype=float).reshape(-1, self.dim)
        if not states.shape[0]:
            return np.empty((0, 2))
        return np.ascontiguousarray(self._values(states).reshape(2, -1).T)

    def _values(self, states: np.ndarray) -> np.ndarray:
        """(2q,): Q(s_i, reject) for i < q, then Q(s_i, accept), for the (q, dim) states.

        Every state is asked of both actions at once: the 2q query points (state, 0) and
        (state, ACTION_GAP) go to one k-query of each tree (the static one, and the buffer's
        own above BUFFER_TREE_MIN points), and a smaller buffer is scanned (see
        :meth:`_sources`). The proposals' distances are scipy's (or roots of canonical squared
        distances), within 1e-14 relative of the exact ones, so they decide most query points
        without a canonical distance: with fewer than k proposals within `far` of the state,
        every in-radius point was proposed and only those at the radius, up to rounding, need
        their canonical squared distance; else see :meth:`_nearest_values`."""
        q = states.shape[0]
        try:
            sources = self._sources(states)
        except ValueError:  # scipy refuses non-finite states: no point is within reach of them
            finite = np.isfinite(states).all(axis=1)
            if finite.all():
                raise
            values = np.full((2, q), self._no_member())
            if finite.any():
                values[:, finite] = self._values(states[finite]).reshape(2, -1)
            return values.reshape(-1)
        if not sources:
            return np.full(2 * q, self._no_member())
        k, radius = self.k, self.radius
        far = radius * (1.0 + REACH_RELATIVE) + REACH_ABSOLUTE  # beyond: canonically outside
        sure = radius * (1.0 - REACH_RELATIVE) - REACH_ABSOLUTE  # nearer: canonically inside
        values = np.empty(2 * q)
        listed = [source[0].tolist() for source in sources]
        fewer, more = [], []
        for row in range(2 * q):
            within = 0  # proposals within `far`: every point that may be inside the radius
            for (_, _, _, ascending), rows in zip(sources, listed, strict=True):
                if ascending:
                    within += bisect_right(rows[row], far)
                else:  # the scan's proposals are inside, the rest inf
                    within += len(rows[row]) - rows[row].count(math.inf)
            (fewer if within < k else more).append(row)
        for row in fewer:  # all in-radius points proposed: those nearer than `sure` are in
            members, band = [], []
            for (distances, index, _, ascending), rows in zip(sources, listed, strict=True):
                if ascending:
                    inside = bisect_left(rows[row], sure)
                    members.append(index[row, :inside])
                    band.append(index[row, inside : bisect_right(rows[row], far)])
                else:
                    members.append(index[row][distances[row] <= far])
            band = np.concatenate(band) if len(band) > 1 else band[0] if band else ()
            if len(band):  # at the radius, up to rounding: decided canonically
                squared = squared_distances(self._columns, states[row % q][None], band[None])
                members.append(band[squared[0] <= self._squared_radius])
            values[row] = self._mean(np.concatenate(members) if len(members) > 1 else members[0])
        if more:
            self._nearest_values(sources, listed, states, more, values)
        return values

    def _nearest_values(self, sources, listed, states, rows, values) -> None:
        """Values of the query points with at least k proposals within reach of the radius.

        When the k-th smallest proposed distance is within the radius and below the (k + 1)-th
        by far more than any rounding, the k nearest proposed are exactly the members (no
        tie, and every other point is farther); the others are settled canonically."""
        k, q = self.k, states.shape[0]
        if len(sources) == 1 and sources[0][3]:  # one tree: its proposals ascend
            distances, index = sources[0][0], sources[0][1]
            kth = [listed[0][row][k - 1] for row in rows]
            beyond = [listed[0][row][k] if len(listed[0][row]) > k else math.inf for row in rows]
            merged = None
        else:
            every = len(rows) == 2 * q  # then no row needs picking
            distances = np.concatenate([s[0] if every else s[0][rows] for s in sources], axis=1)
            index = np.concatenate([s[1] if every else s[1][rows] for s in sources], axis=1)
            merged = np.partition(distances, [k - 1, k] if distances.shape[1] > k else k - 1, 1)
            kth = merged[:, k - 1].tolist()
            beyond = merged[:, k].tolist() if merged.shape[1] > k else [math.inf] * len(rows)
        radius, chosen, others = self.radius, [], []
        for i, (d, after) in enumerate(zip(kth, beyond, strict=True)):
            near = d * (1.0 + REACH_RELATIVE) + REACH_ABSOLUTE
            (chosen if near <= radius and near < after else others).append(i)
        if chosen:
            if merged is None:
                picked = rows if len(chosen) == len(rows) else [rows[i] for i in chosen]
                if len(picked) == 2 * q:
                    members = index[:, :k]  # a view of indices that are not read again
                else:
                    members = index[picked, :k]
            else:
                picked = [rows[i] for i in chosen]
                if len(chosen) == len(rows):
                    members = index[distances <= merged[:, k - 1 : k]]
                else:
                    members = index[chosen][distances[chosen] <= merged[chosen, k - 1][:, None]]
                members = members.reshape(-1, k)  # exactly k per row
            if k < self.k_min:
                values[picked] = self.r_prior
            else:
                members.sort(axis=1)
                totals = self._returns.take(members).cumsum(axis=1)[:, -1]
                values[picked] = (totals + 0.0) / k  # sequential sums from 0.0
        for i in others:
            values[rows[i]] = self._settle(sources, states[rows[i] % q], rows[i])

    def _sources(self, states: np.ndarray) -> list:
        """The proposals for the 2q query points of ``states``, per source: (distances,
        point indices, tree, ascending): distances and indices (2q, width), the distances
        approximate (within 1e-14 relative of the exact ones), inf for no proposal. A tree
        source proposes its k + 1 nearest within reach, in ascending order; ``tree`` is what
        :meth:`_settle` needs to widen the proposal, None if the tree has at most k points
        (then it proposed them all). The scanned buffer proposes its points within the radius
        (``tree`` None: every point that may be a member)."""
        queries = self._query_points(states)
        size = self._count - self._static
        sources = []
        if self._static:
            sources.append(self._tree_source(self._tree, queries, 0))
        if size >= BUFFER_TREE_MIN:
            if self._buffer_tree is None:
                self._buffer_tree = _tree(self._columns[:, self._static : self._count])
            sources.append(self._tree_source(self._buffer_tree, queries, self._static))
        elif size:
            scanned = self._scan_source(states)
            if scanned is not None:
                sources.append(scanned)
        return sources

    def _query_points(self, states: np.ndarray) -> np.ndarray:
        """(2q, dim + 1): the q states with action coordinate 0, then with ACTION_GAP."""
        q = states.shape[0]
        if q == 1:
            queries = self._query_pair.copy()
            queries[:, : self.dim] = states
            return queries
        queries = np.empty((2 * q, self.dim + 1))
        queries[:q, : self.dim] = states
        queries[q:, : self.dim] = states
        queries[:q, self.dim] = 0.0
        queries[q:, self.dim] = ACTION_GAP
        return queries

    def _tree_source(self, tree: cKDTree, queries: np.ndarray, offset: int):
        """A tree's k + 1 nearest within reach (a slightly larger ball than the radius, so
        that no rounding of scipy's can lose an in-radius point)."""
        size = tree.n
        count = min(self.k + 1, size)
        distances, index = tree.query(
            queries, self._nearest[:count], distance_upper_bound=self._reach
        )
        if offset:  # a miss (distance inf) has index size + offset: never read
            index += offset
        return distances, index, (tree, queries, offset) if count > self.k else None, True

    def _scan_source(self, states: np.ndarray):
        """The scanned buffer's in-radius points of each query point's action, padded with
        inf; the distances are the roots of the canonical squared distances. None if no
        buffered point is within the radius of any state: then the buffer holds no member."""
        static, count, dim = self._static, self._count, self.dim
        columns = self._columns[:, static:count]
        q = states.shape[0]
        if q == 1:  # query_one's case, in fewer calls
            squared = squared_distances(columns, states, None)[0]
            near = (squared <= self._squared_radius).nonzero()[0]
            if not near.size:
                return None
            own = (columns[dim, near] > 0) == _ACCEPT_ROW  # (2, n): each row's action
            index = np.empty(own.shape, np.intp)
            index[:] = near + static
            return np.where(own, np.sqrt(squared[near]), np.inf), index, None, False
        picks = []
        for i in range(q):
            squared = squared_distances(columns, states[i : i + 1], None)[0]
            near = (squared <= self._squared_radius).nonzero()[0]
            picks.append((near, squared[near]))
        width = max(near.size for near, _ in picks)
        if not width:
            return None
        distances = np.full((2 * q, width), np.inf)
        index = np.zeros((2 * q, width), dtype=np.intp)
        for i, (near, squared) in enumerate(picks):
            n = near.size
            roots = np.sqrt(squared)
            accept = columns[dim, near] > 0
            index[i, :n] = index[q + i, :n] = near + static
            distances[i, :n] = np.where(accept, np.inf, roots)
            distances[q + i, :n] = np.where(accept, roots, np.inf)
        return distances, index, None, False

    def _settle(self, sources: list, state: np.ndarray, row: int) -> float:
        """The value of one query point from canonical squared distances of its proposals.

        A tree that proposed k + 1 points (the others are at least as far as its (k + 1)-th,
        by its distances) holds no member beyond c, the k-th smallest canonical squared
        distance among them (or the squared radius, if fewer than k are inside). If its
        (k + 1)-th distance exceeds sqrt(c) by more than any rounding, none of the points it
        left out is a member; otherwise (ties and near-ties at the k-th distance) a ball
        query of that reach proposes instead: every point that may be a member."""
        state = state[None, :]
        squared, index = [], []
        for distances, proposed, tree, _ in sources:
            keep = np.isfinite(distances[row])
            points = proposed[row][keep]
            near = squared_distances(self._columns, state, points[None])[0]
            if tree is not None and keep.all():
                c = min(np.partition(near, self.k - 1)[self.k - 1], self._squared_radius)
                reach = _reach(c)
                if not reach < distances[row, self.k]:
                    tree, queries, offset = tree
                    ball = tree.query_ball_point(queries[row], reach)
                    points = np.asarray(ball, dtype=np.intp) + offset
                    near = squared_distances(self._columns, state, points[None])[0]
            squared.append(near)
            index.append(points)
        if len(squared) == 1:
            return self._value(squared[0], index[0])
        return self._value(np.concatenate(squared), np.concatenate(index))

    def _value(self, squared: np.ndarray, index: np.ndarray) -> float:
        """Q of one query point from candidates (canonical squared distances, point indices)
        that hold all its members; candidates beyond the members change nothing."""
        inside = squared <= self._squared_radius
        k = self.k
        if np.count_nonzero(inside) > k:
            kth = np.partition(squared[inside], k - 1)[k - 1]
            members = index[squared <= kth]
        else:
            members = index[inside]
        return self._mean(members)

    def _mean(self, members: np.ndarray) -> float:
        """Q from the members' indices (any order, not modified): their returns summed in
        insertion order."""
        found = members.size
        if found < self.k_min:
            return self.r_prior
        if not found:
            return self._no_member()
        total = float(self._returns.take(np.sort(members)).cumsum()[-1])  # sequential
        return (total + 0.0) / found  # + 0.0: the sum from 0.0 (-0.0 + 0.0 is 0.0)

    def _no_member(self) -> float:
        """Q where no point is a member: r_prior, or 0.0 / 0 (a NaN, by numpy) if k_min <= 0."""
        if self.k_min > 0:
            return self.r_prior
        with np.errstate(invalid="ignore"):
            return float(np.float64(0.0) / np.float64(0))

    # -- state -----------------------------------------------------------------------------

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Everything needed to rebuild this exact Q-function, in insertion order."""
        return {
            "points": self._columns[: self.dim, : self._count].T.copy(),
            "actions": self._actions(),
            "returns": self._returns[: self._count].copy(),
            "static_count": np.array(self._static, dtype=np.int64),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], **params) -> KnnQ:
        q = cls(**params)
        points = np.asarray(arrays["points"], dtype=float).reshape(-1, q.dim)
        count = points.shape[0]
        q._columns = np.empty((q.dim + 1, max(256, count)))
        q._columns[: q.dim, :count] = points.T
        q._columns[q.dim, :count] = ACTION_GAP * np.asarray(arrays["actions"], dtype=bool)
        q._returns = _grow(np.asarray(arrays["returns"], dtype=float), max(256, count))
        q._count = count
        q._static = int(arrays["static_count"])
        if q._static:
            q._tree = _tree(q._columns[:, : q._static])
        return q


def squared_distances(columns: np.ndarray, states: np.ndarray, index) -> np.ndarray:
    """Canonical squared distances, (r, m): row i, column j is the sequential double sum over
    d = 0, 1, ... of (states[i, d] - p_d)^2 for the point p = columns[:, index[i, j]] (or
    columns[:, j] if ``index`` is None). ``columns`` holds points as columns, (>= dim, n)."""
    dim = states.shape[1]
    if index is None:
        terms = columns[:dim, None, :] - states.T[:, :, None]
    else:
        terms = columns[:dim].take(index, axis=1)
        terms -= states.T[:, :, None]
    terms *= terms  # (p - s)^2 is (s - p)^2, bit for bit
    # Reduced over the outer axis, numpy adds the rows one after the other (its pairwise sum
    # applies along the innermost axis only): ((t0 + t1) + t2) + ... (a test checks it).
    return np.add.reduce(terms, axis=0)


def _reach(squared: float) -> float:
    """A distance beyond sqrt(squared) by more than scipy's rounding and ours together."""
    return math.sqrt(max(squared, 0.0)) * (1.0 + REACH_RELATIVE) + REACH_ABSOLUTE


def _largest_square_within(radius: float) -> float:
    """The largest x with sqrt(x) <= radius (sqrt rounds correctly, so it is monotonic)."""
    if radius < 0:
        return -math.inf  # no distance is within
    x = radius * radius
    while math.sqrt(x) > radius:
        x = math.nextafter(x, 0.0)
    while math.sqrt(math.nextafter(x, math.inf)) <= radius:
        x = math.nextafter(x, math.inf)
    return x


def _tree(columns: np.ndarray) -> cKDTree:
    """A kd-tree over the points stored as columns (dim + 1, n)."""
    from scipy.spatial import cKDTree  # here: a c-engine training never needs scipy

    return cKDTree(columns.T.copy(), balanced_tree=False, leafsize=LEAF_SIZE)


def _grow_columns(columns: np.ndarray, capacity: int) -> np.ndarray:
    out = np.empty((columns.shape[0], capacity))
    out[:, : columns.shape[1]] = columns
    return out


def _grow(array: np.ndarray, capacity: int) -> np.ndarray:
    out = np.empty((capacity, *array.shape[1:]))
    out[: len(array)] = array
    return out
