"""GIL-bound work of requests kept away from the event loop: CSV formatting in a worker process, history encoding gated.

Formatting text holds the GIL (numpy's ``savetxt`` loops in Python, ``json.dumps`` never
lets go inside one call), and every thread that holds it makes the event loop wait at each
tick. CSV exports are formatted by a small process pool (``spawn``ed on first use): the
server only copies each chunk of rows out and the text back, so eight exports at once cost
the loop almost nothing. Other such work (a new client's history) goes through one
server-wide gate, so that at most one thread formats at a time and the loop waits at most
one switch interval or one chunk behind it.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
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
_pool: ProcessPoolExecutor | None = None


def gated(fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` while no other gated work runs."""
    with _gate:
        return fn(*args)


def lower_priority() -> None:
    """In a worker process: yield the CPU to the server's loop (``nice`` +10, where the OS has it)."""
    if hasattr(os, "nice"):
        os.nice(10)


def pool_worker_start() -> None:
    """A pool process's initializer: :func:`lower_priority`, and exit within
    :data:`PARENT_POLL` s once the lab process that started it is gone, even killed with
    SIGKILL (a pool's processes otherwise wait on their queue for ever). A daemon thread that
    only reads ``os.getppid()``."""
    lower_priority()
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(0)  # (nothing of the lab's to save here: its work went with it)

    threading.Thread(target=watch, name="iwip-pool-follow-parent", daemon=True).start()


def _formatter() -> ProcessPoolExecutor:
    global _pool
    with _pool_lock:
        if _pool is None:
            ctx = multiprocessing.get_context("spawn")
            _pool = ProcessPoolExecutor(max_workers=FORMAT_WORKERS, mp_context=ctx, initializer=pool_worker_start)
        return _pool


def iter_csv_offloaded(log: np.ndarray, chunk_rows: int) -> Iterator[str]:
    """The CSV of ``log`` (header first; the bytes of ``sim_core.io.logcsv.iter_csv``), each chunk
    of ``chunk_rows`` rows formatted in the worker process, ``AHEAD`` chunks in flight."""
    yield header()
    pool = _formatter()
    starts = iter(range(0, log.shape[0], chunk_rows))
    pending: deque[Future[str]] = deque()

    def submit() -> None:
        a = next(starts, None)
        if a is not None:
            pending.append(pool.submit(rows_to_csv, np.ascontiguousarray(log[a : a + chunk_rows])))

    try:
        for _ in range(AHEAD + 1):
            submit()
        while pending:
            text = pending.popleft().result()
            submit()
            yield text
    finally:
        for future in pending:
            future.cancel()


def shutdown() -> None:
    """Stop the formatting process (a later export starts a new one)."""
    global _pool
    with _pool_lock:
        pool, _pool = _pool, None
    if pool is not None:
        stop_pool(pool)


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel ``pool``'s pending work and terminate its processes now (a job in flight included)."""
    processes = list(pool._processes.values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
