"""Run a plan: every piece not yet in the store, each as soon as its inputs are.

Ready pieces go to the backend in priority order (calibrations, then training runs, which
everything else waits for, then compressions, then evaluations of learned policies, then
the heuristics' evaluations, which nothing waits for), at most two per worker in flight so
that the order matters. Each result is stored the moment it arrives: an interrupted run
loses only the pieces in flight, and the next run starts from the store.
"""

from __future__ import annotations

import heapq
import sys
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field

from lmsel import __version__
from lmsel.reproduce.plan import Plan
from lmsel.reproduce.store import Store, code_fingerprint

PHASES = {
    "calibrate": "calibration",
    "gain-threshold": "calibration",
    "train": "training",
    "compress": "compression",
    "decisions": "compression",
    "evaluate": "evaluation",
}


def _priority(piece) -> int:
    if piece.kind == "evaluate":
        return 4 if piece.params["policy"]["kind"] == "heuristic" else 3
    return {"calibrate": 0, "gain-threshold": 0, "train": 1, "compress": 2, "decisions": 3}[
        piece.kind
    ]


@dataclass
class RunLog:
    """What this invocation did: pieces computed and found, worker seconds and wall spans."""

    backend: str = ""
    computed: Counter = field(default_factory=Counter)  # phase -> pieces computed now
    cached: Counter = field(default_factory=Counter)  # phase -> pieces found in the store
    worker_seconds: Counter = field(default_factory=Counter)  # phase -> summed piece time
    first_start: dict = field(default_factory=dict)  # phase -> seconds since the start
    last_end: dict = field(default_factory=dict)
    wall_seconds: float = 0.0

    def to_dict(self) -> dict:
        phases = sorted(set(self.computed) | set(self.cached))
        return {
            "backend": self.backend,
            "wall_seconds": self.wall_seconds,
            "phases": {
                phase: {
                    "computed": self.computed[phase],
                    "cached": self.cached[phase],
                    "worker_seconds": self.worker_seconds[phase],
                    "wall_span_seconds": (
                        self.last_end[phase] - self.first_start[phase]
                        if phase in self.last_end
                        else 0.0
                    ),
                }
                for phase in phases
            },
        }


def execute(plan: Plan, store: Store, backend, on_stored=None, quiet: bool = False) -> RunLog:
    """Compute every missing piece of ``plan`` on ``backend`` into ``store``.

    ``on_stored(piece)`` is called after each piece is stored (progress; tests interrupt
    through it)."""
    log = RunLog(backend=backend.describe())
    start = time.perf_counter()
    order = {key: i for i, key in enumerate(plan.pieces)}
    done = {key for key, p in plan.pieces.items() if store.has(p.kind, key)}
    for key in done:
        log.cached[PHASES[plan.pieces[key].kind]] += 1
    dependents = defaultdict(list)
    for key, piece in plan.pieces.items():
        for child in piece.inputs.values():
            dependents[child.key].append(key)
    missing = len(plan.pieces) - len(done)

    ready: list = []
    queued: set = set()

    def offer(key: str) -> None:
        piece = plan.pieces[key]
        if key in done or key in queued:
            return
        if all(c.key in done for c in piece.inputs.values()):
            queued.add(key)
            heapq.heappush(ready, (_priority(piece), order[key], key))

    for key in plan.pieces:
        offer(key)
    in_flight: dict = {}
    limit = 2 * backend.workers
    finished = 0
    try:
        while ready or in_flight:
            while ready and len(in_flight) < limit:
                _, _, key = heapq.heappop(ready)
                piece = plan.pieces[key]
                inputs = {
                    role: backend.share(child.key, store.read(child.kind, child.key))
                    for role, child in piece.inputs.items()
                }
                phase = PHASES[piece.kind]
                log.first_start.setdefault(phase, time.perf_counter() - start)
                in_flight[backend.submit(piece.kind, piece.params, inputs, key)] = key
            for future in backend.wait(list(in_flight)):
                key = in_flight.pop(future)
                piece = plan.pieces[key]
                files, seconds = future.result()
                store.write(
                    piece.kind,
                    key,
                    files,
                    {
                        "kind": piece.kind,
                        "params": piece.params,
                        "inputs": {role: c.key for role, c in piece.inputs.items()},
                        "seconds": seconds,
                        "lmsel_version": __version__,
                        "code": code_fingerprint(),
                        "backend": backend.name,
                    },
                )
                done.add(key)
                phase = PHASES[piece.kind]
                log.computed[phase] += 1
                log.worker_seconds[phase] += seconds
                log.last_end[phase] = time.perf_counter() - start
                finished += 1
                if not quiet and sys.stderr.isatty():
                    print(f"\r  {finished}/{missing} pieces", end="", file=sys.stderr)
                if on_stored is not None:
                    on_stored(piece)
                for dependent in dependents[key]:
                    offer(dependent)
    except BaseException:
        backend.cancel(list(in_flight))
        raise
    finally:
        log.wall_seconds = time.perf_counter() - start
        if not quiet and sys.stderr.isatty() and finished:
            print(file=sys.stderr)
    if len(done) != len(plan.pieces):  # pragma: no cover - a plan whose inputs form a cycle
        raise RuntimeError("plan has pieces whose inputs never finish")
    return log
