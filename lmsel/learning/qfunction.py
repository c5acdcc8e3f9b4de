"""The k-NN Q-function of the paper (sec. 5.2, "Function Approximation").

One point set per action (reject = 0, accept = 1) of normalised states labelled with
Monte-Carlo returns. ``Q(s, a)`` is the unweighted mean return of the k nearest points of
action a within ``radius`` of s; with fewer than ``k_min`` inside the radius it is ``r_prior``.

Insertion is cheap: each action keeps a static ``scipy.spatial.cKDTree`` plus a buffer of
points added since it was built, searched by brute force. The tree is rebuilt over all points
once the buffer holds more than ``rebuild_fraction`` of the tree's points, so a run of E
episodes rebuilds O(log E) times instead of E times. The split (static count per action) is
part of the saved state, so a resumed run has the same trees as an uninterrupted one.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

REJECT, ACCEPT = 0, 1
ACTIONS = (REJECT, ACCEPT)
BUFFER_TREE_MIN = 2048  # a buffer this large is searched through a kd-tree of its own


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
        self.dim, self.k, self.k_min = dim, k, k_min
        self.radius, self.r_prior, self.rebuild_fraction = radius, float(r_prior), rebuild_fraction
        # Column-major (dim, capacity): the buffer scan reads one contiguous row per dimension.
        self._columns = [np.empty((dim, 64)) for _ in ACTIONS]
        self._returns = [np.empty(64) for _ in ACTIONS]
        self._count = [0, 0]
        self._static = [0, 0]
        self._trees: list[cKDTree | None] = [None, None]
        self._buffer_trees: list[cKDTree | None] = [None, None]

    # -- data ------------------------------------------------------------------------------

    def size(self, action: int) -> int:
        return self._count[action]

    def points(self, action: int) -> np.ndarray:
        """(count, dim) view of the action's points, in insertion order."""
        return self._columns[action][:, : self._count[action]].T

    def returns(self, action: int) -> np.ndarray:
        return self._returns[action][: self._count[action]]

    def insert(self, states: np.ndarray, actions: np.ndarray, returns: np.ndarray) -> None:
        """Add labelled points (rows of ``states``), then rebuild trees whose buffer is full."""
        states = np.asarray(states, dtype=float).reshape(-1, self.dim)
        actions = np.asarray(actions).astype(bool)
        returns = np.asarray(returns, dtype=float)
        for action, mask in ((REJECT, ~actions), (ACCEPT, actions)):
            new = int(mask.sum())
            if not new:
                continue
            count = self._count[action]
            if count + new > len(self._returns[action]):
                capacity = max(2 * len(self._returns[action]), count + new)
                self._columns[action] = _grow_columns(self._columns[action], capacity)
                self._returns[action] = _grow(self._returns[action], capacity)
            self._columns[action][:, count : count + new] = states[mask].T
            self._returns[action][count : count + new] = returns[mask]
            self._count[action] = count + new
            if (
                self._count[action] - self._static[action]
                > self.rebuild_fraction * self._static[action]
            ):
                self._rebuild(action)

    def _rebuild(self, action: int) -> None:
        self._static[action] = self._count[action]
        self._trees[action] = cKDTree(self.points(action).copy(), balanced_tree=False)

    # -- queries ---------------------------------------------------------------------------

    def query(self, states: np.ndarray) -> np.ndarray:
        """Q-values, shape (q, 2): column 0 reject, column 1 accept, for q states."""
        states = np.asarray(states, dtype=float).reshape(-1, self.dim)
        out = np.empty((states.shape[0], 2))
        for action in ACTIONS:
            out[:, action] = self._query_action(action, states)
        return out

    def query_one(self, state: np.ndarray) -> tuple[float, float]:
        """(Q(s, reject), Q(s, accept)) for one state: the decision-time fast path, equal to
        ``query`` (tested) without its batch bookkeeping."""
        state = np.asarray(state, dtype=float)
        return self._query_one(REJECT, state), self._query_one(ACCEPT, state)

    def _query_one(self, action: int, state: np.ndarray) -> float:
        static, count = self._static[action], self._count[action]
        returns = self._returns[action]
        distances = labels = None
        if static:
            distances, index = self._trees[action].query(
                state, k=min(self.k, static), distance_upper_bound=self.radius
            )
            distances = np.atleast_1d(distances)
            inside = distances <= self.radius
            distances, labels = distances[inside], returns[np.atleast_1d(index)[inside]]
        if count > static:
            hits, near = self._buffer_hits(action, state)
            if hits.size:
                near_labels = returns[static + hits]
                if distances is None:
                    distances, labels = near, near_labels
                else:
                    distances = np.concatenate((distances, near))
                    labels = np.concatenate((labels, near_labels))
                if distances.size > self.k:
                    keep = np.argsort(distances, kind="stable")[: self.k]
                    labels = labels[keep]
        if labels is None or labels.size < self.k_min:
            return self.r_prior
        return float(labels.mean())

    def _query_action(self, action: int, states: np.ndarray) -> np.ndarray:
        q = states.shape[0]
        static = self._static[action]
        returns = self._returns[action]
        parts_d, parts_r = [], []
        if static:
            k = min(self.k, static)
            distances, index = self._trees[action].query(
                states, k=k, distance_upper_bound=self.radius
            )
            distances = distances.reshape(q, k)
            index = np.minimum(index.reshape(q, k), static - 1)  # misses carry d = inf
            parts_d.append(distances)
            parts_r.append(returns[index])
        buffered = self._count[action] - static
        if buffered:
            columns = self._columns[action][:, static : self._count[action]]
            squared = np.zeros((q, buffered))
            for dim in range(self.dim):
                squared += np.square(columns[dim][None, :] - states[:, dim, None])
            rows, cols = np.nonzero(squared <= self.radius * self.radius)
            if rows.size:
                # Scatter each state's few in-radius buffer points into a narrow (q, w) block;
                # np.nonzero lists hits row by row, in insertion order.
                per_row = np.bincount(rows, minlength=q)
                rank = np.arange(rows.size) - np.repeat(np.cumsum(per_row) - per_row, per_row)
                width = int(per_row.max())
                distances = np.full((q, width), np.inf)
                labels = np.zeros((q, width))
                distances[rows, rank] = np.sqrt(squared[rows, cols])
                labels[rows, rank] = returns[static + cols]
                parts_d.append(distances)
                parts_r.append(labels)
        if not parts_d:
            return np.full(q, self.r_prior)
        distances = np.concatenate(parts_d, axis=1)
        labels = np.concatenate(parts_r, axis=1)
        if distances.shape[1] > self.k:
            # Stable: ties keep tree results before buffer ones, in insertion order.
            order = np.argsort(distances, axis=1, kind="stable")[:, : self.k]
            distances = np.take_along_axis(distances, order, axis=1)
            labels = np.take_along_axis(labels, order, axis=1)
        inside = np.isfinite(distances)
        found = inside.sum(axis=1)
        sums = np.where(inside, labels, 0.0).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            values = sums / found
        return np.where(found >= self.k_min, values, self.r_prior)

    def _buffer_hits(self, action: int, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Buffer points within the radius of one state: (indices into the buffer in
        insertion order, their distances). A scan for small buffers; above
        BUFFER_TREE_MIN points a kd-tree over the buffer, built once per insert."""
        static, count = self._static[action], self._count[action]
        if count - static >= BUFFER_TREE_MIN:
            tree = self._buffer_trees[action]
            if tree is None:
                tree = cKDTree(self.points(action)[static:count].copy(), balanced_tree=False)
                self._buffer_trees[action] = tree
            hits = np.asarray(tree.query_ball_point(state, self.radius), dtype=np.intp)
            hits.sort()
            columns = self._columns[action][:, static + hits]
            near = np.sqrt(np.square(columns - state[:, None]).sum(axis=0))
            return hits, near
        columns = self._columns[action][:, static:count]
        squared = np.square(columns[0] - state[0])
        for dim in range(1, self.dim):
            squared += np.square(columns[dim] - state[dim])
        hits = (squared <= self.radius * self.radius).nonzero()[0]
        return hits, np.sqrt(squared[hits])

    # -- state -----------------------------------------------------------------------------

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "points_reject": self.points(REJECT).copy(),
            "returns_reject": self.returns(REJECT).copy(),
            "points_accept": self.points(ACCEPT).copy(),
            "returns_accept": self.returns(ACCEPT).copy(),
            "static_counts": np.array(self._static, dtype=np.int64),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], **params) -> KnnQ:
        q = cls(**params)
        for action, name in ((REJECT, "reject"), (ACCEPT, "accept")):
            points, returns = arrays[f"points_{name}"], arrays[f"returns_{name}"]
            count = len(returns)
            q._columns[action] = _grow_columns(np.asarray(points, dtype=float).T, max(64, count))
            q._returns[action] = _grow(np.asarray(returns, dtype=float), max(64, count))
            q._count[action] = count
            static = int(arrays["static_counts"][action])
            if static:
                q._static[action] = static
                q._trees[action] = cKDTree(q.points(action)[:static].copy(), balanced_tree=False)
        return q


def _grow_columns(columns: np.ndarray, capacity: int) -> np.ndarray:
    out = np.empty((columns.shape[0], capacity))
    out[:, : columns.shape[1]] = columns
    return out


def _grow(array: np.ndarray, capacity: int) -> np.ndarray:
    out = np.empty((capacity, *array.shape[1:]))
    out[: len(array)] = array
    return out
