"""The lockstep path (server/lockstep.py) gives the numbers of the per-session path and of a headless replay."""

from __future__ import annotations

import gc
import threading
import weakref
from collections.abc import Iterator
from typing import Any
from unittest import mock

import pytest

from server import lockstep
from server.manager import SessionManager
from server.runlib import RunStore
from server.session import Session
from sim_core import layout as Lo
from sim_core.simulation import replay

from .helpers import lab_settings, same
from .test_loop_units import FakeClock


class _Held:
    """Another thread holding a session's lock (a request in the middle of a change)."""

    def __init__(self, session: Session) -> None:
        self._got, self._release = threading.Event(), threading.Event()
        self._thread = threading.Thread(target=self._hold, args=(session,), daemon=True)
        self._thread.start()
        assert self._got.wait(5)

    def _hold(self, session: Session) -> None:
        with session.lock:
            self._got.set()
            self._release.wait(5)

    def release(self) -> None:
        self._release.set()
        self._thread.join(5)


def _drive(use_lockstep: bool, tmp: str) -> tuple[list[Session], int, int]:
    """One scripted class on a fake clock; returns its sessions, steps taken in lockstep, all steps."""
    clock = FakeClock()
    settings = lab_settings(default_session=False, lockstep=use_lockstep, runlib_path=f"{tmp}/{use_lockstep}.sqlite")
    runs = RunStore(settings)
    manager = SessionManager(settings, clock=clock, runs=runs)
    plain = manager.create(preset="sim-s1-case1", start=True)
    falls = manager.create(preset="exp2-stw", start=True)  # dt 6 ms, pushed over below
    diverges = manager.create(preset="sim-s1-case1", start=True)
    fast = manager.create(preset="sim-s1-case1", start=True, speed=3.0, params={"sim.substeps": 4})
    sessions = [plain, falls, diverges, fast]
    stepped = [0]
    real_run = lockstep.Lockstep.run

    def counting(self: lockstep.Lockstep, members: Any, plans: Any) -> Any:
        out = real_run(self, members, plans)
        stepped[0] += sum(max(0, r[0]) for r in out)
        return out

    held: _Held | None = None
    try:
        with mock.patch.object(lockstep.Lockstep, "run", counting):
            for tick in range(420):
                if tick == 60:
                    plain.set_params(
                        {"controller.astw.alpha1": 2.0 * float(plain.sim.config["controller.astw.alpha1"])}
                    )
                    falls.push(force=40.0)
                    diverges.set_params({"controller.name": "none", "sim.theta1_limit": 2.0})
                if tick == 150:
                    held = _Held(plain)  # skipped by the loop while a request holds it
                if tick == 170 and held is not None:
                    held.release()
                if tick == 200:
                    fast.control("reset")
                    fast.control("start")
                clock.now += 1 / 60
                manager.tick_all()
    finally:
        runs.close()
    return sessions, stepped[0], sum(s.sim.k for s in sessions)


@pytest.fixture(scope="module")
def both(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Any, Any]]:
    tmp = str(tmp_path_factory.mktemp("lockstep"))
    yield _drive(True, tmp), _drive(False, tmp)


def test_lockstep_takes_most_steps_and_gives_the_per_session_paths_numbers(both: Any) -> None:
    (on, stepped, total), (off, stepped_off, _) = both
    assert stepped_off == 0
    assert stepped > 0.9 * total, (stepped, total)  # the test would pass vacuously otherwise
    for a, b in zip(on, off, strict=True):
        assert a.sim.k == b.sim.k and a.sim.log_start == b.sim.log_start
        assert same(a.sim.log, b.sim.log)
        assert same(a.metrics.state, b.metrics.state)  # running metrics: the same folds
        assert same(a.fallen.state, b.fallen.state) and a.fallen.fallen_t == b.fallen.fallen_t
        assert a._events == b._events  # falls, divergence, changes: the same events at the same steps
        assert a.state == b.state and a.sim.diverged_reason == b.sim.diverged_reason


def test_lockstep_runs_are_their_headless_replays(both: Any) -> None:
    (plain, falls, diverges, fast), _, _ = both[0]
    kinds = [e["changes"].get("state") for e in falls._events if e["kind"] == "control"]
    assert "fallen" in kinds  # the 40 N push knocked it over, seen by the compiled detector
    assert diverges.state == "diverged" and "theta1" in (diverges.sim.diverged_reason or "")
    for session in (plain, falls, diverges, fast):
        sim = session.sim
        twin = replay(session.replay_document())  # runs to the document's step
        assert twin.k == sim.k and twin.diverged == sim.diverged
        assert same(sim.log, twin.log[sim.log_start :])


def test_a_plan_beyond_the_logs_room_steps_nothing() -> None:
    clock = FakeClock()
    manager = SessionManager(lab_settings(default_session=False), clock=clock)
    session = manager.create(preset="sim-s1-case1", start=False)
    session.sim.step(10)
    before = session.sim.log_capacity - (session.sim.k - session.sim.log_start)
    state, log = session.sim.x.copy(), session.sim.log.copy()
    table = lockstep.Lockstep()
    [(steps, status, _, _)] = table.run([session], [(session, before + 1)])
    assert steps == -1 and status == 0  # refused by the compiled call's own bounds check
    assert session.sim.k == 10 and same(session.sim.x, state) and same(session.sim.log, log)
    [(steps, status, _, _)] = table.run([session], [(session, before)])
    assert steps == before and status == Lo.STATUS_OK
    session.sim.commit_steps(steps, status)
    assert same(session.sim.log, replay(session.replay_document()).log)


def test_the_table_holds_no_log_and_a_window_shifts_in_place() -> None:
    clock = FakeClock()
    manager = SessionManager(lab_settings(default_session=False), clock=clock)
    session = manager.create(preset="sim-s1-case1", start=True)
    for _ in range(3):
        clock.now += 1 / 60
        manager.tick_all()
    assert session.sim.k > 0
    old = weakref.ref(session.sim.kernel_arrays()[5])
    session.control("reset")  # a new log buffer: the old one is freed at once (nothing else holds it)
    gc.collect()
    assert old() is None
    # a windowed log whose rows are all handed over shifts them in place: same buffer, same address
    sim = session.sim
    sim.window_rows = 2000
    sim.step(2500)
    buffer, version = sim.kernel_arrays()[5], sim.kernel_version
    sim.keep_from = sim.k
    del buffer
    sim.reserve(sim.log_capacity)  # needs the rows the window lets go
    assert sim.kernel_version == version, "the rows were not shifted in place"
