"""The binary frames' status block (issue 14): what a binary client reads of a batch is the
session's Status object at that moment, every field and every null, in each state (no step
yet, running, paused, fallen, diverged), read by the decoder of docs/api.md's layout; a JSON
client of the same batch gets the same object. Driven on a fake clock (no waiting)."""

from __future__ import annotations

import asyncio
import json
import math
from typing import Any

from server.realtime.schedule import tick_all
from server.sessions.manager import SessionManager
from server.sessions.session import Session
from server.streaming.queue import Batch, Subscriber
from server.streaming.view import parse_view
from sim_core import metrics as core_metrics
from sim_core.engine import layout as Lo

from .helpers import DOC_STATUS_FIELDS, lab_settings, reference_status
from .test_loop_units import FakeClock

BINARY = parse_view({"format": ["binary"], "columns": ["t,theta1,tau"], "max_rate": ["1000"]})
JSON = parse_view({"columns": ["t"]})
PERIOD = 1 / 60  # s: the loop's tick


def _newest(sub: Subscriber, loop: asyncio.AbstractEventLoop) -> Batch:
    """The newest batch queued for ``sub`` (the older ones taken off)."""
    batch = None
    while sub.pending():
        item = loop.run_until_complete(sub.get())
        if isinstance(item, Batch):
            batch = item
    assert batch is not None, "no batch was sent"
    return batch


def _flushed(session: Session, subs: tuple[Subscriber, Subscriber], loop: asyncio.AbstractEventLoop) -> Any:
    """(the Status a binary client reads, a JSON client's, Session.status()) of a batch sent now."""
    with session.lock:
        session.flush(force=True)
        now = session.status()
    binary_sub, json_sub = subs
    frame = binary_sub.render(_newest(binary_sub, loop))
    text = json_sub.render(_newest(json_sub, loop))
    assert isinstance(frame, bytes) and isinstance(text, str)
    return reference_status(frame), json.loads(text)["status"], now


def _direct(s: Session) -> dict[str, Any]:
    """The status's numbers read straight off the session's parts (not through its status code)."""
    return {
        "t": s.sim.k * s.sim.dt,
        "step": s.sim.k,
        "speed": s.pacer.speed,
        "rtf": s.pacer.rtf() if s.running else 0.0,
        "lag": s.lag,
        "jitter": s.jitter,
        "resyncs": s.pacer.resyncs,
        "saturated": bool(s.sim.k and s.sim.log[-1, Lo.L_SAT]),
        "diverged_t": s.sim.diverged_t,
        "fallen": s.fallen.fallen,
        "fallen_t": s.fallen.fallen_t,
        "clients": len(s.subscribers),
        "state": s.state,
        "reason": s.reason,
    }


def test_the_status_a_binary_client_reads_is_the_sessions_in_every_state() -> None:
    clock = FakeClock()
    manager = SessionManager(lab_settings(tick_hz=60.0), clock=clock)
    loop = asyncio.new_event_loop()
    try:
        s = manager.create("b", controller="none")
        subs = (s.subscribe(loop, False, BINARY)[0], s.subscribe(loop, False, JSON)[0])
        hello = json.loads(s.subscribe(loop, False, BINARY)[1])  # a third client: clients = 3 from here on
        assert hello["status_block"]["fields"] == DOC_STATUS_FIELDS

        seen: dict[str, dict[str, Any]] = {}
        seen_direct: dict[str, dict[str, Any]] = {}
        binary, as_json, now = _flushed(s, subs, loop)  # no step yet
        assert binary == now == as_json
        assert now["metrics"] == {"samples": 0} and now["state"] == "paused" and now["clients"] == 3
        assert now["reason"] is None and now["diverged_t"] is None and now["fallen_t"] is None
        seen["no step"], seen_direct["no step"] = now, _direct(s)

        s.control("start")
        for _ in range(30):  # half a second of wall clock through the loop's own path
            tick_all(manager, jitter=0.002)
            clock.now += PERIOD
        binary, as_json, now = _flushed(s, subs, loop)
        assert binary == now == as_json and now["state"] == "running" and now["step"] == s.sim.k > 400
        assert 0.9 < now["rtf"] < 1.1 and now["jitter"] == 0.002 and isinstance(now["saturated"], bool)
        expected = core_metrics.compute(s.sim.log, s.sim.dt)  # the metrics, from the whole log at once
        assert now["metrics"]["samples"] == s.sim.k
        for key in ("ise", "iae", "peak_tau", "max_abs_theta1", "final_theta1"):
            assert math.isclose(now["metrics"][key], expected[key], rel_tol=1e-9, abs_tol=1e-15), key
        seen["running"], seen_direct["running"] = now, _direct(s)

        clock.now += 1.0  # the loop held up for a second: a re-sync (a count distinct from the others)
        for _ in range(2):
            tick_all(manager)
            clock.now += PERIOD
        s.control("pause")
        binary, as_json, now = _flushed(s, subs, loop)
        assert binary == now == as_json and now["state"] == "paused" and now["rtf"] == 0.0
        assert now["resyncs"] >= 1 and now["saturated"] is False  # (each number in its own place)
        seen["paused"], seen_direct["paused"] = now, _direct(s)

        while not s.fallen.fallen and s.sim.k < 20_000:  # no controller: the body falls and hangs
            s.control("step", steps=500)
        binary, as_json, now = _flushed(s, subs, loop)
        assert binary == now == as_json and now["fallen"] is True and now["fallen_t"] is not None
        assert now["state"] == "paused" and now["diverged_t"] is None
        seen["fallen"], seen_direct["fallen"] = now, _direct(s)

        s.set_params({"sim.theta1_limit": 2.0})  # |theta1| is beyond 2 rad: diverges at the next step
        s.control("step", steps=10)
        binary, as_json, now = _flushed(s, subs, loop)
        assert binary == now == as_json and now["state"] == "diverged"
        assert now["diverged_t"] == s.sim.diverged_t and "diverged" in now["reason"]
        seen["diverged"], seen_direct["diverged"] = now, _direct(s)

        for state, status in seen.items():  # every field the docs list, null where null, in each state
            assert {k: status[k] for k in _direct(s)} == seen_direct[state], state
            assert list(status) == [
                "t",
                "step",
                "state",
                "speed",
                "rtf",
                "lag",
                "jitter",
                "resyncs",
                "saturated",
                "reason",
                "diverged_t",
                "fallen",
                "fallen_t",
                "clients",
                "metrics",
            ], state
    finally:
        manager.delete("b")
        loop.close()
