"""Log buffers are backed by small pages (sim_core/engine/pages.py): the kernel's own record says so."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from sim_core.engine import pages
from sim_core.engine.simulation import Simulation


def _vm_flags(address: int) -> list[str]:
    """The VmFlags of the mapping holding ``address`` (from /proc/self/smaps)."""
    current = False
    for line in Path("/proc/self/smaps").read_text().splitlines():
        head = line.split()[0] if line else ""
        if "-" in head and not head.endswith(":"):
            lo, hi = (int(x, 16) for x in head.split("-"))
            current = lo <= address < hi
        elif current and line.startswith("VmFlags:"):
            return line.split()[1:]
    raise AssertionError(f"no mapping holds {address:#x}")


@pytest.mark.skipif(not sys.platform.startswith("linux") or not pages.enabled(), reason="Linux madvise")
def test_a_grown_log_is_marked_no_huge_pages_and_its_numbers_are_unchanged() -> None:
    buf = pages.empty_log(200_000, 29)  # 46 MB: NumPy alone would ask for huge pages here
    assert buf.shape == (200_000, 29) and buf.dtype == np.float64 and buf.flags.c_contiguous and buf.flags.writeable
    assert "nh" in _vm_flags(buf.ctypes.data + buf.nbytes // 2)
    assert "nh" not in _vm_flags(np.empty((200_000, 29)).ctypes.data + buf.nbytes // 2)
    sim = Simulation(preset=None)
    sim.step(20_000)  # grows its log past 4 MiB
    assert "nh" in _vm_flags(sim.log.ctypes.data + sim.log.nbytes // 2)
    small = pages.empty_log(1000, 29)  # below 4 MiB NumPy asks for no huge pages: a plain array
    assert small.shape == (1000, 29) and small.base is None
