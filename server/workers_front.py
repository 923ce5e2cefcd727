"""``iwip-lab serve --workers N``: N lab processes behind one port, routed on the session id.

A small supervisor starts N ordinary lab processes (``iwip-lab serve --workers 1`` on
127.0.0.1, each the usual FastAPI app under uvicorn, with its worker settings:
:mod:`server.workers`) and serves the public port with a routing front. The front reads
only the request line of each connection and passes the connection's bytes through to the
worker the path names, untouched both ways (headers, cookies, the token, WebSocket
upgrades and frames), as an nginx ``proxy_pass`` would:

- ``/api/sessions/{id}/...`` and ``/viser/{id}...``: the worker :func:`server.workers.route`
  names (the id's tag, else the home worker, which holds ``default``);
- ``POST /api/sessions`` (a new session): the workers in turn (round robin); a chosen id is
  passed on to its home by the worker (:class:`server.workers.PeerLists`);
- anything else (the page, ``GET /api/sessions``, presets, compare...): the home worker.

Plain HTTP requests are sent on with ``Connection: close`` (one request per connection, so
the next request of a keep-alive client is routed afresh); WebSockets stay open end to end.
SIGTERM or SIGINT stops the front and then the workers (each closes its streams with
``closed`` and 1001 first, ``server/shutdown.py``); a worker that dies stops the lab.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass, field

from .workers import route, session_of_path

MAX_HEAD = 65536  # bytes of request line and headers
CHUNK = 65536
HEAD_TIMEOUT = 30.0  # s a client may take to send its request head
START_TIMEOUT = 180.0  # s a worker may take to answer /api/health (a first start compiles the kernel)


@dataclass
class Worker:
    """One lab process: its tag, loopback port and process."""

    tag: str
    port: int
    proc: subprocess.Popen[bytes] | None = None


@dataclass
class Router:
    """Which worker a request goes to (see the module docstring)."""

    workers: list[Worker]
    home: str = "w0"
    _next: int = 0
    _by_tag: dict[str, Worker] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._by_tag = {w.tag: w for w in self.workers}

    def pick(self, method: str, target: str) -> Worker:
        """The worker for a request line's method and target."""
        path = target.split("?", 1)[0]
        if method == "POST" and path.rstrip("/") == "/api/sessions":
            worker = self.workers[self._next % len(self.workers)]
            self._next += 1
            return worker
        sid = session_of_path(path)
        if sid is None:
            return self._by_tag[self.home]
        return self._by_tag[route(sid, self._by_tag, self.home)]


def _rewrite_head(head: bytes) -> bytes:
    """The request head with ``Connection: close`` unless it asks for an upgrade (a WebSocket)."""
    lines = head.split(b"\r\n")
    upgrade = any(line.lower().startswith(b"connection:") and b"upgrade" in line.lower() for line in lines[1:]) and any(
        line.lower().startswith(b"upgrade:") for line in lines[1:]
    )
    if upgrade:
        return head
    kept = [line for line in lines[1:] if line and not line.lower().startswith((b"connection:", b"keep-alive:"))]
    return b"\r\n".join([lines[0], *kept, b"Connection: close", b"", b""])


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    """Copy bytes until end of file, then half-close the writer."""
    while True:
        data = await reader.read(CHUNK)
        if not data:
            break
        writer.write(data)
        await writer.drain()
    if writer.can_write_eof():
        with contextlib.suppress(OSError):
            writer.write_eof()


async def _answer(writer: asyncio.StreamWriter, status: str, text: str) -> None:
    body = json.dumps({"detail": text}).encode()
    writer.write(
        f"HTTP/1.1 {status}\r\nContent-Type: application/json\r\nContent-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode()
        + body
    )
    with contextlib.suppress(OSError):
        await writer.drain()


