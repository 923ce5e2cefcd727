"""GIL-bound work of requests kept away from the event loop: CSV formatting in a worker process, history encoding gated.

Formatting text holds the GIL (numpy's ``savetxt`` loops in Python, ``json.dumps`` never
lets go inside one call), and every thread that holds it makes the event loop wait at each
tick. CSV exports are formatted by a small process pool (``spawn``ed on first use): the
server only copies each chunk of rows out and the text back, so eight exports at once cost
the loop almost nothing. A large stream history is encoded by that process too
(``server/jobs/reads.py``); other such work (a new client's small history) goes through one
server-wide gate, so that at most one thread formats at a time and the loop waits at most
one switch interval or one chunk behind it.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any, TypeVar

import numpy as np

from sim_core.io.logcsv import header, rows_to_csv

T = TypeVar("T")

FORMAT_WORKERS = 1  # processes formatting CSV for the whole server
PARENT_POLL = 0.5  # s between a pool process's looks at whether its lab process is still there
AHEAD = 2  # chunks of one export formatted ahead of the one being sent

_gate = threading.Lock()
_pool_lock = threading.Lock()
_pool: WorkerPool | None = None


def gated(fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` while no other gated work runs."""
    with _gate:
        return fn(*args)


def lower_priority() -> None:
    """In a worker process: yield the CPU to the server's loop (``nice`` +10, where the OS has it)."""
    if hasattr(os, "nice"):
        os.nice(10)


def pool_worker_start(stop: Any = None) -> None:
    """A pool process's initializer: :func:`lower_priority`, and exit within :data:`PARENT_POLL` s
    once the lab process that started it is gone, even killed with SIGKILL (a pool's processes
    otherwise wait on their queue for ever), or once ``stop`` (a ``multiprocessing`` Event, set by
    :meth:`WorkerPool.terminate`) is set. A daemon thread that only reads ``os.getppid()`` and the event."""
    lower_priority()
    parent = os.getppid()

    def watch() -> None:
        # the event is polled, never waited on: a process that dies while waiting on a multiprocessing
        # Event would leave its set() blocked for ever (its Condition counts the dead sleeper)
        while os.getppid() == parent and not (stop is not None and stop.is_set()):
            time.sleep(PARENT_POLL)
        os._exit(0)  # (nothing of the lab's to save here: its work went with it)

    threading.Thread(target=watch, name="iwip-pool-follow-parent", daemon=True).start()


class WorkerPool(ProcessPoolExecutor):
    """A ``spawn`` process pool whose processes run :func:`pool_worker_start`: lower priority,
    gone with the lab process, and ended by :meth:`terminate` (public API only: an Event)."""

    def __init__(self, max_workers: int) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.stop_event = ctx.Event()
        super().__init__(
            max_workers=max_workers, mp_context=ctx, initializer=pool_worker_start, initargs=(self.stop_event,)
        )

    def terminate(self) -> None:
        """Cancel the pending work and end the processes within :data:`PARENT_POLL` s (a job in
        flight included: its future fails with ``BrokenProcessPool``)."""
        self.shutdown(wait=False, cancel_futures=True)
        self.stop_event.set()


def _formatter() -> WorkerPool:
    global _pool
    with _pool_lock:
        if _pool is None:
            _pool = WorkerPool(FORMAT_WORKERS)
        return _pool


def iter_offloaded(fn: Callable[..., T], calls: Iterable[tuple[Any, ...]]) -> Iterator[T]:
    """``fn(*args)`` of every ``args`` of ``calls``, in order, each computed in the worker
    process, ``AHEAD`` calls in flight beyond the one being given (``fn`` and its arguments
    picklable: a module-level function). At most ``AHEAD + 1`` calls and results are held at once."""
    pool = _formatter()
    source = iter(calls)
    pending: deque[Future[T]] = deque()

    def submit() -> None:
        args = next(source, None)
        if args is not None:
            pending.append(pool.submit(fn, *args))

    try:
        for _ in range(AHEAD + 1):
            submit()
        while pending:
            yield pending.popleft().result()
            submit()  # after the part is given: never more than AHEAD + 1 held
    finally:
        for future in pending:
            future.cancel()


def offloaded(fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` computed in the worker process (picklable function and arguments); waits
    for it (call it from a thread, never from the event loop)."""
    return _formatter().submit(fn, *args).result()


def iter_csv_offloaded(log: np.ndarray, chunk_rows: int, system: str | None = None) -> Iterator[str]:
    """The CSV of ``log`` (header first; every column, or ``system``'s columns as
    ``sim_core.io.logcsv.iter_csv``'s), each chunk of ``chunk_rows`` rows formatted in the worker
    process, ``AHEAD`` chunks in flight."""
    yield header(system=system)
    chunks = (np.ascontiguousarray(log[a : a + chunk_rows]) for a in range(0, log.shape[0], chunk_rows))
    yield from iter_offloaded(rows_to_csv, ((rows, system) for rows in chunks))


def shutdown() -> None:
    """Stop the formatting process (a later export starts a new one)."""
    global _pool
    with _pool_lock:
        pool, _pool = _pool, None
    if pool is not None:
        pool.terminate()
