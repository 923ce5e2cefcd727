"""The loop's one tick path (``Session.tick`` for every session, ``server/realtime/session_loop.py``),
driven on a fake clock through a scripted class: each session's log is its headless replay bit
for bit (changes, a fall, a divergence, a new simulation, resets, speeds, re-syncs), a session
whose lock a request holds is skipped while the others go on, and the run library's
checkpoints, re-syncs and real-time factor come out as the schedule says."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from typing import Any

import pytest

from server.realtime.schedule import tick_all
from server.runs.recorder import RunStore
from server.sessions.manager import SessionManager
from server.sessions.session import Session
from sim_core.engine.simulation import Simulation, replay

from .helpers import lab_settings, same
from .test_loop_units import FakeClock

TICKS = 420  # of 1/60 s: 7 s of wall clock


class _Held:
    """Another thread holding a session's lock (a request in the middle of a change)."""

    def __init__(self, session: Session) -> None:
        self._got, self._release = threading.Event(), threading.Event()
        self._thread = threading.Thread(target=self._hold, args=(session,), daemon=True)
        self._thread.start()
        assert self._got.wait(30)

    def _hold(self, session: Session) -> None:
        with session.lock:
            self._got.set()
            self._release.wait(30)

    def release(self) -> None:
        self._release.set()
        self._thread.join(30)


Trace = list[tuple[float, ...]]


def _script(tick: int, sessions: list[Session], held: list[_Held]) -> None:
    """The class's changes before tick ``tick``."""
    plain, falls, diverges, fast = sessions
    if tick == 60:
        plain.set_params({"controller.astw.alpha1": 2.0 * float(plain.sim.config["controller.astw.alpha1"])})
        falls.push(force=40.0)
        diverges.set_params({"controller.name": "none", "sim.theta1_limit": 2.0})
    if tick == 150:
        held.append(_Held(plain))  # skipped by the loop while a request holds it
    if tick == 170:
        held.pop().release()
    if tick == 200:
        fast.control("reset")
        fast.control("start")
    if tick == 250:  # another simulation in the session (a new preset)
        plain.control("reset", new_sim=Simulation(plain.sim.reset_config, preset="sim-s1-case1"))
        plain.control("start")
    if tick == 330:
        fast.control("start", speed=0.5)  # a new speed: anchored afresh


def _drive(tmp: str) -> tuple[list[Session], Trace]:
    """The scripted class on a fake clock: its sessions and, per tick and session, (steps,
    re-syncs, RTF, steps handed to the run library)."""
    clock = FakeClock()
    settings = lab_settings(
        default_session=False,
        runlib_path=f"{tmp}/runs.sqlite",
        runlib_checkpoint=0.5,  # s of wall clock: a dozen checkpoints in the script
    )
    runs = RunStore(settings)
    manager = SessionManager(settings, clock=clock, runs=runs)
    sessions = [
        manager.create(preset="sim-s1-case1", start=True),
        manager.create(preset="exp2-stw", start=True),  # dt 6 ms, pushed over
        manager.create(preset="sim-s1-case1", start=True),  # diverges
        manager.create(preset="sim-s1-case1", start=True, speed=3.0, params={"sim.substeps": 4}),
    ]
    trace: Trace = []
    held: list[_Held] = []
    try:
        for tick in range(TICKS):
            _script(tick, sessions, held)
            clock.now += 1 / 60
            if tick == 300:
                clock.now += 0.3  # the process was held up: every running session re-syncs
            tick_all(manager)
            for s in sessions:
                assert s.recorder is not None
                trace.append((s.sim.k, s.pacer.resyncs, s.pacer.rtf(), s.recorder.saved))
    finally:
        for h in held:
            h.release()
        runs.close()
    return sessions, trace


@pytest.fixture(scope="module")
def driven(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[list[Session], Trace]]:
    yield _drive(str(tmp_path_factory.mktemp("tick-path")))


def test_every_sessions_log_is_its_headless_replay_bit_for_bit(driven: Any) -> None:
    (plain, falls, diverges, fast), _ = driven
    kinds = [e["changes"].get("state") for e in falls.run_events if e["kind"] == "control"]
    assert "fallen" in kinds  # the 40 N push knocked it over
    assert diverges.state == "diverged" and "theta1" in (diverges.sim.diverged_reason or "")
    for session in (plain, falls, diverges, fast):
        sim = session.sim
        assert sim.k > 0
        twin = replay(session.replay_document())  # runs to the document's step
        assert twin.k == sim.k and twin.diverged == sim.diverged
        assert same(sim.log, twin.log[sim.log_start :])


def test_a_session_held_by_a_request_is_skipped_and_the_others_go_on(driven: Any) -> None:
    _, trace = driven
    steps = [[row[0] for row in trace[i::4]] for i in range(4)]
    plain, others = steps[0], steps[1:]
    held = range(151, 170)  # ticks after _Held took the lock, before its release
    assert len({plain[t] for t in held}) == 1  # not one step while the request held the lock
    for k in others:
        if k[169] != k[151]:  # (the diverged one stands still on its own)
            assert k[169] > k[151]
    assert sum(k[169] > k[151] for k in others) >= 2
    assert plain[175] > plain[169]  # the lock free: stepping again
    assert trace[4 * 175][1] > trace[4 * 149][1]  # 20 ticks behind: it re-synced, did not race


def test_checkpoints_resyncs_and_the_real_time_factor_follow_the_schedule(driven: Any) -> None:
    _, trace = driven
    resyncs = [row[1] for row in trace[-4:]]
    before = [row[1] for row in trace[4 * 299 : 4 * 300]]
    assert resyncs[0] > before[0] and resyncs[3] > before[3]  # the held-up tick re-synced the running ones
    saved = {row[3] for row in trace[0::4]}
    assert len(saved) > 8  # the plain session was checkpointed all along (every 0.5 s of 7)
    rtf = [row[2] for row in trace[-4 * 30 :: 4]]
    assert rtf[-1] == pytest.approx(1.0, rel=0.02)  # the plain one at real time, by its ring of records
