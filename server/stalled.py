"""Dropping stream clients that stopped reading: the watchdog, the close (4408) and the connection abort.

A client is stalled when its queue has stayed full for ``stalled_client_timeout`` s with no
frame sent (``Subscriber.stalled_for``). Its stream is then closed with code 4408; as a client
that does not read cannot read a close frame either, and the TCP connection would otherwise
stay open for as long as the unsent bytes wait, the connection is then aborted. The abort
comes from the ASGI server's transport, handed to the handler by :class:`TransportAbort`
(uvicorn's WebSocket protocols expose it; under other servers only the close is tried).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from typing import Any

from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.websockets import WebSocket, WebSocketDisconnect

from .stream import Subscriber

log = logging.getLogger("iwip.server")

WS_STALLED = 4408  # close code: the client stopped reading
ABORT_KEY = "iwip.abort"  # scope key of the connection's abort callable


class TransportAbort:
    """ASGI middleware: puts the connection's ``abort()`` into a WebSocket scope (``scope["iwip.abort"]``)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "websocket":
            transport = getattr(getattr(send, "__self__", None), "transport", None)
            abort = getattr(transport, "abort", None)
            if callable(abort):
                scope = {**scope, ABORT_KEY: abort}
        await self.app(scope, receive, send)


async def watch(sub: Subscriber, timeout: float) -> None:
    """Return once ``sub`` has been stalled for ``timeout`` s (checked a few times per timeout)."""
    period = min(1.0, timeout / 4)
    while sub.stalled_for() < timeout:
        await asyncio.sleep(period)


async def drop(websocket: WebSocket, receiver: asyncio.Task[Any], timeout: float) -> None:
    """Close a stalled client's stream with 4408, then abort its connection unless it closed within a grace time."""
    grace = min(1.0, timeout)
    reason = f"the client read nothing for {timeout:g} s with a full queue"
    closed = False
    # the close frame cannot be written while the client reads nothing: the wait times out
    with contextlib.suppress(TimeoutError, OSError, RuntimeError, WebSocketDisconnect):
        await asyncio.wait_for(websocket.close(code=WS_STALLED, reason=reason), timeout=grace)
        closed = True
    if closed and not receiver.done():
        await asyncio.wait({receiver}, timeout=grace)  # a client that still reads answers the close
    abort: Callable[[], None] | None = websocket.scope.get(ABORT_KEY)
    if not receiver.done() and abort is not None:
        abort()
    log.info("stream client dropped: %s", reason)
