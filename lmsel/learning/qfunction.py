"""The k-NN Q-function of the paper (sec. 5.2, "Function Approximation").

Normalised states labelled with an action (reject = 0, accept = 1) and a Monte-Carlo return.
``Q(s, a)`` is the unweighted mean return of the k nearest points of action a within
``radius`` of s; with fewer than ``k_min`` inside the radius it is ``r_prior``. Where several
points tie with the k-th nearest (exact duplicates are common: every first sighting of one
step shares its 2-D state), all of them are averaged, so the value never depends on the order
in which a kd-tree happens to return equidistant points.

Layout. The paper keeps one kd-tree per action. Here both actions share one
``scipy.spatial.cKDTree`` over (state, ACTION_GAP * action): the gap of 10 is far beyond any
radius on the unit cube, so no neighbour ever crosses actions and the tree is exactly one tree
per action, but a decision asks for Q(s, reject) and Q(s, accept) in one call.

Insertion is cheap: the tree is static and new points go to a buffer, searched by a scan (or,
above BUFFER_TREE_MIN points, through a kd-tree of its own, built once per insert). The tree is
rebuilt over all points once the buffer holds more than ``rebuild_fraction`` of the tree, so a
run of E episodes rebuilds O(log E) times instead of E times. Points are kept in insertion
order with the tree/buffer split, which is what a policy file or a checkpoint stores, so a
resumed run searches exactly the same structures as an uninterrupted one.

A decision asks for one state (``query_one``, called back from C thousands of times a second
in training and evaluation), and for one state the batch machinery of ``query`` (small-array
numpy calls) cost more than the k-query itself; so it has a path of its own, which returns
the same float64 bits as ``query``: same candidates, same order, same summation layout.
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np
from scipy.spatial import cKDTree

REJECT, ACCEPT = 0, 1
ACTIONS = (REJECT, ACCEPT)
ACTION_GAP = 10.0  # distance between the two actions' copies of the state space
BUFFER_TREE_MIN = 2048  # a buffer this large is searched through a kd-tree of its own
LEAF_SIZE = 32  # measured: 5-10% faster k=50 queries than the default 16
_ACCEPT_ROW = np.array([[False], [True]])  # query_one's query points: reject, then accept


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
        if radius >= ACTION_GAP / 2:
            raise ValueError(f"radius must be below {ACTION_GAP / 2}")
        self.dim, self.k, self.k_min = dim, k, k_min
        self.radius, self.r_prior, self.rebuild_fraction = radius, float(r_prior), rebuild_fraction
        # Column-major (dim + 1, capacity): row `dim` holds ACTION_GAP * action, and the
        # buffer scan reads one contiguous row per dimension.
        self._columns = np.empty((dim + 1, 256))
        self._returns = np.empty(256)
        self._count = 0
        self._static = 0
        self._tree: cKDTree | None = None
        self._buffer_tree: cKDTree | None = None
        # k as the list 1..k + 1 of neighbours to return: scipy then neither builds it per
        # call nor squeezes a k = 1 answer.
        self._nearest = np.arange(1, k + 2)
        # query_one's two query points, (state, 0) and (state, ACTION_GAP), state left zero.
        self._query_pair = np.zeros((2, dim + 1))
        self._query_pair[1, dim] = ACTION_GAP
        # The largest squared distance whose square root is within the radius: sqrt is
        # monotonic, so a scan compares squares and takes the root of the near ones only.
        self._squared_radius = _largest_square_within(radius)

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
        """(Q(s, reject), Q(s, accept)) for one state: what a decision costs.

        Bit-identical to ``query(state[None])[0]``, without the batch machinery (for one
        state it cost more than the k-query itself). The same candidates are taken in the
        same order and the same k values are summed in the same layout, because the float
        sum depends on both: the tree's k + 1 nearest come sorted, so without a buffer
        nothing is merged; a buffer's candidates are merged by the same stable sort, those
        of a scanned buffer only inside the radius (the others are misses, which sort last).
        """
        k, static = self.k, self._static
        size = self._count - static
        buffered = min(k + 1, size) if size >= BUFFER_TREE_MIN else size
        if min(k + 1, static) + buffered <= k:
            # At most k candidates: ``query`` sums them unsorted, tree then buffer. Only a
            # Q-function of about k points gets here, so it asks ``query`` itself.
            if not self._count:
                return self.r_prior, self.r_prior
            row = self.query(np.asarray(state, dtype=float)[None, :])[0]
            return float(row[0]), float(row[1])
        queries = self._query_pair.copy()
        queries[:, : self.dim] = np.asarray(state, dtype=float).reshape(self.dim)
        if static:
            distances, index = self._tree.query(
                queries, self._nearest[: min(k + 1, static)], distance_upper_bound=self.radius
            )
        else:
            distances, index = np.empty((2, 0)), np.empty((2, 0), np.intp)
        if size >= BUFFER_TREE_MIN:
            if self._buffer_tree is None:
                self._buffer_tree = _tree(self._columns[:, static : self._count])
            more, more_index = self._buffer_tree.query(
                queries, self._nearest[:buffered], distance_upper_bound=self.radius
            )
            more_index += static
        elif size:
            more, more_index = self._scan_one(queries)
        else:
            more = None
        if more is not None:  # merged as ``query`` merges: stable, the tree's first
            distances = np.concatenate((distances, more), axis=1)
            index = np.concatenate((index, more_index), axis=1)
            order = np.argsort(distances, axis=1, kind="stable")[:, : k + 1]
            order[1] += distances.shape[1]  # into the flattened (2, width) arrays
            distances, index = distances.take(order), index.take(order)
        # Each query point's first k + 1 candidates, sorted; a scanned buffer's points
        # beyond the radius are left out, so pad with the misses ``query`` lists last.
        listed = distances.tolist()
        if len(listed[0]) <= k:
            for row in listed:
                row += [np.inf] * (k + 1 - len(row))
        return (
            self._value(queries[0], listed[0], index[0]),
            self._value(queries[1], listed[1], index[1]),
        )

    def query(self, states: np.ndarray) -> np.ndarray:
        """Q-values, shape (q, 2): column 0 reject, column 1 accept, for q states.

        Every state is asked of both actions at once: 2q query points (state, 0) and
        (state, ACTION_GAP) go to one k-query of the tree and one of the buffer; the two
        sorted candidate lists are merged (ties: tree first, then insertion order)."""
        states = np.asarray(states, dtype=float).reshape(-1, self.dim)
        q = states.shape[0]
        queries = np.empty((2 * q, self.dim + 1))
        queries[:q, : self.dim] = states
        queries[q:, : self.dim] = states
        queries[:q, self.dim] = 0.0
        queries[q:, self.dim] = ACTION_GAP
        parts = []
        if self._static:
            parts.append(self._k_query(self._tree, queries, self._static, 0))
        if self._count > self._static:
            parts.append(self._buffer_candidates(queries))
        if not parts:
            return np.full((q, 2), self.r_prior)
        distances = np.concatenate([d for d, _ in parts], axis=1)
        index = np.concatenate([i for _, i in parts], axis=1)
        if distances.shape[1] > self.k:
            order = np.argsort(distances, axis=1, kind="stable")[:, : self.k + 1]
            rows = np.arange(2 * q)[:, None]
            distances, index = distances[rows, order], index[rows, order]
        tied = np.zeros(2 * q, dtype=bool)
        if distances.shape[1] > self.k:
            kth = distances[:, self.k - 1]
            tied = (distances[:, self.k] == kth) & (kth <= self.radius)
            distances, index = distances[:, : self.k], index[:, : self.k]
        inside = distances <= self.radius
        found = inside.sum(axis=1)
        sums = np.where(inside, self._returns[index], 0.0).sum(axis=1)
        for row in np.flatnonzero(tied):
            # More points lie at the k-th distance than fit: average them all, so that the
            # answer does not depend on which of the tied points a kd-tree returns first.
            members = self._within(queries[row], int(index[row, self.k - 1]))
            found[row], sums[row] = members.size, self._returns[members].sum()
        with np.errstate(invalid="ignore", divide="ignore"):
            values = np.where(found >= self.k_min, sums / found, self.r_prior)
        return values.reshape(2, q).T

    def _within(self, query: np.ndarray, kth: int) -> np.ndarray:
        """Indices of all points of the query's action at most as far as point ``kth``.

        Membership compares squared distances computed one way for every point (the ball
        query only proposes candidates, from a slightly larger ball), so exact duplicates of
        the k-th point are always in."""
        limit = float(np.square(self._columns[:, kth] - query).sum())
        reach = np.sqrt(limit) * (1.0 + 1e-9) + 1e-12
        candidates = []
        if self._static:
            candidates.append(np.asarray(self._tree.query_ball_point(query, reach), np.intp))
        if self._count > self._static:
            candidates.append(np.arange(self._static, self._count))
        candidates = np.concatenate(candidates)
        squared = np.square(self._columns[:, candidates] - query[:, None]).sum(axis=0)
        return candidates[squared <= limit]

    def _scan_one(self, queries: np.ndarray):
        """The scanned buffer's in-radius candidates for one state's two query points, as
        (distances, indices), each (2, n), or (None, None) if there is none: what
        ``_buffer_candidates`` finds for them, less the points it sets beyond the radius.

        Only the state's coordinates are summed, in the same order: the action coordinate
        adds exactly 0 for a point of the query point's action, and takes the other
        action's points beyond the radius. A squared distance within ``_squared_radius`` is
        one whose root is within the radius, so only the near ones are rooted."""
        static, count, dim = self._static, self._count, self.dim
        columns = self._columns[:, static:count]
        squared = columns[:dim] - queries[0, :dim, None]
        np.square(squared, out=squared)
        squared = np.add.reduce(squared, axis=0)  # row by row: ((d0 + d1) + d2) + ...
        near = (squared <= self._squared_radius).nonzero()[0]
        if not near.size:
            return None, None
        own = (columns[dim, near] > 0) == _ACCEPT_ROW  # (2, n): the query point's action
        index = np.empty(own.shape, np.intp)
        index[:] = near + static
        return np.where(own, np.sqrt(squared[near]), np.inf), index

    def _value(self, query: np.ndarray, distances: list[float], index: np.ndarray) -> float:
        """Q of one query point from its k + 1 first candidates, sorted by distance (misses
        are inf), as ``query`` computes it: the sum runs over k values, those beyond the
        radius as zeros, so that numpy's pairwise summation groups the terms identically."""
        k, radius = self.k, self.radius
        kth = distances[k - 1]
        if kth <= radius and distances[k] == kth:
            members = self._within(query, int(index[k - 1]))
            found, total = members.size, self._returns[members].sum()
        else:
            found = bisect_right(distances, radius, 0, k)  # sorted: the inside ones lead
            if found < self.k_min:
                return self.r_prior
            if found == k:
                total = self._returns[index[:k]].sum()
            else:
                terms = np.zeros(k)
                terms[:found] = self._returns[index[:found]]
                total = terms.sum()
        if found < self.k_min:
            return self.r_prior
        if not found:  # k_min <= 0: 0 / 0 by numpy, as in ``query`` (not math.nan's bits)
            with np.errstate(invalid="ignore"):
                return float(np.float64(total) / np.float64(found))
        return float(total) / found

    def _k_query(self, tree: cKDTree, queries: np.ndarray, size: int, offset: int):
        """(distances, point indices), each (2q, <= k + 1), ascending; misses carry d = inf.
        The extra neighbour reveals a tie at the k-th distance."""
        distances, index = tree.query(
            queries, k=min(self.k + 1, size), distance_upper_bound=self.radius
        )
        distances = distances.reshape(queries.shape[0], -1)
        index = np.minimum(index.reshape(queries.shape[0], -1), size - 1) + offset
        return distances, index

    def _buffer_candidates(self, queries: np.ndarray):
        """The buffer's in-radius candidates for every query point, as (distances, indices).

        Above BUFFER_TREE_MIN points through a kd-tree over the buffer (built once per
        insert); below, by a scan."""
        static, count, dim = self._static, self._count, self.dim
        size = count - static
        if size >= BUFFER_TREE_MIN:
            if self._buffer_tree is None:
                self._buffer_tree = _tree(self._columns[:, static:count])
            return self._k_query(self._buffer_tree, queries, size, static)
        columns = self._columns[:, static:count]
        squared = np.square(columns[0][None, :] - queries[:, 0, None])
        for d in range(1, dim + 1):
            squared += np.square(columns[d][None, :] - queries[:, d, None])
        distances = np.sqrt(squared)
        distances[distances > self.radius] = np.inf
        index = np.broadcast_to(np.arange(static, count), distances.shape)
        return distances, index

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
    return cKDTree(columns.T.copy(), balanced_tree=False, leafsize=LEAF_SIZE)


def _grow_columns(columns: np.ndarray, capacity: int) -> np.ndarray:
    out = np.empty((columns.shape[0], capacity))
    out[:, : columns.shape[1]] = columns
    return out


def _grow(array: np.ndarray, capacity: int) -> np.ndarray:
    out = np.empty((capacity, *array.shape[1:]))
    out[: len(array)] = array
    return out
