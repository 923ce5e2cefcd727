"""``iwip-lab serve``: run the lab under uvicorn and print the URL to open."""

from __future__ import annotations

import os
import socket
import sqlite3
import sys
import webbrowser

import uvicorn

from server.app import create_app
from server.auth.security import is_loopback, resolve_token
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
    sock.set_inheritable(True)
    return sock


def serve(
    host: str = "127.0.0.1", port: int = 8000, token: str | None = None, open_browser: bool = False, workers: int = 1
) -> int:
    """Start the lab on ``host:port`` and block until stopped (Ctrl-C). Returns the exit status.

    Loopback needs no token; any other host requires one: ``token``, else ``IWIP_TOKEN``,
    else a generated one (192 random bits), printed with the URL. ``workers`` > 1: that many
    lab processes behind a routing front on this port (``server/front/workers_front.py``).
    """
    env = Settings()
    token, generated = resolve_token(host, token or env.token)
    settings = env.model_copy(update={"host": host, "port": port, "token": token})
    parent = os.environ.get("IWIP_PARENT_PID")  # set by the front of `serve --workers N` for its workers
    if workers == 1 and parent is not None:
        if not parent.isdigit():
            print(f"error: IWIP_PARENT_PID must be a process id, not {parent[:40]!r}", file=sys.stderr)
            return 2
        from server.front.supervise import follow_parent

        follow_parent(int(parent))
    try:
        app = create_app(settings) if workers == 1 else None
    except (OSError, sqlite3.Error, RunLibraryError) as exc:  # the run library's file (IWIP_RUNLIB_PATH)
        print(f"error: the run library cannot be opened (IWIP_RUNLIB_PATH / IWIP_DATA_DIR): {exc}", file=sys.stderr)
        return 2
    try:
        sock = bind(host, port)
    except OSError as exc:
        print(f"error: cannot listen on {host}:{port}: {exc}", file=sys.stderr)
        return 2
    pool = None
    if app is None:
        from server.front.workers_front import start_workers

        try:
            pool = start_workers(workers, token)  # before the URLs are printed: they answer at once
        except RuntimeError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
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
    if pool is not None:
        from server.front.workers_front import serve_workers

        print(f"({workers} lab processes; sessions are routed by id)", flush=True)
        status = serve_workers(
            sock, pool, token=token, restarts=settings.worker_restarts, window=settings.worker_restart_window
        )
        # the workers have stopped and the front holds nothing to save: leave now, not after the
        # interpreter's teardown of every module the command imported (seconds on a loaded machine)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    assert app is not None
    config = uvicorn.Config(
        app,
        log_level="warning",
        ws_per_message_deflate=settings.ws_deflate,
        lifespan="on",
        timeout_graceful_shutdown=settings.shutdown_grace,
    )
    LabServer(config, app.state.manager, app.state.jobs).run(sockets=[sock])
    return 0
