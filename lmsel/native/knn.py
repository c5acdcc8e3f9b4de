"""The k-NN Q-function in C (``codegen/templates/c/knn.c.j2``), bound with cffi: :class:`CKnnQ`.

Host code, not firmware: the C twin of :class:`lmsel.learning.qfunction.KnnQ`, returning the
same bits (the canonical definition in qfunction.py), with the same insertion buffer and
rebuild rule, so that its static/buffer split, and so its ``to_arrays``, equal KnnQ's after
the same inserts. Its search structure is its own: per action a kd-tree over the static
points whose leaves also take the buffered points (see the template's header). It also
makes eq. 14's decision (``decide``, the twin of ``KnnPolicy.decide_state``).

The C is rendered for one state dimension and compiled with :data:`KNN_FLAGS` into the
compile cache (``lmsel.io.cache_dir()``), keyed by the sources, the flags, the
compiler and Python; a build is written to a temporary folder and renamed into place, so
parallel workers can share it.
"""

from __future__ import annotations

import argparse
import sys
from functools import cache

import numpy as np

from lmsel import __version__
from lmsel.codegen.generate import environment
from lmsel.config import KNN_RADIUS_LIMIT
from lmsel.native.build import (
    SANITIZER_FLAGS,
    compile_cached,
    header_declarations,
    integer_defines,
)

KNN_FLAGS = (
    "-std=c99",
    "-O3",
    "-ffp-contract=off",
    "-fno-fast-math",
    "-Wall",
    "-Wextra",
    "-Werror",
)
# Most static points per kd-tree leaf: measured (benchmarks/bench_qfunction.py, --leaf). Leaves
# of 16 scan fewer points and miss less in callgrind's cache model, but are ~25% slower on
# the machine: a query pays per leaf it enters, and short blocks defeat the prefetcher. From
# 32 to 512 the time is flat (README, Benchmarks); 64 stays.
LEAF_SIZE = 64
FILES = {"lmsel_knn.h": "knn.h.j2", "lmsel_knn.c": "knn.c.j2"}
OK, ERR_MEMORY, ERR_ARGUMENT = 0, -1, -2


def render(dim: int, leaf: int = LEAF_SIZE) -> dict[str, str]:
    """File name -> contents of the C for states of ``dim`` dimensions."""
    if not (isinstance(dim, int) and dim >= 1) or not (isinstance(leaf, int) and leaf >= 1):
        raise ValueError(f"dim and leaf must be positive integers, not {dim!r}, {leaf!r}")
    env = environment()
    return {
        name: env.get_template(template).render(
            file=name, template=template, version=__version__, dim=dim, leaf=leaf
        )
        for name, template in FILES.items()
    }


@cache
def library(dim: int, leaf: int = LEAF_SIZE, sanitize: bool = False):
    """(ffi, lib) of the C for ``dim`` dimensions: compiled, or reused from the cache."""
    flags = KNN_FLAGS + (SANITIZER_FLAGS if sanitize else ())
    files = render(dim, leaf)
    header = files["lmsel_knn.h"]
    declarations = header_declarations(header, "lmsel_knn.h", integer_defines(header))
    module, _ = compile_cached(
        "_lmsel_knn_", files, declarations, "lmsel_knn.h", ("lmsel_knn.c",), flags, sanitize,
        "the k-NN C",
    )  # fmt: skip
    return module.ffi, module.lib


def _check(status: int) -> None:
    if status == ERR_MEMORY:
        raise MemoryError("the k-NN C ran out of memory (the Q-function is unusable now)")
    if status == ERR_ARGUMENT:
        raise ValueError("points must be finite, and 0 <= static_count <= the number of points")
    if status != OK:
        raise RuntimeError(f"the k-NN C returned status {status}")


