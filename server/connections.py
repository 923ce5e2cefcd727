"""Bounds on the connections one lab process holds: per client address, in all, and the time a request head may take."""

from __future__ import annotations

import asyncio
import json
import logging
import resource
from collections import Counter
from dataclasses import dataclass
from typing import Any, cast

from starlette.types import ASGIApp, Receive, Scope, Send
from uvicorn.protocols.http.auto import AutoHTTPProtocol
from uvicorn.protocols.websockets.auto import AutoWebSocketsProtocol

from server.settings import Settings

log = logging.getLogger("iwip.connections")

Peer = tuple[str, int]
"""A connection's client address and port (the ASGI scope's ``client``)."""


def peer_of(transport: asyncio.Transport) -> Peer | None:
    """The (address, port) of a TCP transport's other end, as uvicorn puts it in the scope's ``client``."""
    info = transport.get_extra_info("peername")
    if isinstance(info, tuple) and len(info) >= 2:
        return (str(info[0]), int(info[1]))
    return None


def _peer(client: Any) -> Peer | None:
    """The scope's ``client`` as a :data:`Peer` (None: not a TCP client)."""
    if isinstance(client, tuple | list) and len(client) == 2:
        return (str(client[0]), int(client[1]))
    return None


def raw_answer(status: int, reason: str, detail: str, retry_after: int | None = None) -> bytes:
    """An HTTP/1.1 answer with a JSON ``{"detail": ...}`` body that closes the connection."""
    body = json.dumps({"detail": detail}).encode()
    head = [f"HTTP/1.1 {status} {reason}", "content-type: application/json", f"content-length: {len(body)}"]
    if retry_after is not None:
        head.append(f"retry-after: {retry_after}")
    head.append("connection: close")
    return ("\r\n".join(head) + "\r\n\r\n").encode() + body


def connection_cap(settings: Settings) -> int:
    """Connections this process may hold at once: ``settings.max_connections``, at most the file
    descriptors it may open (RLIMIT_NOFILE) less ``settings.fd_reserve``.

    A soft limit below ``max_connections + fd_reserve`` is raised towards the hard limit first
    (the process may do so itself); a cap lowered by the limit is logged once, and so is a
    per-client cap not below it."""
    needed = settings.max_connections + settings.fd_reserve
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft != resource.RLIM_INFINITY and soft < needed:
        raised = needed if hard == resource.RLIM_INFINITY else min(needed, hard)
        if raised > soft:
            try:
                resource.setrlimit(resource.RLIMIT_NOFILE, (raised, hard))
                soft = raised
            except (ValueError, OSError):
                pass
    if soft == resource.RLIM_INFINITY:
        return settings.max_connections
    cap = max(1, min(settings.max_connections, soft - settings.fd_reserve))
    if cap < settings.max_connections:
        log.warning(
            "connections capped at %d, not IWIP_MAX_CONNECTIONS=%d: the process may open %d files "
            "(RLIMIT_NOFILE) and keeps IWIP_FD_RESERVE=%d of them for its own",
            cap,
            settings.max_connections,
            soft,
            settings.fd_reserve,
        )
    if settings.max_connections_per_client >= cap:
        log.warning(
            "IWIP_MAX_CONNECTIONS_PER_CLIENT=%d is not below the cap on connections (%d): one client can hold them all",
            settings.max_connections_per_client,
            cap,
        )
    return cap


@dataclass
class _Open:
    """One open connection: its transport, its head timer, whether bytes came since its last request."""

    transport: asyncio.Transport
    timer: asyncio.TimerHandle | None = None
    got_bytes: bool = False
    in_request: bool = False


