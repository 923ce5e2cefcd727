"""The library's writer thread: checkpoints handed over without waiting, written in order.

Callers on a real-time thread (the server's loop) :meth:`CheckpointWriter.submit_rows` a
*view* of rows that never change (the simulation's log blocks are never written twice),
and small records (begin, events, metrics, finish). Nothing here blocks the caller: the
queue's rows are bounded by ``max_queue_bytes``; rows beyond that are refused (False) and
the caller keeps them and tries again later. The thread compresses the rows (zlib lets go
of the GIL while it works) and commits each item in its own transaction, so a crash loses
only what was still queued.

A write the disk refuses (full, I/O error, a damaged file: :func:`storage_failure`) is kept
and tried again every ``retry_interval`` s, the items after it waiting behind it (a run's rows
stay in order): :attr:`CheckpointWriter.failure` says since when and why (one log line when
the writes start failing, one when they work again); the queue's bound (``max_queue_bytes``)
is then the budget of rows held in memory for the library.
"""

from __future__ import annotations

import logging
import math
import os
import queue
import sqlite3
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_core.engine.os_thread import name_os_thread
from sim_core.runlib.codec import encode_block
from sim_core.runlib.store import BLOCK_ROWS, RunLibrary

log = logging.getLogger("iwip.runlib")
FLUSH_POLL = 0.05  # s between looks at the writer's failure while a flush waits


def storage_failure(exc: BaseException) -> bool:
    """Is ``exc`` the disk's refusal (full, I/O error, locked, read-only, damaged file), a write
    worth trying again, rather than a request the library refuses (``RunLibraryError``)?"""
    return isinstance(exc, sqlite3.OperationalError | OSError) or type(exc) is sqlite3.DatabaseError


@dataclass(frozen=True)
class WriteFailure:
    """The writes failing now: since when (Unix s) and why (the error's text)."""

    since: float
    error: str


