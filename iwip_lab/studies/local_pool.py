"""A study's local process pool, started early: its fork server loads the compiled core while the study is built."""

from __future__ import annotations

import multiprocessing
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from types import TracebackType
from typing import Any

PRELOAD = "iwip_lab.studies._warm"
"""What the fork server imports before it forks a worker (the compiled kernels, loaded once)."""
BATCH_PRELOAD = "iwip_lab.studies._warm_batch"
"""... the batch kernel only, for a study whose runs keep no log (one run's kernel, 0.3 s to load,
is then loaded by a worker only if a run needs it). A process has one fork server: the preload of
its first pool holds for the later ones (a worker loads what else it needs itself)."""


def _ready() -> bool:
    """A worker's first task: nothing (it is there to start the worker)."""
    return True


class LocalPool:
    """``workers`` local processes forked from a fork server that preloads ``preload`` (a module).

    The fork server and the workers start in a thread at once (starting a worker waits for the
    fork server's preload, 1-2 s of loading the compiled kernels): whatever the caller does next
    (building and validating a study's runs) overlaps it on another core. Use it as a context
    manager; :meth:`submit` as :class:`~concurrent.futures.ProcessPoolExecutor`'s.
    """

    def __init__(self, workers: int, preload: str = PRELOAD) -> None:
        ctx = multiprocessing.get_context("forkserver")
        # The fork server loads the compiled core once; each worker forks from it (and not from
        # this process, which may run threads, e.g. a Dask client's event loop).
        ctx.set_forkserver_preload([preload])
        self.workers = workers
        self._executor = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
        self._started: list[Future[bool]] = []
        self._starter = threading.Thread(target=self._start, name="pool-start", daemon=True)
        self._starter.start()

    def _start(self) -> None:
        self._started.extend(self._executor.submit(_ready) for _ in range(self.workers))

    def submit(self, fn: Any, *args: Any) -> Future[Any]:
        """``fn(*args)`` in a worker."""
        self._starter.join()
        return self._executor.submit(fn, *args)

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self._starter.join()
        self._executor.shutdown(wait=True, cancel_futures=True)
