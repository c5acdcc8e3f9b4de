"""Where pieces run: local worker processes (loky) or a Dask cluster.

Both are used the same way: ``submit(kind, params, inputs)`` returns a future of
``(files, seconds)``; ``wait(futures)`` returns those that finished. A piece is a pure
function of what it is sent (lmsel.reproduce.pieces), so the backend changes where and when
pieces run, never what they compute: the results are bit-identical.

Dask: with no address a LocalCluster of ``jobs`` single-threaded worker processes on this
machine; with ``--scheduler tcp://host:8786`` the cluster behind that scheduler. Its workers
need the same lmsel (and, for the c engine, a C compiler); they need no shared filesystem:
inputs travel with the task (a policy sent to many evaluations is scattered once) and
results come back to this process, which alone writes the store.

Local workers (loky's, and a LocalCluster's) never outlive this process: each runs a
watchdog thread that ends it when its parent is gone (killed with SIGKILL, say), and an
interrupted run (Ctrl-C, SIGTERM) kills them rather than letting them finish pieces nobody
will store. They ignore a terminal's Ctrl-C (lmsel.progress.children_ignore_ctrl_c): this
process alone handles it. One that comes while a LocalCluster starts (seconds) takes effect
once it has started.
"""

from __future__ import annotations

import concurrent.futures
import os
import signal
import threading
import time

from lmsel.errors import UserError, clipped, shown
from lmsel.progress import children_ignore_ctrl_c
from lmsel.reproduce.pieces import run_piece

BACKENDS = ("loky", "dask")
WATCH_SECONDS = 0.5  # how often a worker checks that its parent is alive


def watch_parent(parent: int) -> None:
    """In a worker process: a daemon thread that exits the process (status 1) as soon as
    its parent ``parent`` is no longer its parent (it died; the worker was reparented).
    Polling getppid works everywhere and, unlike prctl(PR_SET_PDEATHSIG), is not fooled by
    the parent's spawning thread ending. Idempotent within a process."""
    if getattr(watch_parent, "started", None) == (os.getpid(), parent):
        return
    watch_parent.started = (os.getpid(), parent)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_SECONDS)
        os._exit(1)

    threading.Thread(target=watch, name="lmsel-parent-watchdog", daemon=True).start()


class LokyBackend:
    name = "loky"

    def __init__(self, jobs: int):
        from joblib.externals.loky import ProcessPoolExecutor

        self.workers = jobs
        # A private executor, not loky's reusable singleton: joblib (training, evaluation in
        # the same process) shares that singleton and breaks on one it did not create
        # ("no attribute '_temp_folder_manager'").
        self._executor = ProcessPoolExecutor(
            max_workers=jobs, initializer=watch_parent, initargs=(os.getpid(),)
        )
        try:
            with children_ignore_ctrl_c():  # the first submit forks every worker
                self._executor.submit(os.getpid)
        except BaseException:  # a Ctrl-C held back while they forked: none is left behind
            self.abort()
            raise

    def describe(self) -> str:
        return f"loky, {self.workers} local worker processes"

    def submit(self, kind: str, params: dict, inputs: dict, key: str):
        return self._executor.submit(run_piece, kind, params, inputs)

    def share(self, key: str, files: dict):
        return files

    def wait(self, futures):
        done, _ = concurrent.futures.wait(futures, return_when=concurrent.futures.FIRST_COMPLETED)
        return done

    def cancel(self, futures) -> None:
        for future in futures:
            future.cancel()

    def close(self) -> None:
        self._executor.shutdown(wait=True)

    def abort(self) -> None:
        """After an interruption: kill the workers (their pieces would never be stored). Each
        is killed here first: loky's shutdown alone left its manager thread waiting for their
        results now and then (1 Ctrl-C in 12 as they started), and the interpreter's exit
        joined that thread for ever."""
        for pid in list(getattr(self._executor, "_processes", {})):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:  # gone already
                pass
        self._executor.shutdown(wait=False, kill_workers=True)


class DaskBackend:
    name = "dask"

    def __init__(self, jobs: int, scheduler: str | None = None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - a dependency, but say what to install
            raise UserError(
                "--backend dask needs dask.distributed: pip install distributed"
            ) from None
        self._cluster = None
        if scheduler is None:
            try:
                # a Ctrl-C while the workers start (seconds) waits until they have
                with children_ignore_ctrl_c():
                    self._cluster = LocalCluster(
                        n_workers=jobs,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=":0",
                        silence_logs=40,
                    )
                self._client = Client(self._cluster)
                # the worker processes are this process's children: end them with it
                self._client.run(watch_parent, os.getpid())
            except BaseException:  # that Ctrl-C, say: no worker is left behind
                if self._cluster is not None:
                    self._cluster.close()
                raise
        else:
            try:
                self._client = Client(scheduler, timeout=15)
            except Exception as exc:  # OSError, a TLS or UCX address without its setup, ...
                raise UserError(
                    f"--scheduler {shown(scheduler)}: cannot connect ({clipped(exc, 160)})"
                ) from None
        self.address = self._client.scheduler.address
        self.workers = max(1, sum(self._client.nthreads().values()))
        self._shared: dict = {}

    def describe(self) -> str:
        where = "LocalCluster" if self._cluster else "cluster"
        return f"dask, {where} at {self.address} with {self.workers} worker threads"

    def submit(self, kind: str, params: dict, inputs: dict, key: str):
        return self._client.submit(run_piece, kind, params, inputs, key=f"{kind}-{key}", pure=False)

    def share(self, key: str, files: dict):
        """A piece's files on the cluster, sent once however many pieces read them."""
        if key not in self._shared:
            # a list, so that the dict travels whole (a dict would be scattered per file)
            self._shared[key] = self._client.scatter([files], hash=False)[0]
        return self._shared[key]

    def wait(self, futures):
        from distributed import wait

        return wait(list(futures), return_when="FIRST_COMPLETED").done

    def cancel(self, futures) -> None:
        self._client.cancel(list(futures))

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()

    def abort(self) -> None:
        """After an interruption: close() stops a LocalCluster's workers."""


def make_backend(name: str, jobs: int, scheduler: str | None = None):
    if name not in BACKENDS:
        raise UserError(f"--backend: must be one of {', '.join(BACKENDS)}, got {shown(name)}")
    if scheduler is not None and name != "dask":
        raise UserError("--scheduler needs --backend dask")
    if jobs < 1:
        raise UserError(f"--jobs: must be at least 1, got {jobs}")
    return LokyBackend(jobs) if name == "loky" else DaskBackend(jobs, scheduler)