class CheckpointWriter:
    """One thread writing to one :class:`RunLibrary` (see the module docstring)."""

    def __init__(self, library: RunLibrary, max_queue_bytes: int = 256 * 2**20, retry_interval: float = 1.0) -> None:
        self.library = library
        self.max_queue_bytes = int(max_queue_bytes)
        self.retry_interval = float(retry_interval)  # s between tries of a write the disk refused
        self._queue: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self._bytes = 0  # bytes of rows queued and not yet written
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._prune_failing = False
        self.errors = 0
        self.last_error: str | None = None
        self.failure: WriteFailure | None = None  # the disk refuses the writes now (None: they work)
        self.failures = 0  # episodes of failing writes so far
        self.refusals = 0  # tries the disk refused so far (every retry counts)
        self.dropped_rows = 0  # rows given up at close while the disk refused them
        self.written_rows = 0
        self._thread = threading.Thread(target=self._run, name="iwip-runlib-writer", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ submitting (never blocks)
    @property
    def queued_bytes(self) -> int:
        """Bytes of rows waiting to be written, B."""
        return self._bytes

    def submit_rows(self, run_id: str, first_step: int, rows: np.ndarray, final: bool = False) -> bool:
        """Queue ``rows`` (a view that will not change) as steps ``first_step...``; False (nothing
        queued) when that would take the queue beyond ``max_queue_bytes``. ``final`` (a run's
        last rows, when it is archived): accepted while the queue holds less than twice that."""
        if rows.shape[0] == 0:
            return True
        with self._lock:
            bound = 2 * self.max_queue_bytes if final else self.max_queue_bytes
            if self._bytes + rows.nbytes > bound and self._bytes > 0:
                return False
            self._bytes += rows.nbytes
        self._queue.put(("rows", run_id, first_step, rows))
        return True

    def submit(self, method: str, *args: Any, **kwargs: Any) -> None:
        """Queue a small call ``library.<method>(*args, **kwargs)`` (begin_run, add_events, update_run, finish_run...)."""
        self._queue.put(("call", method, args, kwargs))

    def begin_run(self, run_id: str, **kwargs: Any) -> None:
        """Queue :meth:`RunLibrary.begin_run` with this id."""
        self.submit("begin_run", run_id=run_id, **kwargs)

    def add_events(self, run_id: str, events: Sequence[Mapping[str, Any]]) -> None:
        """Queue :meth:`RunLibrary.add_events`."""
        if events:
            self.submit("add_events", run_id, [dict(e) for e in events])

    # ------------------------------------------------------------------ waiting (never on the loop)
    def flush(self, timeout: float | None = None) -> bool:
        """Wait until everything queued before this call is written; False on timeout, or at
        once while the disk refuses the writes (:attr:`failure`)."""
        done = threading.Event()
        self._queue.put(("mark", done))
        end = math.inf if timeout is None else time.monotonic() + timeout
        while not done.wait(min(FLUSH_POLL, max(0.0, end - time.monotonic()))):
            if self.failure is not None or time.monotonic() >= end:
                return False
        return True

    def call(self, fn: Callable[[RunLibrary], Any], timeout: float | None = None) -> Any:
        """Run ``fn(library)`` on the writer thread after what is queued; its result (or exception)."""
        done = threading.Event()
        box: dict[str, Any] = {}
        self._queue.put(("fn", fn, box, done))
        if not done.wait(timeout):
            raise TimeoutError("the run library's writer did not answer in time")
        if "error" in box:
            raise box["error"]
        return box.get("value")

    def close(self, timeout: float = 30.0) -> None:
        """Write what is queued, then stop the thread (a write the disk refuses is tried once
        more, then given up: its rows are counted in :attr:`dropped_rows`)."""
        self._closing.set()
        self._queue.put(None)
        self._thread.join(timeout)

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        _lower_priority()
        name_os_thread()
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                self._until_written(item)
            except Exception as exc:  # a write refused: say so, count it, keep the thread alive
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                log.exception("run library: %s failed", item[0])

    def _until_written(self, item: tuple[Any, ...]) -> None:
        """Do ``item``; while the disk refuses it, try again every ``retry_interval`` s (once
        more when closing, then give it up), saying so once per episode."""
        while True:
            try:
                self._do(item)
            except Exception as exc:
                if not storage_failure(exc):
                    raise
                self._failing(exc)
                if self._closing.wait(self.retry_interval) and not self._try_once_more(item):
                    return
                continue
            if self.failure is not None:
                log.warning(
                    "run library: writes work again after %.1f s (%s); the rows held in memory are written",
                    time.time() - self.failure.since,
                    self.library.path,
                )
                self.failure = None
            return

    def _try_once_more(self, item: tuple[Any, ...]) -> bool:
        """Closing: one last try of ``item``; False (given up, its rows counted) if it fails again."""
        try:
            self._do(item)
            return True
        except Exception as exc:
            if not storage_failure(exc):
                raise
            if item[0] == "rows":
                self.dropped_rows += int(item[3].shape[0])
                self._release(item[3])
            log.warning("run library: %s given up at close: %s", item[0], exc)
            return False

    def _failing(self, exc: BaseException) -> None:
        """A write the disk refused: the episode's one log line when it starts."""
        self.refusals += 1
        if self.failure is None:
            self.failures += 1
            self.failure = WriteFailure(since=time.time(), error=f"{exc}")
            log.error(
                "run library: writes to %s fail (%s: %s); rows are held in memory up to %d B and written "
                "when it works again, tried every %g s",
                self.library.path,
                type(exc).__name__,
                exc,
                self.max_queue_bytes,
                self.retry_interval,
            )

    def _do(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "rows":
            _, run_id, first_step, rows = item
            blobs = [
                (first_step + a, min(BLOCK_ROWS, rows.shape[0] - a), encode_block(rows[a : a + BLOCK_ROWS]))
                for a in range(0, rows.shape[0], BLOCK_ROWS)
            ]
            try:
                self.library.append_blocks(run_id, first_step, rows.shape[1], blobs)
            except Exception as exc:
                if not storage_failure(exc):
                    self._release(rows)  # refused for good (a disk's refusal keeps them: tried again)
                raise
            self._release(rows)
            self.written_rows += rows.shape[0]
            try:
                if self.library.max_bytes is not None and self.library.total_bytes() > self.library.max_bytes:
                    self.library.prune()
                self._prune_failing = False
            except Exception as exc:  # the rows are written: the pruning is tried again after the next rows
                if not storage_failure(exc):
                    raise
                if not self._prune_failing:  # one line while it keeps failing
                    log.error(
                        "run library: pruning %s fails (%s); tried again after each checkpoint", self.library.path, exc
                    )
                self._prune_failing = True
        elif kind == "call":
            _, method, args, kwargs = item
            getattr(self.library, method)(*args, **kwargs)
        elif kind == "mark":
            item[1].set()
        elif kind == "fn":
            _, fn, box, done = item
            try:
                box["value"] = fn(self.library)
            except Exception as exc:
                box["error"] = exc
            finally:
                done.set()

    def _release(self, rows: np.ndarray) -> None:
        with self._lock:
            self._bytes -= rows.nbytes


def _lower_priority() -> None:
    """This thread only (Linux: a thread is a task of its own): nice +10, so compressing a fast
    run's rows yields the CPU to the real-time loop and the requests on a busy machine."""
    if sys.platform.startswith("linux") and hasattr(os, "setpriority"):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
        except OSError as exc:  # not permitted here: the writer runs at normal priority
            log.warning("run library writer: could not lower its priority: %s", exc)