class CKnnQ:
    """The C twin of :class:`~lmsel.learning.qfunction.KnnQ`: the same parameters, inserts,
    values (bit for bit) and arrays. It refuses non-finite points when they are inserted
    (KnnQ's scipy trees refuse them when they are built). A query uses scratch memory of the
    object, and cffi releases the GIL during the call: one object per thread."""

    def __init__(
        self,
        dim: int,
        k: int = 50,
        k_min: int = 10,
        radius: float = 0.15,
        r_prior: float = 0.0,
        rebuild_fraction: float = 0.1,
        *,
        leaf: int = LEAF_SIZE,
        sanitize: bool = False,
    ):
        if radius >= KNN_RADIUS_LIMIT:  # KnnQ's limit, kept so that both accept the same
            raise ValueError(f"radius must be below {KNN_RADIUS_LIMIT}")
        if k < 1:
            raise ValueError("k must be at least 1")
        self.dim, self.k, self.k_min = dim, k, k_min
        self.radius, self.r_prior, self.rebuild_fraction = radius, float(r_prior), rebuild_fraction
        self._ffi, self._lib = library(dim, leaf, sanitize)
        handle = self._lib.lmsel_knn_new(k, k_min, radius, self.r_prior, rebuild_fraction)
        if handle == self._ffi.NULL:
            raise MemoryError("the k-NN C could not allocate its Q-function")
        self._handle = self._ffi.gc(handle, self._lib.lmsel_knn_free)
        self._out = self._ffi.new("double[2]")

    @property
    def total(self) -> int:
        return int(self._lib.lmsel_knn_total(self._handle))

    @property
    def static_count(self) -> int:
        return int(self._lib.lmsel_knn_static_count(self._handle))

    def _doubles(self, array: np.ndarray):
        return self._ffi.from_buffer("double[]", array)

    def insert(self, states: np.ndarray, actions: np.ndarray, returns: np.ndarray) -> None:
        """Add labelled points, then rebuild the trees if the buffer is full (KnnQ's rule)."""
        states = np.ascontiguousarray(np.asarray(states, dtype=float).reshape(-1, self.dim))
        new = states.shape[0]
        if not new:
            return
        actions = np.ascontiguousarray(np.broadcast_to(np.asarray(actions, dtype=bool), (new,)))
        returns = np.ascontiguousarray(np.broadcast_to(np.asarray(returns, dtype=float), (new,)))
        _check(
            self._lib.lmsel_knn_insert(
                self._handle,
                new,
                self._doubles(states),
                self._ffi.from_buffer("uint8_t[]", actions.view(np.uint8)),
                self._doubles(returns),
            )
        )

    def query_one(self, state: np.ndarray) -> tuple[float, float]:
        """(Q(s, reject), Q(s, accept)), the bits of KnnQ.query_one."""
        state = np.ascontiguousarray(state, dtype=float)
        if state.size != self.dim:
            raise ValueError(f"a state has {self.dim} values, not {state.size}")
        out = self._out
        _check(self._lib.lmsel_knn_query_one(self._handle, self._doubles(state), out))
        return out[0], out[1]

    def query(self, states: np.ndarray) -> np.ndarray:
        """Q-values, shape (q, 2): column 0 reject, column 1 accept."""
        states = np.ascontiguousarray(np.asarray(states, dtype=float).reshape(-1, self.dim))
        values = np.empty((states.shape[0], 2))
        if states.shape[0]:
            _check(
                self._lib.lmsel_knn_query(
                    self._handle, states.shape[0], self._doubles(states), self._doubles(values)
                )
            )
        return values

    def decide(
        self, state: np.ndarray, uniforms, epsilon: float, accept_probability: float
    ) -> tuple[bool, float, float]:
        """Eq. 14 as KnnPolicy.decide_state makes it, with chi_1 = uniforms[1], chi_2 =
        uniforms[2] and the accept probability min(1, M / N_visible): (accept, Q(s, reject),
        Q(s, accept))."""
        state = np.ascontiguousarray(state, dtype=float)
        if state.size != self.dim:
            raise ValueError(f"a state has {self.dim} values, not {state.size}")
        out = self._out
        accept = self._lib.lmsel_knn_decide(
            self._handle,
            self._doubles(state),
            float(uniforms[1]),
            float(uniforms[2]),
            float(epsilon),
            float(accept_probability),
            out,
        )
        _check(min(accept, 0))
        return bool(accept), out[0], out[1]

    def to_arrays(self) -> dict[str, np.ndarray]:
        """KnnQ.to_arrays: points, actions, returns in insertion order, and static_count."""
        n = self.total
        points = np.empty((n, self.dim))
        actions = np.empty(n, dtype=np.uint8)
        returns = np.empty(n)
        if n:
            self._lib.lmsel_knn_export(
                self._handle,
                self._doubles(points),
                self._ffi.from_buffer("uint8_t[]", actions),
                self._doubles(returns),
            )
        return {
            "points": points,
            "actions": actions.astype(np.int8),
            "returns": returns,
            "static_count": np.array(self.static_count, dtype=np.int64),
        }

    @classmethod
    def twin_of(cls, q) -> CKnnQ:
        """``q`` itself if it is a CKnnQ, else the CKnnQ of a KnnQ's parameters and points."""
        if isinstance(q, cls):
            return q
        params = dict(dim=q.dim, k=q.k, k_min=q.k_min, radius=q.radius, r_prior=q.r_prior)
        return cls.from_arrays(q.to_arrays(), **params, rebuild_fraction=q.rebuild_fraction)

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], **params) -> CKnnQ:
        """KnnQ.from_arrays: the same points with the same static/buffer split."""
        q = cls(**params)
        points = np.ascontiguousarray(np.asarray(arrays["points"], dtype=float).reshape(-1, q.dim))
        n = points.shape[0]
        actions = np.ascontiguousarray(np.asarray(arrays["actions"], dtype=bool).reshape(n))
        returns = np.ascontiguousarray(np.asarray(arrays["returns"], dtype=float).reshape(n))
        _check(
            q._lib.lmsel_knn_load(
                q._handle,
                n,
                q._doubles(points),
                q._ffi.from_buffer("uint8_t[]", actions.view(np.uint8)),
                q._doubles(returns),
                int(arrays["static_count"]),
            )
        )
        return q


