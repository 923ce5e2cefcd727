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
"""

from __future__ import annotations

import mmap
import os

import numpy as np

SMALL = 4 << 20  # bytes: below this NumPy asks for no huge pages, so np.empty is kept
_NO_HUGE = getattr(mmap, "MADV_NOHUGEPAGE", None) if os.environ.get("IWIP_SMALL_PAGES", "1") != "0" else None


def enabled() -> bool:
    """True when large log buffers get small pages (Linux, unless ``IWIP_SMALL_PAGES=0``)."""
    return _NO_HUGE is not None and hasattr(mmap, "MAP_PRIVATE")


def empty_log(rows: int, columns: int) -> np.ndarray:
    """An uninitialised C-ordered float64 array of ``rows`` x ``columns`` (see the module docstring)."""
    nbytes = rows * columns * 8
    advice = _NO_HUGE
    if nbytes < SMALL or advice is None or not enabled():
        return np.empty((rows, columns))
    mapping = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    mapping.madvise(advice)
    return np.frombuffer(mapping, dtype=np.float64).reshape(rows, columns)