class ConnectionBounds:
    """The connections one lab process holds, by peer: refuses beyond ``per_client`` per client
    address (except ``exempt`` addresses, a front that bounds them itself) and beyond ``total``
    in all, and closes a connection that has no complete request head ``header_timeout`` s
    after it opened or after its previous answer (408 if it had sent part of one).

    Bounded: one entry and one timer per open connection, at most ``total``."""

    def __init__(self, *, per_client: int, total: int, header_timeout: float, exempt: tuple[str, ...] = ()) -> None:
        self.per_client = per_client
        self.total = total
        self.header_timeout = header_timeout
        self.exempt = frozenset(exempt)
        self.open: dict[Peer, _Open] = {}
        self.per_host: Counter[str] = Counter()

    @classmethod
    def of(cls, settings: Settings) -> ConnectionBounds:
        """The bounds ``settings`` state (``total``: ``max_connections``; ``iwip-lab serve`` sets
        the cap :func:`connection_cap` gives)."""
        return cls(
            per_client=settings.max_connections_per_client,
            total=settings.max_connections,
            header_timeout=settings.header_timeout,
            exempt=tuple(settings.proxy_addresses),
        )

    def refusal(self, host: str) -> bytes | None:
        """The 503 answer for a new connection from ``host`` beyond a bound (None: admitted)."""
        if len(self.open) >= self.total:
            log.warning("connection refused: %d connections open (IWIP_MAX_CONNECTIONS)", self.total)
            detail = f"the lab holds {self.total} connections, its most (IWIP_MAX_CONNECTIONS); retry shortly"
            return raw_answer(503, "Service Unavailable", detail, retry_after=1)
        if host not in self.exempt and self.per_host[host] >= self.per_client:
            log.warning(
                "connection refused: a client holds %d connections (IWIP_MAX_CONNECTIONS_PER_CLIENT)", self.per_client
            )
            detail = (
                f"this address holds {self.per_client} connections to the lab, its most "
                "(IWIP_MAX_CONNECTIONS_PER_CLIENT); close some and retry"
            )
            return raw_answer(503, "Service Unavailable", detail, retry_after=1)
        return None

    def admit(self, peer: Peer | None, transport: asyncio.Transport) -> bool:
        """Count a new connection from ``peer``, or answer 503 and close it beyond a bound (False)."""
        if peer is None:  # not TCP: not counted
            return True
        refused = self.refusal(peer[0])
        if refused is not None:
            transport.write(refused)
            transport.close()
            return False
        self.open[peer] = _Open(transport)
        self.per_host[peer[0]] += 1
        self._arm(peer)
        return True

    def release(self, peer: Peer | None, transport: asyncio.Transport) -> None:
        """The connection from ``peer`` closed (idempotent)."""
        entry = self.open.get(peer) if peer is not None else None
        if peer is None or entry is None or entry.transport is not transport:
            return
        del self.open[peer]
        if entry.timer is not None:
            entry.timer.cancel()
        self.per_host[peer[0]] -= 1
        if self.per_host[peer[0]] <= 0:
            del self.per_host[peer[0]]

    def received(self, peer: Peer | None) -> None:
        """Bytes came on the connection from ``peer`` (part of a request head, maybe)."""
        entry = self.open.get(peer) if peer is not None else None
        if entry is not None and not entry.in_request:
            entry.got_bytes = True

    def request_started(self, client: Any) -> None:
        """The app got a request on the connection of ``client`` (its head is complete): no head timer."""
        peer = _peer(client)
        entry = self.open.get(peer) if peer is not None else None
        if entry is not None:
            entry.in_request = True
            entry.got_bytes = False
            if entry.timer is not None:
                entry.timer.cancel()
                entry.timer = None

    def request_done(self, client: Any) -> None:
        """The app answered the request of ``client``: the next head has ``header_timeout`` s."""
        peer = _peer(client)
        entry = self.open.get(peer) if peer is not None else None
        if entry is not None and peer is not None:
            entry.in_request = False
            self._arm(peer)

    def _arm(self, peer: Peer) -> None:
        entry = self.open[peer]
        if entry.timer is not None:
            entry.timer.cancel()
        entry.timer = asyncio.get_running_loop().call_later(self.header_timeout, self._expire, peer, entry)

    def _expire(self, peer: Peer, entry: _Open) -> None:
        entry.timer = None
        if self.open.get(peer) is not entry or entry.in_request or entry.transport.is_closing():
            return
        if entry.got_bytes:
            log.warning(
                "connection closed: no complete request head within %g s (IWIP_HEADER_TIMEOUT)", self.header_timeout
            )
            detail = f"no complete request head within {self.header_timeout:g} s (IWIP_HEADER_TIMEOUT)"
            entry.transport.write(raw_answer(408, "Request Timeout", detail))
        entry.transport.close()


