"""A session's lock (server/realtime/session_lock.py): an RLock's semantics, its holders and waiters
counted, and no thread holding it while the loop ticks the session."""

from __future__ import annotations

import threading
import time
from typing import Any
from unittest import mock

import pytest

from server.realtime import lockstep
from server.realtime import tickstate as T
from server.realtime.session_lock import Gate, SessionLock
from server.sessions.manager import SessionManager

from .helpers import lab_settings
from .test_loop_units import FakeClock


def _lock() -> tuple[SessionLock, Any, threading.RLock]:
    state, gate = T.new_state(), Gate()
    return SessionLock(state, T.BUSY, gate), state, gate


def _in_thread(fn: Any) -> Any:
    """``fn()``'s result (or the exception it raised), called on another thread."""
    box: list[Any] = []

    def call() -> None:
        try:
            box.append(fn())
        except Exception as exc:
            box.append(exc)

    thread = threading.Thread(target=call)
    thread.start()
    thread.join(5)
    return box[0]


def _taker(lock: SessionLock) -> tuple[threading.Thread, threading.Event]:
    """A thread started to take ``lock``, and the event it sets once it has it (then it releases it)."""
    got = threading.Event()

    def take() -> None:
        with lock:
            got.set()

    thread = threading.Thread(target=take)
    thread.start()
    return thread, got


def test_it_is_reentrant_and_counts_its_holder_once() -> None:
    lock, state, _ = _lock()
    assert state[T.BUSY] == 0.0
    with lock:
        with lock:
            assert lock.held() and state[T.BUSY] == 1.0
        assert lock.held() and state[T.BUSY] == 1.0
    assert not lock.held() and state[T.BUSY] == 0.0
    with pytest.raises(RuntimeError):
        lock.release()


def test_another_thread_cannot_take_or_release_it_and_a_failed_try_is_not_counted() -> None:
    lock, state, _ = _lock()
    with lock:
        assert _in_thread(lambda: lock.acquire(blocking=False)) is False
        started = time.monotonic()
        assert _in_thread(lambda: lock.acquire(timeout=0.05)) is False
        assert time.monotonic() - started >= 0.05
        assert isinstance(_in_thread(lock.release), RuntimeError)
        assert state[T.BUSY] == 1.0
    assert _in_thread(lambda: lock.acquire(blocking=False)) is True  # (that thread ended holding it)


def test_a_waiter_is_counted_while_it_waits_and_gets_the_lock_at_the_release() -> None:
    lock, state, _ = _lock()
    lock.acquire()
    thread, got = _taker(lock)
    deadline = time.monotonic() + 5
    while state[T.BUSY] != 2.0 and time.monotonic() < deadline:
        time.sleep(0.001)
    assert state[T.BUSY] == 2.0 and not got.is_set()
    lock.release()
    thread.join(5)
    assert got.is_set() and state[T.BUSY] == 0.0


def test_no_thread_takes_it_while_the_gate_is_held_but_the_gates_holder_can() -> None:
    lock, state, gate = _lock()
    with gate:  # (the loop's tick)
        thread, got = _taker(lock)
        assert not got.wait(0.1) and state[T.BUSY] == 0.0  # it waits for the gate, not counted yet
        assert _in_thread(lambda: lock.acquire(blocking=False)) is False
        with lock:  # the loop's own Python for a session it ticks
            assert state[T.BUSY] == 1.0
    thread.join(5)
    assert got.is_set() and state[T.BUSY] == 0.0


def test_the_loop_never_steps_a_session_while_a_thread_holds_its_lock() -> None:
    """A request thread holding a session's lock sees its step count and log unchanged however
    many ticks run meanwhile, and a thread asking for the lock during a tick gets it after."""
    clock = FakeClock()
    manager = SessionManager(lab_settings(default_session=False), clock=clock)
    sessions = [manager.create(preset="sim-s1-case1", start=True) for _ in range(3)]
    target = sessions[1]
    changed: list[tuple[int, int]] = []
    holds = [0]
    stop = threading.Event()

    def request() -> None:
        while not stop.is_set():
            with target.lock:
                k = target.sim.k
                time.sleep(0.002)  # (the loop ticks meanwhile)
                if target.sim.k != k:
                    changed.append((k, target.sim.k))
                holds[0] += 1
            time.sleep(0.0005)

    thread = threading.Thread(target=request)
    thread.start()
    try:
        for _ in range(400):
            clock.now += 1 / 60
            manager.tick_all()
            time.sleep(0.0005)
    finally:
        stop.set()
        thread.join(5)
    assert holds[0] > 20 and not changed
    assert all(s.sim.k > 0 for s in sessions)
    assert target.sim.k < sessions[0].sim.k  # (it was skipped on the ticks it was held)

    during: list[bool] = []
    got = threading.Event()
    real = lockstep._advance_all

    def slow_call(*args: Any) -> None:  # a request arrives in the middle of the tick
        def request() -> None:
            target.lock.acquire()
            got.set()
            target.lock.release()

        thread = threading.Thread(target=request)
        thread.start()
        real(*args)
        during.append(got.wait(0.1))

    with mock.patch.object(lockstep, "_advance_all", slow_call):
        clock.now += 1 / 60
        manager.tick_all()
    assert during and not any(during) and got.wait(5)
