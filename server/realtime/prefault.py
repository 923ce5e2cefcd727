"""Prefaulting: the pages of the sessions' logs mapped ahead of their rows, on a thread of their own.

A session's log is reserved at its window's size with ``np.empty`` (``sim_core.Simulation``),
so its pages are mapped only when rows are first written into them: at 1 kHz a 60 Hz tick
writes 17 rows of ``layout.N_L`` float64, about one 4 KiB page, so the loop took about one page
fault per session and tick, 1-2 us each on this VM (the kernel's trap and a page zeroed, inside
the compiled call that steps the sessions; ``iwip-lab bench --classroom N --profile`` counts
them). The lockstep (``server/realtime/lockstep.py``) has each session's log followed here whenever it
points its table at a new log; a daemon thread looks at every followed log each
:data:`POLL` s and maps the pages from its run's current row to :data:`AHEAD` s of rows beyond
with Linux's ``madvise(MADV_POPULATE_WRITE)`` (5.14 and later: the pages are faulted in as if
written, their contents untouched), with the interpreter lock released, so the loop writes
into pages already there. It changes when pages are mapped, never what a log holds: the
thread reads a run's step counters (a stale read maps a little less or later) and holds only
weak references to the arrays (a strong one during a call), so a replaced or closed log is
freed as before. Memory: at most ``AHEAD`` s of rows per followed log mapped before they are
written (at 1 kHz, 440 kB). Where the call is missing (another system, an older kernel) or
fails, nothing is done and the pages fault as before.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import mmap
import resource
import sys
import threading
import time
import weakref
from collections.abc import Callable, Hashable

import numpy as np

from sim_core.engine.os_thread import name_os_thread
from sim_core.engine.simulation import BASE, K

log = logging.getLogger("iwip.server")

MADV_POPULATE_WRITE = 23  # linux/mman.h (5.14)
POLL = 0.1  # s between the thread's looks at the followed logs (0.5: a fifth of its Python, but the loops took more)
AHEAD = 2.0  # simulated s of rows mapped beyond a run's current step
PAGE = mmap.PAGESIZE  # bytes

Madvise = Callable[[int, int, int], int]
"""``madvise(address, length, advice)``: 0 on success (libc's)."""


def _libc_madvise() -> Madvise | None:
    """libc's ``madvise``, or None off Linux."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        call = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True).madvise
    except (OSError, AttributeError):
        return None
    call.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    call.restype = ctypes.c_int
    return call  # (a CDLL function: the interpreter lock is released during the call)


def page_span(array: np.ndarray, first_byte: int, end_byte: int) -> tuple[int, int]:
    """(address, bytes) of the whole pages inside ``array``'s bytes ``first_byte ... end_byte``
    (clipped to the array; (0, 0) if none): what ``madvise`` may touch without reaching memory
    outside the array."""
    return _span(array.ctypes.data, array.nbytes, first_byte, end_byte)


def _span(base: int, nbytes: int, first_byte: int, end_byte: int) -> tuple[int, int]:
    """:func:`page_span` of the ``nbytes`` bytes at address ``base``."""
    lo, hi = max(0, first_byte), min(nbytes, end_byte)
    start = -(-(base + lo) // PAGE) * PAGE
    end = (base + hi) // PAGE * PAGE
    return (start, end - start) if end > start else (0, 0)


def thread_faults() -> int:
    """Page faults so far (minor and major) of the calling thread (of the process where
    threads are not counted apart): what the loop took writing rows into unmapped pages."""
    usage = resource.getrusage(getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF))
    return usage.ru_minflt + usage.ru_majflt


class _Followed:
    """One log followed: weak references to its buffer and its run's counters, the buffer's
    address, bytes and row bytes (an array's never change), its rows per simulated s, and the
    end (bytes into the buffer) of what is mapped already."""

    __slots__ = ("base", "counters", "mapped_to", "nbytes", "row_bytes", "rows", "rows_per_s")

    def __init__(self, rows: np.ndarray, counters: np.ndarray, rows_per_s: float) -> None:
        self.rows = weakref.ref(rows)
        self.counters = weakref.ref(counters)
        self.base, self.nbytes, self.row_bytes = rows.ctypes.data, rows.nbytes, rows.strides[0]
        self.rows_per_s = rows_per_s
        self.mapped_to = 0


class Prefaulter:
    """The followed logs and the thread that maps their pages ahead (module docstring)."""

    def __init__(
        self, madvise: Madvise | None = None, *, poll: float = POLL, ahead: float = AHEAD, thread: bool = True
    ) -> None:
        """``madvise``: the call (libc's by default); ``poll``: s between passes; ``ahead``:
        simulated s mapped beyond each run's step; ``thread``: False to make passes only by
        :meth:`map_all` (tests)."""
        self._madvise = _libc_madvise() if madvise is None else madvise
        self.poll, self.ahead = poll, ahead  # s (wall), s (simulated)
        self._start = thread
        self._followed: dict[Hashable, _Followed] = {}
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.mapped_bytes = 0  # bytes of pages mapped by successful calls
        self.supported = self._madvise is not None  # False after a failed call: nothing more is asked

    def follow(self, key: Hashable, rows: np.ndarray, counters: np.ndarray, dt: float) -> None:
        """Map the pages of log buffer ``rows`` (C-ordered, 2-D, buffer row = step - ``counters[BASE]``)
        ahead of step ``counters[K]`` from now on, in place of what ``key`` followed; ``dt``: s per row."""
        if not self.supported or rows.ndim != 2 or not rows.flags.c_contiguous or not dt > 0:
            return
        with self._lock:
            self._followed[key] = _Followed(rows, counters, 1.0 / dt)
            if self._thread is None and self._start:
                self._thread = threading.Thread(target=self._run, name="iwip-prefault", daemon=True)
                self._thread.start()

    def map_all(self) -> int:
        """One look at every followed log: the pages ahead of each run mapped; returns the bytes
        asked for. (The thread's pass; tests call it directly.)"""
        call = self._madvise
        asked = 0
        if call is None or not self.supported:
            return asked
        with self._lock:
            followed = list(self._followed.items())
        for key, f in followed:
            rows, counters = f.rows(), f.counters()
            if rows is None or counters is None:  # (the log was replaced or closed)
                with self._lock:
                    if self._followed.get(key) is f:
                        del self._followed[key]
                continue
            if not self.supported:  # (a call failed this pass)
                return asked
            row_bytes = f.row_bytes
            now = (int(counters[K]) - int(counters[BASE])) * row_bytes
            want = now + round(self.ahead * f.rows_per_s) * row_bytes
            address, length = _span(f.base, f.nbytes, max(now, f.mapped_to), want)
            if length and call(address, length, MADV_POPULATE_WRITE) == 0:  # (rows held: alive through the call)
                f.mapped_to = address + length - f.base
                self.mapped_bytes += length
                asked += length
            elif length:  # (EINVAL before Linux 5.14; ENOMEM): stop asking; the pages fault as before
                self.supported = False
                log.info("prefaulting the logs' pages is off: madvise failed (errno %d)", ctypes.get_errno())
            del rows, counters  # (no reference kept between passes)
        return asked

    def _run(self) -> None:
        name_os_thread()
        while self.supported:
            try:
                self.map_all()
            except Exception:  # (never the loop's concern: log it and go on)
                log.exception("prefaulting the logs' pages failed")
            time.sleep(self.poll)


_shared: list[Prefaulter] = []


def shared() -> Prefaulter:
    """The process's prefaulter (made at first use; its thread starts with the first log followed)."""
    if not _shared:
        _shared.append(Prefaulter())
    return _shared[0]
