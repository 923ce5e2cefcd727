"""The OS's name of the calling thread (Linux's ``comm``), so per-thread CPU can be told apart."""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
import threading

PR_SET_NAME = 15  # linux/prctl.h
NAME_BYTES = 15  # the kernel keeps 15 bytes and a NUL


def name_os_thread(name: str | None = None) -> bool:
    """Give the calling thread ``name`` (its Python name by default), cut to 15 bytes, as the
    OS's name (``/proc/<pid>/task/<tid>/comm``, ``top -H``); True when set (Linux only)."""
    if not sys.platform.startswith("linux"):
        return False
    raw = (name if name is not None else threading.current_thread().name).encode("utf-8", "replace")[:NAME_BYTES]
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return bool(libc.prctl(PR_SET_NAME, ctypes.c_char_p(raw), 0, 0, 0) == 0)
    except (OSError, AttributeError):
        return False
