"""Access control, Jupyter-Server style: loopback by default, a token otherwise, Origin checks.

- With a token, every HTTP request and WebSocket handshake must carry it: ``Authorization:
  Bearer TOKEN``, ``?token=TOKEN`` or the ``iwip_token`` cookie (set on any response to a
  request that carried a valid ``?token=``). Compared in constant time.
- The ``Host`` header must be exactly one ``name[:port]`` (or ``[v6]:port``), so a page on
  another site cannot reach the lab through DNS rebinding. Without a token (loopback only)
  it must name a loopback host or one of ``allowed_hosts``; with a token also an IP address,
  this machine's name (:func:`socket.gethostname`) or the bind address.
- WebSocket handshakes, and HTTP requests that change state, must come from the lab's own
  origin (same scheme, host and port; or one listed in ``allowed_origins``) when they carry
  an ``Origin`` header; CORS does not cover WebSocket handshakes, and this also stops
  cross-site form posts.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import re
import secrets
import socket
from http.cookies import SimpleCookie
from typing import Any
from urllib.parse import parse_qs, urlsplit

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.settings import Settings

COOKIE = "iwip_token"
SAFE_METHODS = {"GET", "HEAD", "OPTIONS"}
LOOPBACK_NAMES = {"localhost", "localhost.localdomain", "ip6-localhost"}


def is_loopback(host: str) -> bool:
    """True for a loopback name or address (127.0.0.0/8, ::1, localhost)."""
    host = host.strip().strip("[]").lower()
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def resolve_token(host: str, token: str | None) -> tuple[str | None, bool]:
    """The token to use and whether it was generated: beyond loopback a token is required,
    generated with :func:`secrets.token_urlsafe` (24 bytes, 192 bits) when none is given."""
    if token:
        return token, False
    if is_loopback(host):
        return None, False
    return secrets.token_urlsafe(24), True


def token_matches(candidate: str | None, token: str) -> bool:
    """Constant-time comparison of a presented token with the server's."""
    if not candidate:
        return False
    return hmac.compare_digest(candidate.encode("utf-8"), token.encode("utf-8"))


_HOST_HEADER = re.compile(
    r"(?:\[(?P<v6>[0-9a-f:.]+)\]|(?P<name>[a-z0-9_](?:[a-z0-9_.-]*[a-z0-9_])?))(?::[0-9]{1,5})?", re.IGNORECASE
)
"""One host of a ``Host`` header: a DNS name or IPv4 address, or a bracketed IPv6 address; an optional port."""


def host_of(value: str) -> str | None:
    """The host part of a ``Host`` header (``name:port``, ``[v6]:port``), lower case; None unless
    the header is exactly one host (a list, spaces, userinfo or a path are refused)."""
    match = _HOST_HEADER.fullmatch(value)
    if match is None:
        return None
    return (match["v6"] or match["name"]).lower()


def _is_address(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def with_set_cookie(send: Send, cookie: str) -> Send:
    """``send`` that adds ``Set-Cookie: cookie`` to the response's start message."""
    value = cookie.encode("latin-1")

    async def send_with_cookie(message: Message) -> None:
        if message["type"] == "http.response.start":
            message = dict(message)
            message["headers"] = [*message.get("headers", []), (b"set-cookie", value)]
        await send(message)

    return send_with_cookie


class AccessGuard:
    """ASGI middleware enforcing the rules of the module docstring on HTTP and WebSocket."""

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.token = settings.token or None
        self.allowed_origins = {o.rstrip("/").lower() for o in settings.allowed_origins}
        self.allowed_hosts = {h.lower() for h in settings.allowed_hosts}
        self.own_names = {socket.gethostname().lower(), settings.host.strip("[]").lower()}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        query_token = query.get("token", [None])[0]
        problem = self._check(scope, headers, query_token)
        if problem is not None:
            status, detail = problem
            await self._deny(scope, send, status, detail)
            return
        if kind == "http" and self.token and query_token and token_matches(query_token, self.token):
            send = self._with_cookie(send)
        await self.app(scope, receive, send)

    def _check(self, scope: Scope, headers: Headers, query_token: str | None) -> tuple[int, str] | None:
        if self.token:
            presented = [query_token, self._bearer(headers), self._cookie(headers)]
            if not any(token_matches(c, self.token) for c in presented):
                return (
                    401,
                    "missing or invalid token: add ?token=..., an 'Authorization: Bearer' header or the iwip_token cookie",
                )
        problem = self._host_problem(headers.get("host", ""))
        if problem is not None:
            return 403, problem
        needs_origin = scope["type"] == "websocket" or scope.get("method", "GET") not in SAFE_METHODS
        origin = headers.get("origin")
        if needs_origin and origin is not None and not self._origin_ok(origin, scope, headers):
            return 403, f"origin {origin!r} is not allowed"
        return None

    def _host_problem(self, header: str) -> str | None:
        """Why the ``Host`` header is refused (None when it is accepted)."""
        host = host_of(header)
        if host is None:
            return f"Host header {header[:80]!r} is not one host[:port]"
        if is_loopback(host) or host in self.allowed_hosts:
            return None
        if not self.token:
            return f"host {host!r} is not allowed without a token (serve with --token to accept other hosts)"
        if _is_address(host) or host in self.own_names:
            return None
        return f"host {host!r} is not this lab's name: add it to IWIP_ALLOWED_HOSTS"

    def _origin_ok(self, origin: str, scope: Scope, headers: Headers) -> bool:
        origin = origin.strip().rstrip("/").lower()
        if origin in self.allowed_origins:
            return True
        parts = urlsplit(origin)
        scheme = "https" if scope.get("scheme") in ("https", "wss") else "http"  # the lab's own
        if parts.scheme != scheme or not parts.netloc:
            return False
        host = headers.get("host", "").strip().lower()
        default = {"http": ":80", "https": ":443"}[parts.scheme]
        return parts.netloc in (host, host.removesuffix(default)) or parts.netloc + default == host

    @staticmethod
    def _bearer(headers: Headers) -> str | None:
        auth = headers.get("authorization", "")
        scheme, _, value = auth.partition(" ")
        return value.strip() if scheme.lower() in ("bearer", "token") else None

    @staticmethod
    def _cookie(headers: Headers) -> str | None:
        raw = headers.get("cookie")
        if not raw:
            return None
        jar: SimpleCookie = SimpleCookie()
        try:
            jar.load(raw)
        except Exception:
            return None
        morsel = jar.get(COOKIE)
        return morsel.value if morsel is not None else None

    def _with_cookie(self, send: Send) -> Send:
        assert self.token is not None
        return with_set_cookie(send, f"{COOKIE}={self.token}; Path=/; HttpOnly; SameSite=Strict")

    @staticmethod
    async def _deny(scope: Scope, send: Send, status: int, detail: str) -> None:
        body = json.dumps({"detail": detail}).encode()
        headers: list[tuple[bytes, bytes]] = [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode()),
        ]
        if status == 401:
            headers.append((b"www-authenticate", b"Bearer"))
        if scope["type"] == "http":
            await send({"type": "http.response.start", "status": status, "headers": headers})
            await send({"type": "http.response.body", "body": body})
            return
        extensions: dict[str, Any] = scope.get("extensions") or {}
        if "websocket.http.response" in extensions:
            await send({"type": "websocket.http.response.start", "status": status, "headers": headers})
            await send({"type": "websocket.http.response.body", "body": body})
        else:
            await send({"type": "websocket.close", "code": 1008, "reason": detail[:120]})
