"""Memory bound without surprises: a session at 10x for 30 simulated minutes keeps its memory
flat (a small window), never pauses, and every row is in the run library; a library whose disk
is slower than the data makes the session pause with the reason, never the loop wait."""

from __future__ import annotations

import threading
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from server.realtime.schedule import tick_all
from server.runs.recorder import RunStore
from server.sessions.manager import SessionManager
from sim_core.engine import budget as B

from .helpers import headless, lab_settings, wait_for
from .test_units import FakeClock

PRESET = "exp1-stw"
DT: dict[str, Any] = {"sim.dt": 0.012}  # it balances at 12 ms too: 30 simulated minutes are 150,000 steps


@pytest.mark.integration  # 30 simulated minutes
@pytest.mark.timeout(180)  # about 10 s on a quiet machine
def test_a_session_at_10x_for_30_simulated_minutes_keeps_its_memory_flat(tmp_path: Path) -> None:
    settings = lab_settings(
        tick_hz=30.0,
        resync_threshold=1.0,  # the fake clock moves 0.2 s per tick: no re-sync for that
        log_window=5.0,
        runlib_checkpoint=2.0,
        runlib_path=str(tmp_path / "runs.sqlite"),
    )
    runs = RunStore(settings)
    clock = FakeClock()
    manager = SessionManager(settings, clock=clock, runs=runs)
    s = manager.create("long", preset=PRESET, params=DT, start=True, speed=10.0)
    window = 417  # ceil(5 s / 12 ms)
    buffer_cap = (window + max(window // 2, 1024)) * B.ROW_BYTES
    traced: dict[int, int] = {}
    tick = 0.2  # s of wall clock per tick: 167 steps each
    minute_ticks = 30  # ticks per simulated minute at 10x
    try:
        for i in range(30 * minute_ticks):
            clock.now += tick
            tick_all(manager)
            assert s.sim._log.nbytes <= buffer_cap
            minute = (i + 1) // minute_ticks
            if (i + 1) % minute_ticks == 0 and minute in (20, 30):
                assert runs.flush(timeout=60)  # once the writer caught up
                if minute == 20:
                    tracemalloc.start()  # from here on, every allocation still alive at the end is counted
                traced[minute] = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert s.state == "running" and s.reason is None
    assert s.sim.t >= 1800.0 - 2.0  # the pacer starts one tick back
    assert runs.writer.queued_bytes == 0 and runs.writer.errors == 0
    # flat: what the last 10 minutes allocated and still hold is the window's buffer and small change
    # (the whole log of those 10 minutes would be 50,000 rows x 232 B = 11 MiB)
    assert traced[30] < 2 * 2**20, traced

    # every row left memory into the library, exactly as a headless twin computes them
    s.archive("finished")
    assert runs.flush(timeout=60)
    [run] = [r for r in runs.library.list_runs() if r["session"] == "long"]
    assert (run["steps"], run["lost_rows"], run["reason"]) == (s.sim.k, 0, "finished")
    twin = headless(PRESET, **DT)
    twin.step(s.sim.k)
    stored = runs.library.rows(run["id"])
    assert stored.shape == twin.log.shape and np.array_equal(stored, twin.log, equal_nan=True)
    runs.close()


class SlowLibraryStore(RunStore):
    """A store whose writer cannot write rows until ``gate`` is set (a disk far slower than the data)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.gate = threading.Event()
        self.held_threads: set[int] = set()  # the threads that waited for the disk
        fast = self.library.append_blocks

        def slow(*a: Any, **k: Any) -> None:
            self.held_threads.add(threading.get_ident())
            self.gate.wait(30)  # held until the test lets the disk go
            fast(*a, **k)

        self.library.append_blocks = slow  # type: ignore[method-assign]


def test_a_disk_slower_than_the_data_pauses_the_session_and_never_the_loop(tmp_path: Path) -> None:
    settings = lab_settings(
        tick_hz=60.0,
        log_window=1.0,
        runlib_checkpoint=0.5,
        runlib_queue_bytes=200_000,  # about 860 rows
        runlib_path=str(tmp_path / "runs.sqlite"),
    )
    runs = SlowLibraryStore(settings)
    clock = FakeClock()
    manager = SessionManager(settings, clock=clock, runs=runs)
    s = manager.create("slow", start=True, speed=1.0)  # dt = 1 ms: a window of 1000 rows
    try:
        for _ in range(60 * 8):  # 8 s of the fake clock
            clock.now += 1 / 60
            tick_all(manager)
        queued = runs.writer._queue.qsize()
        assert wait_for(lambda: bool(runs.held_threads), timeout=60)  # the writer is at the disk
        held = set(runs.held_threads)
    finally:
        runs.gate.set()  # the disk catches up
    # the writer is stuck: the session held three windows in memory, then paused saying why
    assert s.state == "paused" and s.reason is not None and "wait in memory for the run library" in s.reason
    assert s.sim.k - s.sim.keep_from <= 3000 and s.sim.log.shape[0] <= 3000
    # no tick waited for the stuck disk: only the writer's thread did
    assert held and threading.get_ident() not in held
    assert queued < 40  # refused checkpoints queued nothing else (480 ticks went by)
    assert runs.flush(timeout=30)  # start again: the run goes on, nothing lost
    s.control("start")
    for _ in range(60 * 2):
        clock.now += 1 / 60
        tick_all(manager)
    assert s.state == "running"
    assert runs.flush(timeout=30)
    s.archive("finished")
    assert runs.flush(timeout=30)
    [run] = [r for r in runs.library.list_runs() if r["session"] == "slow"]
    twin = headless()
    twin.step(run["steps"])
    assert run["lost_rows"] == 0 and run["steps"] == s.sim.k
    assert np.array_equal(runs.library.rows(run["id"]), twin.log, equal_nan=True)
    runs.close()
