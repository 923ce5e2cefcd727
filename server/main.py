"""``iwip-lab serve``: run the lab under uvicorn and print the URL to open."""

from __future__ import annotations

import socket
import sqlite3
import sys
import webbrowser

import uvicorn
from fastapi import FastAPI

from server import log_limits
from server.app import create_app
from server.auth.security import is_loopback, resolve_token
from server.connections import ConnectionBounds, connection_cap, protocols
from server.sessions.shutdown import LabServer
from server.settings import Settings
from sim_core.runlib import RunLibraryError


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def urls(host: str, port: int, token: str | None) -> list[str]:
    """The URLs to open (with ``?token=`` when there is a token); for a wildcard bind, this
    machine's name and loopback."""
    query = f"?token={token}" if token else ""
    hosts = [socket.gethostname(), "127.0.0.1"] if host in ("0.0.0.0", "::", "") else [host]
    return [f"http://{_url_host(h)}:{port}/{query}" for h in hosts]


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on (host, port); port 0 picks a free one."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if family == socket.AF_INET6:
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 0)
    sock.bind((host, port))
    sock.listen(2048)
    return sock


H11_MAX_HEAD_BYTES = 32 * 1024
"""Largest request head (request line and headers) the h11 parser buffers, B (nginx's default
``large_client_header_buffers 4 8k`` allows the same; uvicorn's httptools parser, the one
``uvicorn[standard]`` picks, takes what llhttp takes)."""


def uvicorn_config(app: FastAPI, settings: Settings) -> uvicorn.Config:
    """uvicorn's configuration of the lab: the bounds on connections stated in docs/deployment.md.

    The HTTP and WebSocket protocols are uvicorn's own, their connections admitted by the app's
    :class:`~server.connections.ConnectionBounds` (per client address, in all, the head's time);
    ``limit_concurrency``: the same total cap on connections and requests in flight (beyond,
    503), below the process's file descriptors (:func:`~server.connections.connection_cap`);
    ``timeout_keep_alive``: an idle keep-alive connection closed after
    ``settings.keep_alive_timeout`` s; the h11 head bounded to :data:`H11_MAX_HEAD_BYTES`;
    ``proxy_headers`` off, so the scope's ``client`` is the connection's peer (the bounds key); a
    WebSocket message to ``settings.max_body_bytes`` (uvicorn's default: 16 MiB).
    ``limit_max_requests`` stays unset on purpose: a lab process holds live sessions, and
    recycling it after N requests would stop them.
    """
    bounds: ConnectionBounds = app.state.connections
    bounds.total = connection_cap(settings)
    http, ws = protocols(bounds)
    return uvicorn.Config(
        app,
        http=http,
        ws=ws,
        log_level="warning",
        ws_per_message_deflate=settings.ws_deflate,
        lifespan="on",
        timeout_graceful_shutdown=settings.shutdown_grace,
        limit_concurrency=bounds.total,
        timeout_keep_alive=settings.keep_alive_timeout,
        h11_max_incomplete_event_size=H11_MAX_HEAD_BYTES,
        ws_max_size=settings.max_body_bytes,  # a WebSocket message is a body too: beyond, close 1009
        limit_max_requests=None,
        proxy_headers=False,
    )


def serve(host: str = "127.0.0.1", port: int = 8000, token: str | None = None, open_browser: bool = False) -> int:
    """Start one lab process on ``host:port`` and block until stopped (Ctrl-C, SIGTERM).
    Returns the exit status.

    Loopback needs no token; any other host requires one: ``token``, else ``IWIP_TOKEN``,
    else a generated one (192 random bits), printed with the URL. Several processes: behind
    nginx (docs/deployment.md).
    """
    env = Settings()
    token, generated = resolve_token(host, token or env.token)
    settings = env.model_copy(update={"host": host, "port": port, "token": token})
    try:
        app = create_app(settings)
    except (OSError, sqlite3.Error, RunLibraryError) as exc:  # the run library's file (IWIP_RUNLIB_PATH)
        print(f"error: the run library cannot be opened (IWIP_RUNLIB_PATH / IWIP_DATA_DIR): {exc}", file=sys.stderr)
        return 2
    try:
        sock = bind(host, port)
    except OSError as exc:
        print(f"error: cannot listen on {host}:{port}: {exc}", file=sys.stderr)
        return 2
    actual = sock.getsockname()[1]
    addresses = urls(host, actual, token)
    print("IWIP Lab is running. Open:", flush=True)
    for url in addresses:
        print(f"    {url}", flush=True)
    if generated:
        print(
            "(a token was generated because the lab listens beyond loopback; pass --token or IWIP_TOKEN to choose one)",
            flush=True,
        )
    if not is_loopback(host):
        print("Anyone who can reach this address and knows the token can use the lab.", flush=True)
    if open_browser:
        webbrowser.open(addresses[-1])
    config = uvicorn_config(app, settings)  # configures logging: the repeat limit goes on its handlers
    log_limits.install(settings.log_repeat_interval)
    LabServer(config, app.state.manager, app.state.jobs).run(sockets=[sock])
    return 0
