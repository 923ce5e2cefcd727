"""The server's one bounded pool for headless work: compare runs in worker processes, tuner children under the same cap.

At most ``max_jobs`` jobs (compare requests and automatic-tuner runs together) run at once,
each holding a :class:`Slot`; one more is refused with 429 and a ``Retry-After`` (s) from
the recent jobs' durations, and a second job of the same kind for the same session with 409.
Compare runs go to a process pool of ``job_workers`` processes (``spawn``ed on first use, so
nothing of the server's threads is inherited), so neither the event loop nor the GIL of the
server waits on them; the tuner already runs in its own child process
(``server/jobs/tuner.py``) and only takes a slot. Stopping the server ends every job at once.
"""

from __future__ import annotations

import asyncio
import math
import statistics
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any, TypeVar

from server.jobs.heavy import WorkerPool
from server.sessions.errors import SessionError

T = TypeVar("T")


class BusyError(SessionError):
    """The server runs its maximum number of headless jobs (HTTP 429 with ``Retry-After``)."""

    status_code = 429

    def __init__(self, message: str, retry_after: int) -> None:
        super().__init__(message)
        self.retry_after = retry_after
        self.headers = {"Retry-After": str(retry_after)}


class StoppingError(SessionError):
    """The server is stopping: no new job (HTTP 503)."""

    status_code = 503


@dataclass(eq=False)
class Slot:
    """One running job: its kind (``compare``, ``tune``), its session (None: none) and start (monotonic s)."""

    kind: str
    owner: str | None
    started: float = field(default_factory=time.monotonic)
    on_stop: Callable[[], None] | None = None  # ends the job when the server stops


class JobPool:
    """The global cap on headless jobs and the process pool of compare runs (see the module docstring)."""

    def __init__(self, max_jobs: int, workers: int, default_retry: float = 2.0) -> None:
        self.max_jobs = max_jobs
        self.workers = workers
        self.default_retry = default_retry
        self.refused = 0
        self._lock = threading.Lock()
        self._active: list[Slot] = []
        self._durations: deque[float] = deque(maxlen=16)
        self._executor: WorkerPool | None = None
        self._stopping = False

    def active(self) -> list[tuple[str, str | None]]:
        """(kind, session) of every running job."""
        with self._lock:
            return [(s.kind, s.owner) for s in self._active]

    def retry_after(self) -> int:
        """Whole seconds a refused client should wait: the recent jobs' median duration (at least 1)."""
        typical = statistics.median(self._durations) if self._durations else self.default_retry
        return max(1, math.ceil(typical))

    def acquire(self, kind: str, owner: str | None = None) -> Slot:
        """A slot for a new job; raises StoppingError (503), SessionError (409: this session
        already runs one of ``kind``) or BusyError (429: the server is at ``max_jobs``)."""
        with self._lock:
            if self._stopping:
                raise StoppingError("the server is stopping")
            if owner is not None and any(s.kind == kind and s.owner == owner for s in self._active):
                raise SessionError(f"session {owner!r} already has a {kind} running; wait for it to end")
            if len(self._active) >= self.max_jobs:
                self.refused += 1
                wait = self.retry_after()
                raise BusyError(
                    f"the server already runs {len(self._active)} headless jobs (IWIP_MAX_JOBS); retry in {wait} s",
                    wait,
                )
            slot = Slot(kind, owner)
            self._active.append(slot)
            return slot

    def release(self, slot: Slot) -> None:
        """The job of ``slot`` ended (idempotent)."""
        with self._lock:
            if slot in self._active:
                self._active.remove(slot)
                self._durations.append(time.monotonic() - slot.started)

    def _pool(self) -> WorkerPool:
        with self._lock:
            if self._stopping:
                raise StoppingError("the server is stopping")
            if self._executor is None:
                self._executor = WorkerPool(self.workers)
            return self._executor

    async def run(self, slot: Slot, fn: Callable[..., T], *args: Any) -> T:
        """Run ``fn(*args)`` in a worker process (picklable function and arguments); releases ``slot``."""
        try:
            future = self._pool().submit(fn, *args)
            try:
                return await asyncio.wrap_future(future)
            except BrokenProcessPool:
                raise StoppingError("the compare worker stopped (the server is stopping)") from None
        finally:
            self.release(slot)

    def shutdown(self) -> None:
        """Refuse new jobs, end the running ones (worker processes terminated, tuners cancelled)."""
        with self._lock:
            self._stopping = True
            executor, self._executor = self._executor, None
            stops = [s.on_stop for s in self._active if s.on_stop is not None]
        for stop in stops:
            stop()
        if executor is not None:
            executor.terminate()
