"""Dropping stream clients that stopped reading: the watchdog, the close (4408) and the connection abort.

A client is stalled when its queue has stayed full for ``stalled_client_timeout`` s with no
frame sent (``Subscriber.stalled_for``). Its stream is then closed with code 4408. A client
that does not read cannot read a close frame either, and a TCP connection closed the
graceful way stays open for as long as unsent bytes wait, so whenever a stream ends (stall,
session deleted, shutdown) the connection is aborted if it is still open, or bytes are
still unsent, ``LINGER`` s later. The transport comes from the ASGI server, handed to the handler by
:class:`TransportHandle` (uvicorn's WebSocket protocols have one; under other servers only
the close is done).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any

from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.websockets import WebSocket, WebSocketDisconnect

from server.streaming.queue import Subscriber

log = logging.getLogger("iwip.server")

WS_STALLED = 4408  # close code: the client stopped reading
TRANSPORT_KEY = "iwip.transport"  # scope key of the connection's asyncio transport
LINGER = 2.0  # s a closed stream's unsent bytes may wait before the connection is aborted


class TransportHandle:
    """ASGI middleware: puts the connection's transport into a WebSocket scope (``scope["iwip.transport"]``)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "websocket":
            transport = getattr(getattr(send, "__self__", None), "transport", None)
            if all(callable(getattr(transport, m, None)) for m in ("abort", "get_write_buffer_size", "is_closing")):
                scope = {**scope, TRANSPORT_KEY: transport}
        await self.app(scope, receive, send)


def abort_unread_later(websocket: WebSocket, linger: float = LINGER) -> None:
    """In ``linger`` s, abort the connection if it is still open or bytes for it still wait.

    By then a client that reads has answered the close frame (the server then closes the
    connection) and has read what was sent; one that does not would keep the connection for
    the ASGI server's close timeout, or for ever while unsent bytes wait.
    """
    transport: Any = websocket.scope.get(TRANSPORT_KEY)
    if transport is None:
        return

    def check() -> None:
        unsent = transport.get_write_buffer_size()
        if unsent > 0 or not transport.is_closing():
            log.info("stream connection aborted %g s after its end (%d bytes unsent)", linger, unsent)
            transport.abort()

    asyncio.get_running_loop().call_later(linger, check)


async def watch(sub: Subscriber, timeout: float) -> None:
    """Return once ``sub`` has been stalled for ``timeout`` s (checked a few times per timeout)."""
    period = min(1.0, timeout / 4)
    while sub.stalled_for() < timeout:
        await asyncio.sleep(period)


async def drop(websocket: WebSocket, timeout: float) -> None:
    """Close a stalled client's stream with 4408 (if the close frame can still be queued within a second)."""
    reason = f"the client read nothing for {timeout:g} s with a full queue"
    # the close frame cannot be queued while the connection's buffer is full: the wait times out
    with contextlib.suppress(TimeoutError, OSError, RuntimeError, WebSocketDisconnect):
        await asyncio.wait_for(websocket.close(code=WS_STALLED, reason=reason), timeout=min(1.0, timeout))
    log.info("stream client dropped: %s", reason)
