"""The lockstep path (server/realtime/lockstep.py) gives the numbers of the per-session path and of a headless replay."""

from __future__ import annotations

import gc
import threading
import weakref
from collections.abc import Iterator
from typing import Any
from unittest import mock

import numpy as np
import pytest

from server.realtime import lockstep
from server.runs.recorder import RunStore
from server.sessions.manager import SessionManager
from server.sessions.session import Session
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import Simulation, replay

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


Trace = list[tuple[Any, ...]]


def _drive(use_lockstep: bool, tmp: str) -> tuple[list[Session], int, int, Trace]:
    """One scripted class on a fake clock; returns its sessions, steps taken in lockstep, all
    steps and, per tick and session, what the loop did (steps, re-syncs, lag, RTF, checkpoints, batches)."""
    clock = FakeClock()
    settings = lab_settings(
        default_session=False,
        lockstep=use_lockstep,
        runlib_path=f"{tmp}/{use_lockstep}.sqlite",
        runlib_checkpoint=0.5,  # s of wall clock: a dozen checkpoints in the script
    )
    runs = RunStore(settings)
    manager = SessionManager(settings, clock=clock, runs=runs)
    plain = manager.create(preset="sim-s1-case1", start=True)
    falls = manager.create(preset="exp2-stw", start=True)  # dt 6 ms, pushed over below
    diverges = manager.create(preset="sim-s1-case1", start=True)
    fast = manager.create(preset="sim-s1-case1", start=True, speed=3.0, params={"sim.substeps": 4})
    sessions = [plain, falls, diverges, fast]
    stepped = [0]
    real_call = lockstep._advance_all

    def counting(*args: Any) -> None:
        real_call(*args)
        out = args[5]
        stepped[0] += int(out[out[:, 0] == lockstep.STEPPED, 1].sum())

    trace: Trace = []
    held: _Held | None = None
    try:
        with mock.patch.object(lockstep, "_advance_all", counting):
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
                if tick == 300:
                    clock.now += 0.3  # the process was held up: every running session re-syncs
                if tick == 330:
                    fast.control("start", speed=0.5)  # a new speed: anchored afresh
                if tick == 250:  # another simulation in the session (a new preset): the slot refilled
                    plain.control("reset", new_sim=Simulation(plain.sim.reset_config, preset="sim-s1-case1"))
                    plain.control("start")
                manager.tick_all()
                for s in sessions:
                    recorder = s.recorder
                    assert recorder is not None
                    pacing = (s.sim.k, s.pacer.resyncs, s.pacer.skipped, s.lag, s.jitter, s.pacer.rtf())
                    published = (recorder.saved, recorder.events_saved, s._published, s._events_published)
                    trace.append((*pacing, *published, s._next_flush))
    finally:
        runs.close()
    return sessions, stepped[0], sum(s.sim.k for s in sessions), trace


@pytest.fixture(scope="module")
def both(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Any, Any]]:
    tmp = str(tmp_path_factory.mktemp("lockstep"))
    yield _drive(True, tmp), _drive(False, tmp)


def test_lockstep_takes_most_steps_and_gives_the_per_session_paths_numbers(both: Any) -> None:
    (on, stepped, total, _), (off, stepped_off, _, _) = both
    assert stepped_off == 0
    assert stepped > 0.9 * total, (stepped, total)  # the test would pass vacuously otherwise
    for a, b in zip(on, off, strict=True):
        assert a.sim.k == b.sim.k and a.sim.log_start == b.sim.log_start
        assert same(a.sim.log, b.sim.log)
        assert same(a.metrics.state, b.metrics.state)  # running metrics: the same folds
        assert same(a.fallen.state, b.fallen.state) and a.fallen.fallen_t == b.fallen.fallen_t
        assert a._events == b._events  # falls, divergence, changes: the same events at the same steps
        assert a.state == b.state and a.sim.diverged_reason == b.sim.diverged_reason


