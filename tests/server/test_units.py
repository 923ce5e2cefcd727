"""Parts of the server on their own: pacing against a fake clock, client queues, running metrics."""

from __future__ import annotations

import asyncio
import json
import math
import threading
from typing import Any

import numpy as np
import pytest

from server.realtime.pacing import Pacer
from server.realtime.schedule import tick_all
from server.sessions.clients import History
from server.sessions.live_metrics import RunningMetrics
from server.sessions.manager import SessionManager
from server.streaming.queue import Batch, Close, Subscriber, rows_json
from server.streaming.view import MISSED_FIELD, MISSED_OFFSET, SEQ_FIELD, SEQ_OFFSET, parse_view
from sim_core import metrics
from sim_core.engine import layout as Lo

from .helpers import headless, lab_settings, same, status_snapshot


class FakeClock:
    """A monotonic clock the test moves by hand (s)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_pacer_owes_whole_steps_and_reports_lag_and_rtf() -> None:
    p = Pacer(dt=1e-3, speed=2.0)
    p.anchor(10.0, 0)
    assert p.due(10.0) == 0 and p.due(10.1) == 200 and p.due(10.1004) == 200  # whole steps only
    assert p.lag(10.1, 200) == 0.0
    assert p.lag(10.1, 150) == pytest.approx(0.025)  # 50 steps at 2x = 25 ms of wall clock
    assert p.behind(10.1, 150) == pytest.approx(0.05)  # ... = 50 ms of simulation
    skipped = p.resync(10.1, 150)
    assert skipped == pytest.approx(0.05) and p.resyncs == 1 and p.due(10.1) == 150
    p.record(10.1, 150)
    p.record(10.6, 1150)
    assert p.rtf() == pytest.approx(2.0)


def make_manager(**settings: object) -> tuple[SessionManager, FakeClock]:
    clock = FakeClock()
    manager = SessionManager(lab_settings(**settings), clock=clock)
    return manager, clock


def test_loop_advances_by_the_wall_clock_at_the_set_speed() -> None:
    manager, clock = make_manager(tick_hz=50.0)
    s = manager.create("a", start=True, speed=3.0)
    period = 1 / 50
    start = clock.now
    for _ in range(100):  # 2 s of wall clock
        tick_all(manager)
        clock.now += period
    tick_all(manager)
    elapsed = clock.now - start
    # anchored one tick in the past at the start, so one tick's worth is due at once
    assert s.sim.k == math.floor((elapsed + period) * 3.0 / 1e-3 + 1e-9)
    assert s.pacer.rtf() == pytest.approx(3.0, rel=0.02)
    assert s.pacer.resyncs == 0 and s.lag < 1e-3 / 3.0 + 1e-12
    twin = headless()
    twin.step(s.sim.k)
    assert same(s.sim.log, twin.log)  # paced in ticks of uneven size, same numbers


def test_loop_resyncs_instead_of_racing_after_a_stall() -> None:
    manager, clock = make_manager(tick_hz=50.0)
    s = manager.create("a", start=True)
    for _ in range(10):
        tick_all(manager)
        clock.now += 0.02
    k = s.sim.k
    clock.now += 0.5  # the process was held up for half a second
    tick_all(manager)
    assert s.pacer.resyncs == 1 and s.pacer.skipped == pytest.approx(0.5, abs=0.03)
    assert s.sim.k - k <= 21  # one tick's worth, not the 500 steps of the stall
    assert any(e["kind"] == "control" and "resync" in e["changes"] for e in s.run_events)
    tick_all(manager)
    assert s.pacer.resyncs == 1  # back in step


def test_a_session_that_cannot_keep_up_is_throttled_and_resyncs_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    manager, clock = make_manager(tick_hz=50.0)
    heavy = manager.create("heavy", start=True, speed=10.0)
    light = manager.create("light", start=True, speed=1.0)
    real_step = heavy.sim.step

    def slow_step(n: int = 1) -> np.ndarray:  # each step costs 1 ms of (fake) wall clock
        clock.now += n * 1e-3
        return real_step(n)

    monkeypatch.setattr(heavy.sim, "step", slow_step)
    for _ in range(50):
        tick_all(manager)
        clock.now += 0.02
    assert heavy.pacer.resyncs > 0  # it reports falling behind ...
    assert heavy.sim.k < 0.5 * 10.0 * 1.0 / 1e-3  # ... and ran far below 10x
    assert light.pacer.resyncs == 0  # while the light session kept time (clock moved by heavy's steps too)


def test_subscriber_drops_oldest_batches_counts_missed_rows_and_keeps_messages() -> None:
    async def scenario() -> None:
        sub = Subscriber(limit=3)
        rows = np.zeros((10, 27))
        sub.offer("hello")
        for i in range(5):
            sub.offer(Batch.build(10 * i, rows, [], status_snapshot(step=10 * i), dt=1e-3))
        sub.offer("reset")
        assert sub.missed == 20 and sub.dropped_batches == 2 and sub.pending() == 5
        first = await sub.get()
        assert first == "hello"
        kept = [await sub.get() for _ in range(3)]
        assert [b.first_step for b in kept if isinstance(b, Batch)] == [20, 30, 40]
        frame = json.loads(sub.render(kept[0]))  # type: ignore[arg-type]
        assert frame["missed"] == 20 and frame["seq"] == 0 and frame["first_step"] == 20
        assert await sub.get() == "reset"
        sub.offer(Close(4410, "gone", "{}"))
        sub.offer("ignored after close")
        assert isinstance(await sub.get(), Close) and sub.pending() == 0

    asyncio.run(scenario())


def test_rows_json_is_exact_and_writes_nan_as_null() -> None:
    rows = np.array([[0.1, math.nan, 1 / 3, -math.inf, 1e-300]])
    back = json.loads(rows_json(rows))
    assert back == [[0.1, None, 1 / 3, None, 1e-300]]
    # any float64 comes back bit for bit, from a C-ordered array (orjson) or a strided view (the
    # standard encoder), and both give the same numbers
    rng = np.random.default_rng(3)
    wide = rng.standard_normal((300, 8)) * 10.0 ** rng.integers(-300, 300, (300, 8))
    wide[0, :3] = (5e-324, -0.0, np.finfo(float).max)
    for view in (wide, wide[:, ::2]):
        again = np.array(json.loads(rows_json(view)))
        assert again.tobytes() == np.ascontiguousarray(view).tobytes()


def test_running_metrics_equal_the_core_metrics_however_the_log_is_split() -> None:
    saturating: dict[str, Any] = {"actuator.tau_max": 3.0}  # saturates on the presets as they are
    sim = headless(reading="lab-choices", **saturating)
    sim.step(1500)
    sim.push(force=2.0)
    sim.step(8500)
    log = sim.log
    expected = metrics.json_safe(metrics.compute(log, sim.dt))
    rng = np.random.default_rng(1)
    k_settle = round(expected["settling_time"] / sim.dt)
    splits: list[list[int]] = [
        sorted(rng.choice(np.arange(1, log.shape[0]), size=40, replace=False).tolist()) for _ in range(3)
    ]
    splits += [[k_settle - 1], [k_settle], [k_settle + 1], [k_settle, k_settle + 1]]  # around the settling time
    for cuts in splits:
        rm = RunningMetrics(sim.dt)
        for part in np.split(log, cuts):
            rm.update(part)
        got = rm.to_json()
        assert set(got) == set(expected)
        for key, value in expected.items():
            if value is None or isinstance(value, int):
                assert got[key] == value, key
            else:
                assert got[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
    assert expected["saturated_time"] > 0 and expected["settling_time"] is not None


def test_history_batches_carry_every_row_and_each_event_once() -> None:
    rows = np.arange(25 * 27, dtype=float).reshape(25, 27)
    events: list[dict[str, Any]] = [
        {"step": 100 + s, "t": s / 1000, "kind": "set", "changes": {}} for s in (3, 10, 10, 24, 25)
    ]
    batches = list(History(100, rows, events, status_snapshot(), dt=1e-3).batches(10))
    assert [b.first_step for b in batches] == [100, 110, 120]
    decoded = [json.loads("{" + b.body + "}") for b in batches]
    assert sum(len(d["rows"]) for d in decoded) == 25
    assert [[e["step"] for e in d["events"]] for d in decoded] == [[103], [110, 110], [124, 125]]


def test_a_running_session_pauses_at_the_servers_max_run_time() -> None:
    manager, clock = make_manager(tick_hz=50.0, max_run_time=0.1)
    s = manager.create("a", start=True, speed=10.0)
    for _ in range(10):
        tick_all(manager)
        clock.now += 0.02
    assert s.sim.k == 100 and s.state == "paused"
    assert s.reason is not None and "max_run_time" in s.reason
    s.control("reset")
    s.control("start")
    assert s.reason is None and s.state == "running"


BINARY_VIEW = parse_view({"format": ["binary"]})
BATCH = Batch.build(0, np.zeros((17, len(Lo.COLUMNS))), [], status_snapshot(step=0), dt=1e-3)


def test_subscriber_offers_from_another_thread_wake_the_waiting_consumer_in_order() -> None:
    async def scenario() -> list[str | bytes | Close | None]:
        sub = Subscriber(limit=8, view=BINARY_VIEW)
        waiting = sub.wait()
        assert not waiting.done() and sub.take() is None  # nothing queued: the consumer waits

        def produce() -> None:  # (as a step request's flush, from a threadpool thread)
            sub.offer("hello")
            sub.offer(BATCH)
            sub.offer(Close(4410, "gone", "{}"))

        thread = threading.Thread(target=produce)
        thread.start()
        await asyncio.wait_for(waiting, timeout=5.0)  # woken through the loop, not by a poll
        thread.join()
        got: list[str | bytes | Close | None] = []
        while (item := sub.take(sent=True)) is not None:
            got.append(item)
        return got

    got = asyncio.run(scenario())
    assert got[0] == "hello" and isinstance(got[2], Close) and len(got) == 3
    frame = got[1]
    assert isinstance(frame, bytes) and frame == BATCH.encode(BINARY_VIEW).frame(0, 0)
    assert SEQ_FIELD.unpack_from(frame, SEQ_OFFSET)[0] == 0 and MISSED_FIELD.unpack_from(frame, MISSED_OFFSET)[0] == 0
