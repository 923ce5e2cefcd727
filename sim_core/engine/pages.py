"""Log buffers backed by small pages: no huge-page faults while a run writes its log.

The first write to a page of fresh memory makes the kernel find and zero a page. NumPy asks
for transparent huge pages on arrays of 4 MiB and more (``MADV_HUGEPAGE``); on this project's
2-core VM the first write to such a buffer cost 47-64 us per 4 KiB, about 28 ms per 2 MiB
huge page, against 1.5-2 us per 4 KiB with small pages (measured, fresh processes). A 1 kHz
log crosses a huge page every ~9,000 rows, so a live session stalled for tens of
milliseconds every few seconds, and its stepping cost per tick of 17 rows went from ~10 us
to ~60 us on average. :func:`empty_log` maps a large log buffer itself, private and
anonymous, with ``MADV_NOHUGEPAGE``; the mapping is freed with the last array viewing it.
Smaller buffers (which get no huge pages) and systems without ``madvise`` get plain
``np.empty``. The contents are never touched here, so no number a run produces depends on it.

Recycled mappings: even small pages cost about 2 us each at the first write (a 60 s log at
1 kHz, 13.9 MB, 6-8 ms: as long as the bare loop's 60,000 steps). A mapping of at most
:data:`POOL_BYTES` is remembered, and once no array views it any more (its reference count
says so) the next buffer that fits is cut from it, its pages already present: a process that
runs many runs (a sweep's worker, the server) pays the page faults once. At most
:data:`POOL_BYTES` are held in all; a buffer's old contents are never read (the kernel writes
a row before anyone is shown it).
"""

from __future__ import annotations

import mmap
import os
import sys
import threading

import numpy as np

SMALL = 4 << 20  # bytes: below this NumPy asks for no huge pages, so np.empty is kept
_NO_HUGE = getattr(mmap, "MADV_NOHUGEPAGE", None) if os.environ.get("IWIP_SMALL_PAGES", "1") != "0" else None


POOL_BYTES = 64 << 20  # bytes: the most the recycled mappings hold in all (and the largest one recycled)
_pool: list[mmap.mmap] = []  # mappings made here, free once only this list refers to them
_pool_lock = threading.Lock()


def enabled() -> bool:
    """True when large log buffers get small pages (Linux, unless ``IWIP_SMALL_PAGES=0``)."""
    return _NO_HUGE is not None and hasattr(mmap, "MAP_PRIVATE")


def empty_log(rows: int, columns: int) -> np.ndarray:
    """An uninitialised C-ordered float64 array of ``rows`` x ``columns`` (see the module docstring)."""
    nbytes = rows * columns * 8
    advice = _NO_HUGE
    if nbytes < SMALL or advice is None or not enabled():
        return np.empty((rows, columns))
    mapping = _recycled(nbytes)
    if mapping is None:
        mapping = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
        mapping.madvise(advice)
        _remember(mapping)
    return np.frombuffer(mapping, dtype=np.float64, count=rows * columns).reshape(rows, columns)


def _recycled(nbytes: int) -> mmap.mmap | None:
    """The smallest remembered mapping of at least ``nbytes`` that no array views, or None."""
    with _pool_lock:
        best = -1
        for i in range(len(_pool)):
            # 2 references: the list's and getrefcount's argument (an array viewing it holds a third)
            if sys.getrefcount(_pool[i]) <= 2 and len(_pool[i]) >= nbytes:
                if best < 0 or len(_pool[i]) < len(_pool[best]):
                    best = i
        return _pool[best] if best >= 0 else None


def _remember(mapping: mmap.mmap) -> None:
    """Keep ``mapping`` for reuse if it fits in :data:`POOL_BYTES` with those held, dropping free
    ones (largest first) to make room."""
    size = len(mapping)
    if size > POOL_BYTES:
        return
    with _pool_lock:
        held = sum(len(m) for m in _pool)
        free = sorted((i for i in range(len(_pool)) if sys.getrefcount(_pool[i]) <= 2), key=lambda i: -len(_pool[i]))
        drop: set[int] = set()
        for i in free:
            if held + size <= POOL_BYTES:
                break
            held -= len(_pool[i])
            drop.add(i)
        if held + size > POOL_BYTES:
            return
        _pool[:] = [m for i, m in enumerate(_pool) if i not in drop]
        _pool.append(mapping)


def pooled_bytes() -> int:
    """Bytes of the mappings remembered for reuse (in use or free)."""
    with _pool_lock:
        return sum(len(m) for m in _pool)
