"""Log buffers backed by small pages: no huge-page faults while a run writes its log.

The first write to a page of fresh memory makes the kernel find and zero a page. NumPy asks
for transparent huge pages on large arrays (``MADV_HUGEPAGE``); on this project's 2-core VM
the first write to such a buffer cost 47-64 us per 4 KiB, about 28 ms per 2 MiB huge page,
against 1.5-2 us per 4 KiB with small pages (measured, fresh processes). A 1 kHz log crosses
a huge page every ~9,000 rows, so a live session stalled for tens of milliseconds every few
seconds, and the stepping thread's average cost per tick of 17 rows went from ~10 us to
~60 us. :func:`empty_log` makes a log buffer with small pages (``MADV_NOHUGEPAGE``). It does
not touch the contents, so no number a run produces depends on it; off Linux, or with
``IWIP_SMALL_PAGES=0``, it is plain ``np.empty``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import mmap
import os
import sys
from typing import Any

import numpy as np

MADV_NOHUGEPAGE = getattr(mmap, "MADV_NOHUGEPAGE", 15)  # linux/mman.h
PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096

_madvise: Any = None
if sys.platform.startswith("linux") and os.environ.get("IWIP_SMALL_PAGES", "1") != "0":
    _madvise = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True).madvise
    _madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    _madvise.restype = ctypes.c_int


def enabled() -> bool:
    """True when log buffers get small pages (Linux, unless ``IWIP_SMALL_PAGES=0``)."""
    return _madvise is not None


def empty_log(rows: int, columns: int) -> np.ndarray:
    """``np.empty((rows, columns))`` of float64 backed by small pages (see the module docstring)."""
    buf = np.empty((rows, columns))
    if _madvise is not None and buf.nbytes >= 2 * PAGE:
        start = -(-buf.ctypes.data // PAGE) * PAGE  # the whole pages inside the buffer
        _madvise(start, (buf.ctypes.data + buf.nbytes - start) // PAGE * PAGE, MADV_NOHUGEPAGE)
    return buf
