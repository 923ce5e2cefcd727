"""The logs' pages mapped ahead of the rows (server/realtime/prefault.py), judged by the kernel's own fault counter."""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import mmap
import os
import re
import sys
from unittest import mock

import numpy as np

from server.realtime import prefault
from server.realtime.prefault import PAGE, Prefaulter, page_span, thread_faults
from server.runs.recorder import RunStore
from server.sessions.manager import SessionManager
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import BASE, K

from .helpers import lab_settings
from .test_loop_units import FakeClock

LINUX = sys.platform.startswith("linux")
# MADV_POPULATE_WRITE came with Linux 5.14: before, the call fails and prefaulting turns itself off
POPULATE = LINUX and tuple(int(n) for n in re.findall(r"\d+", os.uname().release)[:2]) >= (5, 14)


def _write_pages(buffer: np.ndarray, first_page: int, n_pages: int) -> int:
    """Write one float64 into each of ``n_pages`` pages of ``buffer`` from its ``first_page``-th
    whole page; returns the page faults that took."""
    flat = buffer.reshape(-1)
    start = (-buffer.ctypes.data) % PAGE // 8  # the first whole page's first float64
    per_page = PAGE // 8
    before = thread_faults()
    for j in range(first_page, first_page + n_pages):
        flat[start + j * per_page] = 1.0
    return thread_faults() - before


def _fresh_buffer(rows: int) -> np.ndarray:
    """A log buffer of ``rows`` rows in a mapping of its own, its pages not mapped yet and kept
    out of transparent huge pages (numpy asks for those on large arrays, and where the kernel
    finds one, one fault maps 512 pages): every page then faults once when first written."""
    area = mmap.mmap(-1, rows * Lo.N_L * 8)
    if hasattr(mmap, "MADV_NOHUGEPAGE"):
        area.madvise(mmap.MADV_NOHUGEPAGE)
    return np.frombuffer(area, dtype=np.float64).reshape(rows, Lo.N_L)