class _Forwarding(asyncio.Protocol):
    """An asyncio protocol that hands every event to ``inner`` (uvicorn's own protocol)."""

    bounds: ConnectionBounds

    def __init__(self, inner: asyncio.Protocol) -> None:
        self.inner = inner
        self.transport: asyncio.Transport | None = None
        self.peer: Peer | None = None

    def data_received(self, data: bytes) -> None:
        self.bounds.received(self.peer)
        self.inner.data_received(data)

    def eof_received(self) -> bool | None:
        return self.inner.eof_received()

    def pause_writing(self) -> None:
        self.inner.pause_writing()

    def resume_writing(self) -> None:
        self.inner.resume_writing()


class _BoundedHttp(_Forwarding):
    """uvicorn's HTTP protocol, its connection admitted (or refused) by :class:`ConnectionBounds` first."""

    def __init__(self, **uvicorn_args: Any) -> None:  # config, server_state, app_state, _loop
        super().__init__(AutoHTTPProtocol(**uvicorn_args))

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        tcp = cast(asyncio.Transport, transport)  # uvicorn's listening sockets give stream transports
        peer = peer_of(tcp)
        if self.bounds.admit(peer, tcp):
            self.transport, self.peer = tcp, peer
            self.inner.connection_made(tcp)

    def connection_lost(self, exc: Exception | None) -> None:
        if self.transport is not None:  # refused ones never reached uvicorn
            self.bounds.release(self.peer, self.transport)
            self.inner.connection_lost(exc)


class _BoundedWebSocket(_Forwarding):
    """uvicorn's WebSocket protocol (after an upgrade: the same connection, already counted)."""

    def __init__(self, **uvicorn_args: Any) -> None:  # config, server_state, app_state
        assert AutoWebSocketsProtocol is not None, "uvicorn[standard] brings a WebSocket library"
        super().__init__(AutoWebSocketsProtocol(**uvicorn_args))

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.Transport, transport)
        self.peer = peer_of(self.transport)
        self.inner.connection_made(transport)

    def connection_lost(self, exc: Exception | None) -> None:
        if self.transport is not None:
            self.bounds.release(self.peer, self.transport)
        self.inner.connection_lost(exc)


def protocols(bounds: ConnectionBounds) -> tuple[type[asyncio.Protocol], type[asyncio.Protocol]]:
    """The HTTP and WebSocket protocol classes for uvicorn's ``Config(http=..., ws=...)`` that keep ``bounds``."""

    class BoundedHttp(_BoundedHttp):
        pass

    class BoundedWebSocket(_BoundedWebSocket):
        pass

    BoundedHttp.bounds = bounds
    BoundedWebSocket.bounds = bounds
    return BoundedHttp, BoundedWebSocket


class RequestHeads:
    """ASGI middleware: tells :class:`ConnectionBounds` when a request's head reached the app and
    when its answer is done (the head timer stops, then starts again for the next head)."""

    def __init__(self, app: ASGIApp, bounds: ConnectionBounds) -> None:
        self.app = app
        self.bounds = bounds

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        client = scope.get("client")
        self.bounds.request_started(client)
        try:
            await self.app(scope, receive, send)
        finally:
            if scope["type"] == "http":
                self.bounds.request_done(client)
