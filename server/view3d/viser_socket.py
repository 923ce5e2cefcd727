"""viser without a TCP port: its server on a private Unix socket that only the lab's proxy can open.

viser 1.1.1 always starts its own HTTP + WebSocket server (``websockets.asyncio.server.serve``
on a host and port, in its own thread), which would answer anybody who reaches that port:
no token, any Origin, any Host. :func:`start_viser` builds the :class:`viser.ViserServer`
while ``serve`` is replaced, for viser's call only, by ``unix_serve`` on
``<private dir>/viser.sock`` (the directory is made by :func:`tempfile.mkdtemp`, mode 0700),
with a handshake check in front of viser's own request handler: any request (HTTP or
WebSocket upgrade) without the header ``X-IWIP-Proxy: <secret>`` (256 random bits, held in
memory only) is refused with 403. So the only way to viser is the lab's public port, whose
:class:`~server.auth.security.AccessGuard` checks token, Host and Origin, and whose proxy
(:mod:`server.view3d.viser_proxy`) connects to the socket with the secret.
"""

from __future__ import annotations

import contextlib
import hmac
import http
import os
import secrets
import shutil
import tempfile
import threading
from dataclasses import dataclass
from typing import Any

import viser
import websockets.asyncio.server

HEADER = "X-IWIP-Proxy"
SOCKET_NAME = "viser.sock"
_VISER_PACKAGE = "viser."  # viser's connection handler is defined in its package (pinned viser==1.1.1)
_patch_lock = threading.Lock()
LONGEST_PATH = 100  # bytes of a socket's path at most (AF_UNIX holds 107)


def private_dir(prefix: str, longest_name: str) -> str:
    """A fresh folder from :func:`tempfile.mkdtemp` (0700) where ``longest_name`` fits in a
    socket path; under ``/tmp`` when ``TMPDIR`` is too long for it."""
    directory = tempfile.mkdtemp(prefix=prefix)
    if len(os.path.join(directory, longest_name)) > LONGEST_PATH:
        shutil.rmtree(directory, ignore_errors=True)
        directory = tempfile.mkdtemp(prefix=prefix, dir="/tmp")
    return directory


@dataclass(frozen=True)
class PrivateEndpoint:
    """Where viser listens (a Unix socket path) and the secret its handshake requires."""

    path: str
    secret: str

    @property
    def headers(self) -> dict[str, str]:
        """The header the proxy sends with its handshake."""
        return {HEADER: self.secret}

    def remove(self) -> None:
        """Delete the socket and its private directory (after viser stopped)."""
        shutil.rmtree(os.path.dirname(self.path), ignore_errors=True)


def _guard(secret: str, inner: Any) -> Any:
    """A ``process_request`` hook refusing requests without the secret, then viser's own."""
    expected = secret.encode()

    def check(connection: Any, request: Any) -> Any:
        presented = request.headers.get(HEADER, "").encode("utf-8", "replace")
        if not hmac.compare_digest(presented, expected):
            return connection.respond(http.HTTPStatus.FORBIDDEN, "the 3D view is reached through the lab's port\n")
        return inner(connection, request) if inner is not None else None

    return check


def start_viser(**kwargs: Any) -> tuple[viser.ViserServer, PrivateEndpoint]:
    """A started :class:`viser.ViserServer` (``kwargs`` as its constructor's; host and port
    are ignored) listening only on a private Unix socket guarded by a secret header."""
    endpoint = PrivateEndpoint(
        os.path.join(private_dir("iwip-viser-", SOCKET_NAME), SOCKET_NAME), secrets.token_urlsafe(32)
    )
    original = websockets.asyncio.server.serve
    used: list[bool] = []

    def serve(handler: Any, host: Any = None, port: Any = None, **options: Any) -> Any:
        if not str(getattr(handler, "__module__", "")).startswith(_VISER_PACKAGE):
            return original(handler, host, port, **options)  # somebody else's server: untouched
        used.append(True)
        options["process_request"] = _guard(endpoint.secret, options.get("process_request"))
        return original(handler, unix=True, path=endpoint.path, **options)

    with _patch_lock:
        websockets.asyncio.server.serve = serve  # type: ignore[misc,assignment]
        try:
            server = viser.ViserServer(**{**kwargs, "host": "127.0.0.1", "port": 0})
        except BaseException:
            endpoint.remove()
            raise
        finally:
            websockets.asyncio.server.serve = original  # type: ignore[misc]
    if not used or not os.path.exists(endpoint.path):
        with contextlib.suppress(Exception):
            server.stop()
        endpoint.remove()
        raise RuntimeError("viser did not start on the lab's private socket: pin viser==1.1.1")
    return server, endpoint
