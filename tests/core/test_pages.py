"""Log buffers are backed by small pages (sim_core/engine/pages.py): the kernel's own record says so."""

from __future__ import annotations

import resource
import sys
from pathlib import Path

import numpy as np
import pytest

from sim_core.engine import layout as Lo
from sim_core.engine import pages
from sim_core.engine.kernel import run_steps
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


def _minor_faults() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


@pytest.mark.skipif(not sys.platform.startswith("linux") or not pages.enabled(), reason="Linux madvise")
def test_a_buffer_no_array_views_is_recycled_with_its_pages_present_and_a_run_in_it_is_unchanged() -> None:
    rows = 50_000  # 11.6 MB: 2,832 pages of 4 KiB
    n_pages = rows * 29 * 8 // 4096
    first = pages.empty_log(rows, 29)
    first[:] = np.nan  # its pages touched, and garbage for the run below
    view = first[10:20]
    del first
    other = pages.empty_log(rows, 29)  # a view of the first still held: not handed out again
    assert not np.shares_memory(view, other)
    before = _minor_faults()
    other[:] = 1.0
    assert _minor_faults() - before > n_pages // 2  # fresh pages: each faulted in at its first write
    del view, other
    before = _minor_faults()
    again = pages.empty_log(rows, 29)
    again[:] = 2.0
    assert _minor_faults() - before < n_pages // 10  # a recycled mapping: its pages already present
    assert 0 < pages.pooled_bytes() <= pages.POOL_BYTES
    again[:] = np.nan
    del again
    sim = Simulation({"sim.duration": 30.0})
    sim.run()  # its 30,000 rows (7 MB) in a recycled mapping full of another buffer's values
    want = Simulation({"sim.duration": 30.0})
    p, x, c, s, rng, _ = want.kernel_arrays()
    log = np.zeros((30_000, Lo.N_L))
    assert run_steps(p, x, c, s, rng, 0, 30_000, log) == (30_000, Lo.STATUS_OK)
    np.testing.assert_array_equal(sim.log, log)
