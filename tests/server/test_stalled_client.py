"""Clients that stop reading are dropped after ``stalled_client_timeout`` with a full queue and keep no session alive."""

from __future__ import annotations

import asyncio
import json
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.sessions.manager import SessionManager
from server.streaming.queue import Batch, Subscriber
from server.streaming.stalled import TRANSPORT_KEY, TransportHandle
from sim_core.engine import layout as Lo

from .helpers import LiveServer, lab_settings, status_snapshot, wait_for
from .test_slow_client import RawWebSocket


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def _batch(step: int) -> Batch:
    return Batch.build(step, np.zeros((10, len(Lo.COLUMNS))), [], status_snapshot(step=step), dt=1e-3)


def test_stall_is_timed_from_the_moment_the_queue_is_full_and_nothing_is_taken() -> None:
    async def scenario() -> None:
        clock = FakeClock()
        sub = Subscriber(limit=3, clock=clock)
        for i in range(2):
            sub.offer(_batch(10 * i))
        clock.now += 50
        assert sub.stalled_for() == 0.0  # not full: a quiet client is not stalled
        sub.offer(_batch(20))  # now full
        clock.now += 4
        assert sub.stalled_for() == 4.0
        sub.offer(_batch(30))  # drops the oldest: still full, the stall goes on
        clock.now += 1
        assert sub.stalled_for() == 5.0 and sub.missed == 10
        await sub.get()  # the client took one: no longer full
        assert sub.stalled_for() == 0.0
        sub.offer(_batch(40))  # full again from now
        clock.now += 2
        sub.progressed()  # a send finished (e.g. history) while full
        clock.now += 1.5
        assert sub.stalled_for() == 1.5

    asyncio.run(scenario())


def test_the_reaper_counts_only_clients_that_read() -> None:
    clock = FakeClock()
    settings = lab_settings(idle_timeout=30.0, stalled_client_timeout=10.0, client_queue=2)
    manager = SessionManager(settings, clock=clock)
    loop = asyncio.new_event_loop()
    try:
        stalled = manager.create("stalled")
        reading = manager.create("reading")
        sub_s, _, _ = stalled.subscribe(loop, history=False)
        sub_r, _, _ = reading.subscribe(loop, history=False)
        for i in range(3):  # the stalled client's queue fills; the reading one takes what comes
            sub_s.offer(_batch(10 * i))
        clock.now += 9.0
        assert stalled.has_live_client()  # not yet stalled for 10 s
        clock.now += 31.0
        assert not stalled.has_live_client() and reading.has_live_client()
        assert manager.reap() == ["stalled"]  # its client never read: reaped as idle
        assert manager.find("reading") is not None and manager.find("stalled") is None
        reading.unsubscribe(sub_r)  # the reading client leaves: activity now ...
        clock.now += 29.0
        assert manager.reap() == []  # ... so reaped only idle_timeout later
        clock.now += 2.0
        assert manager.reap() == ["reading"]
    finally:
        loop.close()


def _private_session(server: LiveServer) -> tuple[str, str]:
    """A private session running at 10x, and the cookie header of the browser that made it."""
    with httpx.Client(base_url=server.http) as browser:
        r = browser.post("/api/sessions", json={"start": True, "speed": 10.0})
        r.raise_for_status()
        cookie = "; ".join(f"{k}={v}" for k, v in browser.cookies.items())
    assert cookie, "the server gave the creating browser no cookie"
    return str(r.json()["id"]), cookie


def _ends(sock: socket.socket, within: float) -> bool:
    """True if the peer closes ``sock`` within ``within`` s (after what it had sent is read)."""
    sock.settimeout(within)
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        try:
            if not sock.recv(1 << 16):
                return True
        except (ConnectionResetError, BrokenPipeError):
            return True
        except TimeoutError:
            return False
    return False


@pytest.mark.timeout(120)
def test_a_stalled_client_is_dropped_once_stalled_for_the_timeout(live_server: Callable[..., LiveServer]) -> None:
    """The watchdog: queue full (4 batches) with nothing sent for 1 s -> dropped, connection closed."""
    server = live_server(client_queue=4, stalled_client_timeout=1.0, idle_timeout=600.0)
    session_id, cookie = _private_session(server)
    session = server.manager.get(session_id)
    stalled = RawWebSocket(server.port, f"/api/sessions/{session_id}/stream", rcvbuf=4096, cookie=cookie)
    assert wait_for(lambda: len(session.subscribers) == 1, timeout=30)
    sub = next(iter(session.subscribers))
    # the TCP buffers fill (a few MB: about 1 s at 10x), then the queue (4 batches), then 1 s
    # stalled (how long after the stall it goes: the fake-clock tests above, exactly)
    assert wait_for(lambda: not session.subscribers, timeout=60), "the stalled client was never dropped"
    assert sub.dropped_batches > 0
    assert session.status()["clients"] == 0
    assert _ends(stalled.sock, within=30), "the server kept the stalled connection open"
    stalled.close()
    assert server.manager.find(session_id) is session  # idle for less than 600 s: kept


@pytest.mark.timeout(120)
def test_a_stalled_client_keeps_no_session_alive(live_server: Callable[..., LiveServer]) -> None:
    """The reaper: a session whose only client stopped reading is idle since then and reaped."""
    server = live_server(client_queue=4, stalled_client_timeout=1.0, idle_timeout=1.5, reap_interval=0.1)
    session_id, cookie = _private_session(server)
    fast = connect(f"{server.ws}/api/sessions/default/stream", compression=None, max_size=None)
    received: list[dict[str, Any]] = []

    def read_fast() -> None:
        try:
            while True:
                received.append(json.loads(fast.recv()))
        except ConnectionClosed:
            return

    threading.Thread(target=read_fast, daemon=True).start()
    stalled = RawWebSocket(server.port, f"/api/sessions/{session_id}/stream", rcvbuf=4096, cookie=cookie)
    assert wait_for(lambda: len(server.manager.get(session_id).subscribers) == 1, timeout=30)
    assert wait_for(lambda: server.manager.find(session_id) is None, timeout=60), "the session was never reaped"
    assert _ends(stalled.sock, within=30), "the server kept the stalled connection open"
    stalled.close()
    # a client that reads, on the default session, is kept and missed nothing
    assert wait_for(lambda: len(received) > 3)
    assert received[0]["type"] == "hello" and all(m.get("missed", 0) == 0 for m in received)
    assert server.manager.get("default").has_live_client()
    fast.close()


def test_the_middleware_hands_the_server_s_transport_to_websocket_handlers() -> None:
    """uvicorn's ``send`` is a method of its protocol, which holds the transport; other servers give none."""
    seen: list[bool] = []

    async def handler(scope: Any, receive: Any, send: Any) -> None:
        seen.append(scope.get(TRANSPORT_KEY) is not None)

    class Transport:
        def abort(self) -> None:
            return None

        def get_write_buffer_size(self) -> int:
            return 0

        def is_closing(self) -> bool:
            return False

    class Protocol:
        transport = Transport()

        async def send(self, message: Any) -> None:
            return None

    async def plain_send(message: Any) -> None:
        return None

    async def receive() -> dict[str, Any]:
        return {"type": "websocket.connect"}

    app = TransportHandle(handler)
    asyncio.run(app({"type": "websocket"}, receive, Protocol().send))
    asyncio.run(app({"type": "websocket"}, receive, plain_send))
    asyncio.run(app({"type": "http"}, receive, Protocol().send))
    assert seen == [True, False, False]
