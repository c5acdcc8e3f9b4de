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
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

REJECT, ACCEPT = 0, 1
ACTIONS = (REJECT, ACCEPT)
ACTION_GAP = 10.0  # distance between the two actions' copies of the state space
BUFFER_TREE_MIN = 2048  # a buffer this large is searched through a kd-tree of its own
LEAF_SIZE = 32  # measured: 5-10% faster k=50 queries than the default 16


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
        """(Q(s, reject), Q(s, accept)) for one state: what a decision costs."""
        row = self.query(np.asarray(state, dtype=float)[None, :])[0]
        return float(row[0]), float(row[1])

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
