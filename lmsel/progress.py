"""Worker processes for ``--jobs``, and progress bars on stderr for the long commands (train,
compress), fed from those workers.

A bar is shown only on a terminal and never with ``--quiet``: it is a view, never an output,
so nothing a command writes depends on it. With ``--jobs`` > 1 the workers send their steps
through a manager queue to a thread of the parent that moves the bar.

Ctrl-C is the parent's alone. A terminal sends SIGINT to its whole foreground process group,
workers included, and a worker still importing printed its traceback beneath the parent's
one line. So workers start with SIGINT ignored (:func:`children_ignore_ctrl_c`), and the
parent, interrupted, kills them (joblib's abort).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Sequence


def progress_bar(total: int, desc: str, quiet: bool, unit: str = "ep"):
    """A tqdm bar of ``total`` steps on stderr; disabled (updates cost nothing) when ``quiet``
    or when stderr is no terminal."""
    from tqdm import tqdm

    class Bar(tqdm):
        # No monitor thread (tqdm starts one even for a disabled bar): it would not block
        # SIGINT, so children_ignore_ctrl_c could not hold a Ctrl-C back while workers start.
        # It only refreshes a bar left without updates for maxinterval (10 s).
        monitor_interval = 0

    return Bar(
        total=total,
        unit=unit,
        desc=desc,
        disable=quiet or not sys.stderr.isatty(),
        smoothing=0.05,
    )


@contextlib.contextmanager
def children_ignore_ctrl_c():
    """The processes started inside begin with SIGINT ignored, and stay so: an ignored signal
    survives fork and exec, and Python keeps one it inherits ignored (it installs its
    KeyboardInterrupt handler only over the default).

    This process ignores it meanwhile too, with SIGINT blocked in this thread first: Linux
    never discards a signal blocked where it is sent, so a Ctrl-C inside stays pending, and
    is raised as the block ends (handler back, then unblocked). Threads started inside
    inherit the block. A thread that does not block it would take a Ctrl-C and drop it:
    - one that existed before (tqdm's monitor did): then nothing is ignored, the workers
      take their Ctrl-C as before (they may print tracebacks, but none is lost);
    - this one, unblocked by code inside: Python's multiprocessing resource tracker does
      that when it starts (3.11 unblocks SIGINT, whatever the mask was; measured: the Ctrl-C
      was lost), and spawning workers starts it, so it is started here first.
    Outside the main thread (where Python forbids changing handlers), or with a handler
    Python did not install, it does nothing.
    """
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or previous is None:
        yield
        return
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    if _another_thread_takes_sigint():  # it could drop a Ctrl-C: workers take theirs, then
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        yield
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def _another_thread_takes_sigint() -> bool:
    """Whether a thread of this process other than the calling one leaves SIGINT unblocked
    (Linux: /proc/self/task/*/status); True where that cannot be read."""
    bit = 1 << (signal.SIGINT - 1)
    try:
        tasks = [int(task) for task in os.listdir("/proc/self/task")]
    except (OSError, ValueError):
        return True
    for task in tasks:
        if task == threading.get_native_id():
            continue
        try:
            with open(f"/proc/self/task/{task}/status") as status:
                blocked = next(
                    int(line.split()[1], 16) for line in status if line.startswith("SigBlk:")
                )
        except (OSError, StopIteration, ValueError, IndexError):
            continue  # the thread has ended meanwhile
        if not blocked & bit:
            return True
    return False


def start_workers(jobs: int) -> None:
    """Start the ``jobs`` loky workers every ``Parallel(n_jobs=jobs, backend="loky")`` of
    this process reuses, ignoring Ctrl-C (:func:`children_ignore_ctrl_c`). joblib forks them
    while it dispatches the first tasks, before ``Parallel`` returns a generator: the block
    lasts those forks (milliseconds), not the workers' imports (most of a second)."""
    from joblib import Parallel, delayed

    started = None
    try:
        with children_ignore_ctrl_c():
            started = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")(
                delayed(os.getpid)() for _ in range(jobs)
            )
        for _ in started:  # interruptible again
            pass
    except BaseException:  # Ctrl-C, held back or not
        if started is not None:  # else joblib warns at exit of tasks "not used"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                started.close()
        raise


class QueueProgress:
    """A picklable progress callback for a worker process: its arguments go to the queue."""

    def __init__(self, queue):
        self.queue = queue

    def __call__(self, *message) -> None:
        self.queue.put(message)


def parallel(
    jobs: int,
    function: Callable,
    arguments: Sequence[tuple],
    advance: Callable | None,
    options: dict | None = None,
) -> list:
    """``function(*args, **options, progress=...)`` for each args of ``arguments`` on ``jobs``
    loky workers, results in order. Each call's ``progress(*message)`` reaches
    ``advance(*message)`` in this process; with ``advance`` None the calls get no progress."""
    from joblib import Parallel, delayed  # here: a one-process command does not import it

    start_workers(jobs)
    options = dict(options or {})
    if advance is None:
        return Parallel(n_jobs=jobs, backend="loky")(
            delayed(function)(*args, **options) for args in arguments
        )
    import multiprocessing

    # spawned, not forked: a forked manager would inherit every open file of this process,
    # the --out folder's hold (io.folder_held) among them, and outlive a killed parent with it
    with multiprocessing.get_context("spawn").Manager() as manager:
        queue = manager.Queue()

        def consume() -> None:
            while (message := queue.get()) is not None:
                advance(*message)

        reader = threading.Thread(target=consume, daemon=True)
        reader.start()
        try:
            return Parallel(n_jobs=jobs, backend="loky")(
                delayed(function)(*args, **options, progress=QueueProgress(queue))
                for args in arguments
            )
        finally:
            queue.put(None)
            reader.join()