async def handle(router: Router, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    """One client connection: read the head, pick the worker, then pass bytes both ways."""
    up_writer: asyncio.StreamWriter | None = None
    try:
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT)
        except asyncio.LimitOverrunError:
            await _answer(writer, "431 Request Header Fields Too Large", "request head too large")
            return
        except (asyncio.IncompleteReadError, TimeoutError, ConnectionError):
            return
        parts = head.split(b"\r\n", 1)[0].split(b" ")
        if len(parts) != 3 or not parts[2].startswith(b"HTTP/1."):
            await _answer(writer, "400 Bad Request", "not an HTTP/1.x request")
            return
        worker = router.pick(parts[0].decode("latin-1"), parts[1].decode("latin-1"))
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", worker.port)
        except OSError:
            await _answer(writer, "502 Bad Gateway", f"worker {worker.tag} is not reachable")
            return
        up_writer.write(_rewrite_head(head))
        tasks = [asyncio.ensure_future(_pipe(reader, up_writer)), asyncio.ensure_future(_pipe(up_reader, writer))]
        # the answer's end (the worker closes) ends the connection; the client's end of file only half-closes
        await asyncio.wait([tasks[1]])
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, OSError, ConnectionError):
                await task
    finally:
        for w in (writer, up_writer):
            if w is not None:
                w.close()
                with contextlib.suppress(OSError, ConnectionError):
                    await w.wait_closed()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def worker_env(index: int, workers: Sequence[Worker], token: str | None, base: dict[str, str]) -> dict[str, str]:
    """The environment of worker ``index``: its tag, the home, its peers and the token."""
    me = workers[index]
    env = {k: v for k, v in base.items() if k not in ("IWIP_TOKEN", "IWIP_PEERS")}
    env.update(
        IWIP_WORKER_ID=me.tag,
        IWIP_HOME_WORKER=workers[0].tag,
        IWIP_DEFAULT_SESSION="true" if index == 0 else "false",
        IWIP_PEERS=json.dumps({w.tag: f"http://127.0.0.1:{w.port}" for w in workers if w is not me}),
    )
    if token:
        env["IWIP_TOKEN"] = token
    return env


def start_workers(n: int, token: str | None) -> list[Worker]:
    """Start ``n`` lab processes on free loopback ports and wait until each answers."""
    workers = [Worker(f"w{i}", _free_port()) for i in range(n)]
    for i, w in enumerate(workers):
        cmd = [sys.executable, "-m", "iwip_lab.cli", "serve", "--workers", "1", "--host", "127.0.0.1"]
        cmd += ["--port", str(w.port)]
        w.proc = subprocess.Popen(cmd, env=worker_env(i, workers, token, dict(os.environ)), stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + START_TIMEOUT
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    for w in workers:
        while True:
            try:
                req = urllib.request.Request(f"http://127.0.0.1:{w.port}/api/health", headers=headers)
                with urllib.request.urlopen(req, timeout=5) as resp:
                    resp.read()
                break
            except OSError:
                assert w.proc is not None
                if w.proc.poll() is not None or time.monotonic() > deadline:
                    stop_workers(workers)
                    raise RuntimeError(f"worker {w.tag} did not start (exit status {w.proc.poll()})") from None
                time.sleep(0.2)
    return workers


def stop_workers(workers: Sequence[Worker], timeout: float = 10.0) -> None:
    """SIGTERM every worker (each closes its streams the documented way), then wait; kill the late."""
    for w in workers:
        if w.proc is not None and w.proc.poll() is None:
            w.proc.send_signal(signal.SIGTERM)
    end = time.monotonic() + timeout
    for w in workers:
        if w.proc is None:
            continue
        try:
            w.proc.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            w.proc.kill()
            w.proc.wait()


async def run_front(sock: socket.socket, router: Router, workers: Sequence[Worker]) -> str:
    """Serve ``sock`` until SIGTERM/SIGINT or a worker exits; returns why it stopped."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    why = ["stopped"]
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    server = await asyncio.start_server(lambda r, w: handle(router, r, w), sock=sock, limit=MAX_HEAD)

    async def watch() -> None:
        while not stop.is_set():
            for w in workers:
                if w.proc is not None and w.proc.poll() is not None:
                    why[0] = f"worker {w.tag} exited with status {w.proc.returncode}"
                    stop.set()
            await asyncio.sleep(0.5)

    watcher = asyncio.ensure_future(watch())
    await stop.wait()
    watcher.cancel()
    server.close()  # no new connections; open ones end as the workers close them
    await asyncio.to_thread(stop_workers, workers)
    return why[0]


def serve_workers(sock: socket.socket, workers: list[Worker]) -> int:
    """Route ``sock`` to the started ``workers`` until stopped, then stop them; returns the exit status."""
    router = Router(workers, home=workers[0].tag)
    try:
        why = asyncio.run(run_front(sock, router, workers))
    finally:
        stop_workers(workers)
    if why != "stopped":
        print(f"error: {why}; the lab stopped", file=sys.stderr)
        return 1
    return 0
