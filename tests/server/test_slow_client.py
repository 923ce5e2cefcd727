"""Over real TCP: a client that never reads neither slows the loop nor costs another client a sample.

The stalled client is a raw socket with a tiny receive buffer that does the WebSocket
handshake and then stops reading, so TCP back-pressure reaches the server's sender; the
server must drop batches for that client alone, count what it missed, and say so.
"""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
import threading
from collections.abc import Callable
from typing import Any

import httpx
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from .helpers import LiveServer, headless, rows_of, same, wait_for


class RawWebSocket:
    """A minimal client: handshake, then read server frames (unmasked, unfragmented text) only when asked."""

    def __init__(self, port: int, path: str, rcvbuf: int = 4096, cookie: str | None = None) -> None:
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.connect(("127.0.0.1", port))
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            + (f"Cookie: {cookie}\r\n" if cookie else "")
            + "\r\n"
        )
        self.sock.sendall(request.encode())
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            self.buf += self.sock.recv(4096)
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        assert head.startswith(b"HTTP/1.1 101"), head

    def _need(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise ConnectionError("closed")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def recv_json(self, timeout: float = 5.0) -> dict[str, Any]:
        self.sock.settimeout(timeout)
        b0, b1 = self._need(2)
        length = b1 & 0x7F
        if length == 126:
            (length,) = struct.unpack("!H", self._need(2))
        elif length == 127:
            (length,) = struct.unpack("!Q", self._need(8))
        payload = self._need(length)
        assert b0 & 0x0F == 1, f"opcode {b0 & 0x0F}"
        msg: dict[str, Any] = json.loads(payload)
        return msg

    def close(self) -> None:
        self.sock.close()


def test_a_stalled_client_does_not_cost_a_fast_client_any_sample(live_server: Callable[..., LiveServer]) -> None:
    server = live_server(client_queue=4)
    # the shared session: a private one would need this test's cookie on the raw socket too
    stalled = RawWebSocket(server.port, "/api/sessions/default/stream")
    fast = connect(f"{server.ws}/api/sessions/default/stream", compression=None, max_size=None)
    received: list[dict[str, Any]] = []

    def read_fast() -> None:
        try:
            while True:
                received.append(json.loads(fast.recv()))
        except ConnectionClosed:  # closed at the end of the test
            return

    reader = threading.Thread(target=read_fast, daemon=True)
    reader.start()
    session = server.manager.get("default")
    assert wait_for(lambda: len(session.subscribers) == 2)
    httpx.post(
        f"{server.http}/api/sessions/default/control", json={"action": "start", "speed": 10.0}
    ).raise_for_status()
    # until the stalled client's socket buffers are full and its queue has dropped batches (an event, not a time)
    assert wait_for(lambda: any(s.missed > 0 for s in session.subscribers), timeout=90)
    end = httpx.post(f"{server.http}/api/sessions/default/control", json={"action": "pause"}).json()["step"]
    assert end > 2000  # the loop kept going (no speed claim here: see iwip-lab bench --server)

    assert wait_for(lambda: any(m["type"] == "batch" and m["first_step"] + len(m["rows"]) >= end for m in received))
    batches = [m for m in received if m["type"] == "batch"]
    assert received[0]["type"] == "hello"
    k = received[0]["first_step"]
    for b in batches:  # every control step, in order, nothing missed
        assert b["first_step"] == k and b["missed"] == 0
        k += len(b["rows"])
    assert k == end
    twin = headless()
    twin.step(end)
    assert same(rows_of(batches), twin.log)

    stalled_sub = next(s for s in session.subscribers if s.missed > 0)
    assert stalled_sub.dropped_batches > 0
    # Now the stalled client reads: what it got plus what it was told it missed is the whole run.
    hello = stalled.recv_json()
    assert hello["type"] == "hello"
    got = []
    while True:
        msg = stalled.recv_json()
        assert msg["type"] == "batch"
        got.append(msg)
        if msg["first_step"] + len(msg["rows"]) >= end and stalled_sub.pending() == 0 and not msg["rows"]:
            break
    rows = 0
    expected_first = hello["first_step"]
    previous_missed = 0
    for b in got:
        assert b["first_step"] - expected_first == b["missed"] - previous_missed  # each gap is reported
        expected_first = b["first_step"] + len(b["rows"])
        previous_missed = b["missed"]
        rows += len(b["rows"])
    assert got[-1]["missed"] > 0
    assert rows + got[-1]["missed"] == end - hello["first_step"]
    for b in got:  # and the rows it did get are the right ones
        a = b["first_step"]
        assert same(rows_of([b]), twin.log[a : a + len(b["rows"])])

    stalled.close()
    fast.close()
    assert wait_for(lambda: not session.subscribers)
