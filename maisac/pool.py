"""Worker processes for ``maisac reproduce``: a pool that stops with its parent, and the signals
that stop it (Ctrl-C, SIGTERM), so that an interrupted sweep leaves no orphan training and its
runs resume from their last checkpoint next time."""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

__all__ = ["log", "worker_pool", "task_results"]


def log(msg: str) -> None:
    """A progress line on stderr, flushed."""
    print(msg, file=sys.stderr, flush=True)


def _exit_with_parent(parent: int) -> None:
    """A worker's initializer: a daemon thread ends the worker (exit status 70) once its parent
    is gone (``os.getppid()`` changes: the parent was killed, even by SIGKILL), so that no
    orphan goes on training; its run resumes from its last checkpoint next time. It also sets
    the worker's allocator as the parent's (`maisac.allocator.keep_freed_memory`)."""
    import threading

    from maisac.allocator import keep_freed_memory

    keep_freed_memory()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(70)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def worker_pool(jobs: int) -> Iterator[ProcessPoolExecutor]:
    """``jobs`` spawned worker processes that stop with the parent.

    A ``KeyboardInterrupt`` in the parent (Ctrl-C; SIGINT or SIGTERM to the parent alone, which
    this turns into one while the pool is open) cancels the tasks not started and terminates
    the workers, whose runs resume from their last checkpoint next time; before, the pool's
    exit waited for every running run to end. A parent killed outright (SIGKILL) takes its
    workers with it within a second (`_exit_with_parent`). Any other exception leaves the
    running tasks to finish, as before (their results are saved), and cancels the rest."""
    import multiprocessing as mp
    import signal
    import threading

    pool = ProcessPoolExecutor(
        jobs,
        mp_context=mp.get_context("spawn"),
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _interrupt) if main else None
    try:
        yield pool
    except KeyboardInterrupt:
        workers = list((getattr(pool, "_processes", None) or {}).values())  # no public API
        pool.shutdown(wait=False, cancel_futures=True)
        for w in workers:
            w.terminate()
        for w in workers:
            w.join(timeout=30)
        log("interrupted: the workers were stopped; the same command resumes their runs")
        raise
    finally:
        if main and previous is not None:  # None: a handler not set from Python, left as is
            signal.signal(signal.SIGTERM, previous)
        pool.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def task_results(
    fn: Callable[..., Any], tasks: Sequence[tuple], jobs: int
) -> Iterator[Iterator[tuple[int, Any]]]:
    """Run ``fn(*task)`` for every task; yields an iterator of ``(index, result)`` pairs.

    With ``jobs`` > 1 (and tasks to do) the tasks run in `worker_pool` processes (``fn`` and its
    arguments must pickle) and the pairs come as the tasks finish; else they run one by one in
    this process, in order, as the iterator is read. Whatever the ``with`` body raises reaches
    the pool: an interrupt stops the workers, any other exception (a task's own included)
    cancels the tasks not started and lets the running ones finish."""
    if jobs > 1 and tasks:
        with worker_pool(jobs) as pool:
            futures = {pool.submit(fn, *task): i for i, task in enumerate(tasks)}
            yield ((futures[fut], fut.result()) for fut in as_completed(futures))
    else:
        yield ((i, fn(*task)) for i, task in enumerate(tasks))