class EpisodeDecisions:
    """Eq. 14 decided in C for the episodes of the c engine: the ``lmsel_knn_episode`` of a
    :class:`CKnnQ` with its record buffers, handed to the firmware as its external selector.

    The firmware's cffi module is not this one, so ``decide_address`` and ``user_address``
    are plain addresses for the firmware's ffi to cast (one process, one address space).
    Before each episode :meth:`start` points the struct at the episode's uniforms; after it
    :meth:`finish` gives the decisions' states and actions, as KnnPolicy records them."""

    def __init__(self, q: CKnnQ, n_ids: int, scalar: str, record: bool):
        if scalar not in ("float", "double"):
            raise ValueError(f"scalar must be 'float' or 'double', not {scalar!r}")
        ffi, lib = q._ffi, q._lib
        self.q, self.n_ids = q, n_ids
        self.states = np.zeros((max(n_ids, 1), q.dim))
        self.actions = np.zeros(max(n_ids, 1), dtype=np.uint8)
        self._uniforms = None  # the current episode's, alive while the struct points at them
        episode = self.episode = ffi.new("lmsel_knn_episode *")
        episode.q = q._handle
        episode.n_ids = n_ids
        episode.capacity = n_ids if record else 0
        episode.states = ffi.cast("double *", ffi.from_buffer(self.states))
        episode.actions = ffi.cast("uint8_t *", ffi.from_buffer(self.actions))
        function = ffi.addressof(lib, f"lmsel_knn_episode_decide_{scalar}")
        self.decide_address = int(ffi.cast("uintptr_t", function))
        self.user_address = int(ffi.cast("uintptr_t", episode))

    def start(self, uniforms: np.ndarray, epsilon: float, accept_probability: float) -> None:
        """Ready for an episode with these reserved uniforms (n_ids x 3)."""
        self._uniforms = np.ascontiguousarray(uniforms, dtype=float)
        if self._uniforms.shape != (self.n_ids, 3):
            raise ValueError(f"uniforms must be ({self.n_ids}, 3), not {self._uniforms.shape}")
        episode, ffi = self.episode, self.q._ffi
        episode.uniforms = ffi.cast("double *", ffi.from_buffer(self._uniforms))
        episode.epsilon = float(epsilon)
        episode.accept_probability = float(accept_probability)
        episode.count = 0
        episode.status = OK

    def finish(self) -> tuple[list[np.ndarray], list[bool]]:
        """The episode's recorded (states, actions); raises if a decision failed."""
        _check(self.episode.status)
        if not self.episode.capacity:
            return [], []
        count = self.episode.count
        return list(self.states[:count].copy()), [bool(a) for a in self.actions[:count]]


def largest_square_within(radius: float, dim: int = 1) -> float:
    """The C's lmsel_knn_largest_square_within (the twin of qfunction's)."""
    _, lib = library(dim)
    return float(lib.lmsel_knn_largest_square_within(float(radius)))


def selfcheck(points: int, seed: int, sanitize: bool) -> int:
    """A stream of inserts and queries through CKnnQ and KnnQ, compared bit for bit; the
    number of differing values (run under the sanitizers by the test-suite)."""
    from lmsel.learning.qfunction import KnnQ

    rng = np.random.default_rng(seed)
    differing = 0
    for dim, grid in ((4, False), (2, True)):
        params = dict(dim=dim, k=20, k_min=5, radius=0.3, r_prior=-1.5, rebuild_fraction=0.1)
        python, native = KnnQ(**params), CKnnQ(**params, sanitize=sanitize)
        inserted = 0
        while inserted < points:
            n = int(rng.integers(1, 60))
            states = rng.integers(0, 5, (n, dim)) / 4 if grid else rng.random((n, dim))
            actions, returns = rng.random(n) < 0.5, rng.normal(size=n)
            python.insert(states, actions, returns)
            native.insert(states, actions, returns)
            inserted += n
            for state in rng.uniform(-0.1, 1.1, (5, dim)):
                a, b = python.query_one(state), native.query_one(state)
                differing += sum(x.hex() != y.hex() for x, y in zip(a, b, strict=True))
        restored = CKnnQ.from_arrays(native.to_arrays(), **params, sanitize=sanitize)
        states = rng.random((50, dim))
        a, b = restored.query(states), python.query(states)
        differing += int((a.view(np.uint64) != b.view(np.uint64)).sum())
    return differing


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=selfcheck.__doc__)
    parser.add_argument("--points", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sanitize", action="store_true")
    args = parser.parse_args(argv)
    differing = selfcheck(args.points, args.seed, args.sanitize)
    print(f"knn selfcheck: {differing} differing values")
    return 0 if differing == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
