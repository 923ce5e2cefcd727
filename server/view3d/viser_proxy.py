"""viser's client page and WebSocket, served under the lab's one public port.

viser runs its own HTTP + WebSocket server in its own thread, on a private Unix socket that
refuses any handshake without the lab's secret header (:mod:`server.view3d.viser_socket`: no TCP
port, so nothing bypasses the token, Host and Origin checks of the public port); it is not
an ASGI app. The lab serves viser's built client page (one self-contained
``index.html`` inside the installed package) at ``/viser/<session>/`` and relays the page's
WebSocket, which the client opens at ``/viser/<session>`` (its page address without the
query and the trailing slash), to viser: subprotocol ``viser-v<version>`` passed through,
frames copied both ways. Before opening the upstream socket the relay tells the scene
manager which session the coming client belongs to, one connection at a time, so that
viser's ``on_client_connect`` can give that client its session's pendulum. Every relay
open is known by its session and browser, so that a deleted session or a revoked share key
closes the 3D views joined through it at once (:meth:`ViserProxy.end`: the close code and
reason are the stream's, ``server/sessions/clients.py``).
"""

from __future__ import annotations

import asyncio
import contextlib
import gzip
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import viser
import websockets
import websockets.asyncio.client
from starlette.websockets import WebSocket, WebSocketDisconnect

from server.view3d.scene import SceneManager

SUBPROTOCOL_PREFIX = "viser-v"


def client_page_path() -> Path:
    """The built viser client page inside the installed viser package."""
    return Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"


@lru_cache(maxsize=1)
def client_page() -> tuple[bytes, bytes]:
    """viser's client page, plain and gzip-compressed (read once)."""
    raw = client_page_path().read_bytes()
    return raw, gzip.compress(raw, compresslevel=6)


@dataclass(eq=False)
class Relay:
    """One relayed 3D view: its session, its browser, and how it is asked to end (code, reason)."""

    session: str
    owner: str | None
    loop: asyncio.AbstractEventLoop
    ended: asyncio.Event = field(default_factory=asyncio.Event)
    code: int = 1000
    reason: str = ""


class ViserProxy:
    """Relays browser WebSockets to the local viser server, one session per connection."""

    def __init__(self, scenes: SceneManager) -> None:
        self.scenes = scenes
        self._connect_lock: asyncio.Lock | None = None
        self.active = 0
        self._relays: set[Relay] = set()  # the relays open (one per 3D view; bounded by the connections)
        self._relays_lock = threading.Lock()

    def end(self, session: str, keep: frozenset[str] | None, code: int, reason: str) -> int:
        """Close the 3D views of ``session`` whose browser is not in ``keep`` (None: every one)
        with ``code`` and ``reason``; thread-safe, returns at once; returns how many."""
        with self._relays_lock:
            hit = [r for r in self._relays if r.session == session and (keep is None or r.owner not in keep)]
        for relay in hit:
            relay.code, relay.reason = code, reason
            relay.loop.call_soon_threadsafe(relay.ended.set)
        return len(hit)

    def _lock(self) -> asyncio.Lock:
        # created lazily, inside the event loop that serves the connections
        if self._connect_lock is None:
            self._connect_lock = asyncio.Lock()
        return self._connect_lock

    async def relay(
        self,
        ws: WebSocket,
        session: str,
        page: str | None = None,
        owner: str | None = None,
        allowed: Callable[[], bool] = lambda: True,
    ) -> None:
        """Accept ``ws`` and copy frames between it and a new upstream connection to viser
        (``page``: the dashboard page whose 3D view it is, for its ghosts), until either side
        ends or :meth:`end` ends it; ``owner`` is the browser, ``allowed`` whether it may still
        reach the session (checked once the relay is known to :meth:`end`)."""
        relay = Relay(session, owner, asyncio.get_running_loop())
        with self._relays_lock:
            self._relays.add(relay)
        try:
            if allowed():
                await self._relay(ws, session, page, relay)
            else:
                await ws.close(code=4404, reason="unknown session")
        finally:
            with self._relays_lock:
                self._relays.discard(relay)

    async def _relay(self, ws: WebSocket, session: str, page: str | None, relay: Relay) -> None:
        endpoint = self.scenes.endpoint
        if endpoint is None:
            await ws.close(code=1013, reason="the 3D view is not running")
            return
        offered = [p for p in ws.scope.get("subprotocols", []) if p.startswith(SUBPROTOCOL_PREFIX)]
        async with self._lock():
            ticket = self.scenes.expect(session, page)
            try:
                upstream = await websockets.asyncio.client.unix_connect(
                    endpoint.path,
                    "ws://localhost/",
                    additional_headers=endpoint.headers,
                    subprotocols=[websockets.Subprotocol(p) for p in offered] or None,
                    max_size=None,
                    compression=None,
                    open_timeout=5,
                    ping_interval=None,
                )
            except (OSError, TimeoutError, websockets.exceptions.WebSocketException):
                self.scenes.cancel(ticket)
                await ws.close(code=1011, reason="the 3D view is not reachable")
                return
            await self.scenes.wait_claimed(ticket, timeout=3.0)
        await ws.accept(subprotocol=upstream.subprotocol)
        self.active += 1
        try:
            await self._pump(ws, upstream, relay.ended)
        finally:
            self.active -= 1
            with contextlib.suppress(Exception):
                await upstream.close()
            with contextlib.suppress(Exception):
                await ws.close(code=relay.code, reason=relay.reason)

    @staticmethod
    async def _pump(ws: WebSocket, upstream: websockets.asyncio.client.ClientConnection, ended: asyncio.Event) -> None:
        async def down() -> None:  # viser -> browser
            async for msg in upstream:
                if isinstance(msg, bytes):
                    await ws.send_bytes(msg)
                else:
                    await ws.send_text(msg)

        async def up() -> None:  # browser -> viser
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    return
                data = msg.get("bytes")
                if data is not None:
                    await upstream.send(data)
                elif msg.get("text") is not None:
                    await upstream.send(msg["text"])

        tasks = [asyncio.create_task(down()), asyncio.create_task(up()), asyncio.create_task(ended.wait())]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in done:
                exc = task.exception()
                if exc is not None and not isinstance(
                    exc, WebSocketDisconnect | websockets.exceptions.ConnectionClosed | RuntimeError
                ):
                    raise exc
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
