"""Progress bars on stderr for the long commands (train, compress), fed from worker processes.

A bar is shown only on a terminal and never with ``--quiet``: it is a view, never an output,
so nothing a command writes depends on it. With ``--jobs`` > 1 the workers send their steps
through a manager queue to a thread of the parent that moves the bar.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Sequence


def progress_bar(total: int, desc: str, quiet: bool, unit: str = "ep"):
    """A tqdm bar of ``total`` steps on stderr; disabled (updates cost nothing) when ``quiet``
    or when stderr is no terminal."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        unit=unit,
        desc=desc,
        disable=quiet or not sys.stderr.isatty(),
        smoothing=0.05,
    )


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

    options = dict(options or {})
    if advance is None:
        return Parallel(n_jobs=jobs, backend="loky")(
            delayed(function)(*args, **options) for args in arguments
        )
    import multiprocessing

    with multiprocessing.Manager() as manager:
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