def test_lockstep_paces_checkpoints_and_publishes_tick_by_tick_as_the_per_session_path(both: Any) -> None:
    (_, _, _, on), (_, _, _, off) = both
    assert len(on) == len(off) == 420 * 4
    for tick, (a, b) in enumerate(zip(on, off, strict=True)):
        # steps, re-syncs (and the time they skipped), lag, jitter and RTF; the library's
        # checkpoints (rows and events handed over) and the batches, at the same ticks
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15), (tick // 4, tick % 4, a, b)
    resyncs = [row[1] for row in on[-4:]]
    assert resyncs[0] >= 1 and resyncs[3] >= 1  # the held-up tick re-synced the running ones
    saved = {row[6] for row in on[0::4]}
    assert len(saved) > 8  # the plain session was checkpointed all along (every 0.5 s of 7)
    rtf = [row[5] for row in on[-4 * 30 :: 4]]
    assert rtf[-1] == pytest.approx(1.0, rel=0.02)  # the plain one at real time, by its ring of records


def test_lockstep_runs_are_their_headless_replays(both: Any) -> None:
    (plain, falls, diverges, fast), _, _, _ = both[0]
    kinds = [e["changes"].get("state") for e in falls._events if e["kind"] == "control"]
    assert "fallen" in kinds  # the 40 N push knocked it over, seen by the compiled detector
    assert diverges.state == "diverged" and "theta1" in (diverges.sim.diverged_reason or "")
    for session in (plain, falls, diverges, fast):
        sim = session.sim
        twin = replay(session.replay_document())  # runs to the document's step
        assert twin.k == sim.k and twin.diverged == sim.diverged
        assert same(sim.log, twin.log[sim.log_start :])


def test_a_step_count_beyond_the_logs_room_steps_nothing() -> None:
    clock = FakeClock()
    manager = SessionManager(lab_settings(default_session=False), clock=clock)
    session = manager.create(preset="sim-s1-case1", start=True, speed=10.0)
    clock.now += 1 / 60
    manager.tick_all()  # anchored, the cost measured
    sim = session.sim
    before = sim.log_capacity - (sim.k - sim.log_start)
    state, rows = sim.x.copy(), sim.log.copy()
    session._room_until = 10**9  # a room bound the log does not have (as if the log changed since)
    table = lockstep.Lockstep()
    table._rebuild([session])
    table._refresh(0, session)
    assert table._slot[0, lockstep._FIT] == 1.0  # (the compiled kernel's arrays fit the call)
    go = np.ones(1, dtype=np.int64)
    for owe, outcome in ((before + 1, lockstep.OWN), (before, lockstep.STEPPED)):
        session.pacer.anchor(clock.now - owe * sim.dt / 10.0, sim.k)  # owes ``owe`` steps now, on time
        params = np.zeros(lockstep._N_PARAMS)
        params[lockstep._NOW], params[lockstep._PERIOD] = clock.now, 1 / 60
        params[lockstep._BUDGET], params[lockstep._THRESHOLD] = 1.0, 0.1
        lockstep._advance_all(
            table._address, table._size, table._slot, go, params, table._out, table._flips, table._total
        )
        assert table._out[0, 0] == outcome
        if outcome == lockstep.OWN:  # refused by the compiled call's own bounds check
            assert sim.k == rows.shape[0] and same(sim.x, state) and same(sim.log, rows)
    assert table._out[0, 1] == before and table._out[0, 2] == Lo.STATUS_OK
    sim.commit_steps(before, Lo.STATUS_OK)
    assert same(sim.log, replay(session.replay_document()).log)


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


def test_a_simple_tick_leaves_python_nothing_and_the_cost_follows_the_timed_call() -> None:
    clock = FakeClock()
    manager = SessionManager(lab_settings(default_session=False), clock=clock)
    light = manager.create(preset="sim-s1-case1", start=True)
    heavy = manager.create(preset="sim-s1-case1", start=True, params={"sim.substeps": 4})
    for _ in range(3):  # anchored, the cost measured, the log's room reserved
        clock.now += 1 / 60
        manager.tick_all()
    # the lockstep's own clock: each reading 1 ms after the last (the call takes 1 ms, the finishing 1 ms)
    ms = [0.0]

    def lockstep_clock() -> float:
        ms[0] += 1e-3
        return ms[0]

    manager._lockstep._clock = lockstep_clock
    calls: list[str] = []
    spied = ("tick", "finish_lockstep", "_publish", "_checkpoint", "_flush", "plan_room")
    originals = {name: getattr(Session, name) for name in spied}

    def spy(name: str) -> Any:
        def wrapper(self: Session, *args: Any, **kwargs: Any) -> Any:
            calls.append(name)
            return originals[name](self, *args, **kwargs)

        return wrapper

    flushes = rechecks = 0
    with mock.patch.multiple(Session, **{name: spy(name) for name in spied}):
        for _ in range(120):
            cost = {s.id: s._cost for s in (light, heavy)}
            k = {s.id: s.sim.k for s in (light, heavy)}
            calls.clear()
            clock.now += 1 / 60
            manager.tick_all()
            flushes += calls.count("_flush")
            if not set(calls) <= {"_flush"}:  # the log's room rechecked (every simulated s): the tick in Python
                assert "plan_room" in calls and set(calls) <= {"plan_room", *spied}, calls
                rechecks += 1
                continue
            steps = {s.id: s.sim.k - k[s.id] for s in (light, heavy)}
            assert steps[light.id] in (16, 17) and steps[heavy.id] in (16, 17)  # 1 ms steps at 60 Hz
            # note_cost's rule on the call's 1 ms, shared by the steps' weights (RK4 substeps + 1)
            weights = {s.id: float(s.sim.kernel_arrays()[0][Lo.P_SUBSTEPS]) + 1.0 for s in (light, heavy)}
            per_weight = 1e-3 / sum(steps[i] * weights[i] for i in steps)
            for s in (light, heavy):
                assert cost[s.id] is not None
                expected = 0.7 * cost[s.id] + 0.3 * per_weight * weights[s.id]
                assert s._cost == pytest.approx(expected, rel=1e-12)
    assert rechecks <= 4, rechecks  # no Python for a session that just runs on, not even its batch:
    # without clients the frames call marks its rows sent (server/streaming/frames.py), and _flush only
    # takes the first batch after Python touched a session (its plan made again): 2 x (rechecks + 1)
    assert flushes <= 2 * (rechecks + 1), (flushes, rechecks)
    for s in (light, heavy):  # rows sent at the stream's 30 Hz all the same
        assert 0 <= s.sim.k - s._published <= 17 and s._dirty is False