def _resident(buffer: np.ndarray, first_byte: int, end_byte: int) -> list[bool]:
    """Per whole page of ``buffer``'s bytes ``first_byte ... end_byte``: mapped (``mincore``)."""
    address, length = page_span(buffer, first_byte, end_byte)
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    vec = (ctypes.c_ubyte * (length // PAGE))()
    assert libc.mincore(ctypes.c_void_p(address), ctypes.c_size_t(length), vec) == 0, ctypes.get_errno()
    return [bool(v & 1) for v in vec]


def test_a_page_span_covers_exactly_the_whole_pages_inside_the_bytes() -> None:
    buffer = np.empty((100, Lo.N_L))
    base = buffer.ctypes.data
    for lo, hi in [(0, buffer.nbytes), (17, 9000), (5000, 5001), (-100, 10**9), (4096 * 3, 4096 * 3)]:
        address, length = page_span(buffer, lo, hi)
        lo_c, hi_c = max(0, lo) + base, min(buffer.nbytes, hi) + base
        whole = [p for p in range(lo_c - lo_c % PAGE, hi_c, PAGE) if p >= lo_c and p + PAGE <= hi_c]
        if whole:
            assert (address, length) == (whole[0], len(whole) * PAGE)
        else:
            assert (address, length) == (0, 0)


def test_mapped_pages_take_no_fault_when_written_and_keep_their_contents() -> None:
    pre = Prefaulter(thread=False, ahead=1.0)
    if not POPULATE:  # (elsewhere the call is missing or fails: nothing is mapped, nothing breaks)
        if pre.supported:
            pre.follow("s", np.empty((4000, Lo.N_L)), np.zeros(4, dtype=np.int64), dt=0.001)
            assert pre.map_all() == 0
        assert not pre.supported
        return
    assert pre.supported
    rows_per_s = 1000
    log = _fresh_buffer(4 * rows_per_s)  # four simulated s at dt = 1 ms
    log[:300] = np.arange(300 * Lo.N_L).reshape(300, Lo.N_L)  # rows already written (the run's step 300)
    written = log[:300].copy()
    counters = np.zeros(8, dtype=np.int64)
    counters[K], counters[BASE] = 300, 0
    pre.follow("s", log, counters, dt=1.0 / rows_per_s)
    asked = pre.map_all()
    row_bytes = log.strides[0]
    assert asked > (rows_per_s - 1) * row_bytes - 2 * PAGE  # about one simulated s beyond step 300
    assert pre.map_all() == 0  # nothing new until the run moves on
    np.testing.assert_array_equal(log[:300], written)  # contents untouched
    first_whole = (300 * row_bytes + (-log.ctypes.data) % PAGE) // PAGE + 1
    n_ahead = asked // PAGE - 2
    assert _write_pages(log, first_whole, n_ahead) <= 2  # mapped: (almost) no fault
    beyond = _write_pages(log, first_whole + asked // PAGE + 2, n_ahead)  # not mapped yet
    assert beyond >= 0.8 * n_ahead  # one fault a page: what the loop took before
    counters[K] = 2 * rows_per_s  # the run moved on: the next pass maps on from where it stopped
    assert pre.map_all() > 0


def test_a_replaced_log_is_not_held_and_a_failed_call_stops_the_asking() -> None:
    calls: list[tuple[int, int, int]] = []
    answer = [0]

    def fake(address: int, length: int, advice: int) -> int:
        calls.append((address, length, advice))
        return answer[0]

    pre = Prefaulter(fake, thread=False, ahead=0.5)
    log, counters = np.empty((2000, Lo.N_L)), np.zeros(4, dtype=np.int64)
    pre.follow("s", log, counters, dt=0.001)
    pre.map_all()
    assert calls and calls[0][2] == prefault.MADV_POPULATE_WRITE
    address, length, _ = calls[0]
    assert log.ctypes.data <= address and address + length <= log.ctypes.data + log.nbytes
    del log
    gc.collect()
    calls.clear()
    assert pre.map_all() == 0 and not calls  # the buffer was freed: its entry is dropped
    log2 = np.empty((2000, Lo.N_L))
    pre.follow("s", log2, counters, dt=0.001)
    answer[0] = -1  # (EINVAL: a kernel before 5.14)
    pre.map_all()
    assert not pre.supported
    calls.clear()
    counters[K] = 1500
    pre.follow("t", np.empty((2000, Lo.N_L)), counters, dt=0.001)
    pre.map_all()
    assert not calls


def test_the_loop_writes_a_running_session_s_rows_into_mapped_pages(tmp_path: object) -> None:
    """A session stepped by the lockstep: its log is followed, the pages of its next rows are
    mapped (mincore says so), and one simulated second of rows (55 pages at dt = 1 ms) then
    costs the ticking thread (almost) no faults."""
    pre = Prefaulter(thread=False, ahead=2.0)
    with mock.patch.object(prefault, "_shared", [pre]):
        clock = FakeClock()
        settings = lab_settings(default_session=False, runlib_path=f"{tmp_path}/runs.sqlite")
        runs = RunStore(settings)
        manager = SessionManager(settings, clock=clock, runs=runs)
        try:
            session = manager.create(preset="sim-s1-case1", start=True)

            def one_second() -> int:
                before = thread_faults()
                for _ in range(60):
                    clock.now += 1.0 / 60
                    manager.tick_all()
                return thread_faults() - before

            one_second()
            one_second()  # (the log grown to its window's size: rows now go into fresh pages)
            assert session.sim.kernel_arrays()[-1].shape[0] > 100_000
            faults_before = one_second()
            if not POPULATE:
                pre.map_all()
                assert not pre.supported
                return
            log = session.sim.kernel_arrays()[-1]
            row_bytes = log.strides[0]
            now = (session.sim.k - session.sim.log_start) * row_bytes
            assert pre.map_all() > 0  # the session's current log is followed
            ahead = _resident(log, now + PAGE, now + 1900 * row_bytes)  # (the next 1.9 s of rows)
            assert all(ahead), f"{ahead.count(False)} of {len(ahead)} pages ahead not mapped"
            faults_mapped = one_second()
            assert session.sim.k > 3900
        finally:
            runs.close()
    # (before: one a page, about 55, unless the kernel found huge pages for the log)
    assert faults_mapped <= max(faults_before / 4, 5)
