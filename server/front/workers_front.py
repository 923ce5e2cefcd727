"""``iwip-lab serve --workers N``: N lab processes behind one port, routed on the session id.

A small supervisor starts N ordinary lab processes (``iwip-lab serve --workers 1`` on
127.0.0.1, each the usual FastAPI app under uvicorn, with its worker settings:
:mod:`server.workers`) and serves the public port with a routing front. The front reads
only the request line of each connection and passes the connection's bytes through to the
worker the path names, untouched both ways (headers, cookies, the token, WebSocket
upgrades and frames), as an nginx ``proxy_pass`` would; a WebSocket upgrade's connection
itself is handed to the worker instead (``server/front/handoff.py``), which then serves it alone,
and is piped only when the worker does not take it:

- ``/api/sessions/{id}/...`` and ``/viser/{id}...``: the worker :func:`server.workers.route`
  names (the id's tag, else the home worker, which holds ``default``);
- ``POST /api/sessions`` (a new session): the workers in turn (round robin); a chosen id is
  passed on to its home by the worker (:class:`server.workers.PeerLists`);
- anything else (the page, ``GET /api/sessions``, presets, compare...): the home worker.

Plain HTTP requests are sent on with ``Connection: close`` (one request per connection, so
the next request of a keep-alive client is routed afresh); WebSockets stay open end to end.
SIGTERM or SIGINT stops the front and then the workers (each closes its streams with
``closed`` and 1001 first, ``server/sessions/shutdown.py``). A worker that dies is restarted on its
port (:mod:`server.front.supervise`, within ``IWIP_WORKER_RESTARTS`` per
``IWIP_WORKER_RESTART_WINDOW`` s, else the lab stops); until it answers again, requests
routed to it get ``503`` ``{"detail": "worker w1 is restarting; retry shortly"}`` (WebSocket
upgrades too), new sessions go to the other workers, and the other workers' sessions and
connections carry on untouched. Once it is back, so are the dead worker's sessions, under the
same ids (``server/runs/restore.py``; without a run library they answer ``404``).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import socket
import sys
from collections import Counter
from dataclasses import dataclass, field

from server.front import handoff
from server.front.supervise import Supervisor, Worker, start_workers, stop_workers, worker_env
from server.workers import route, session_of_path

__all__ = ["Router", "Worker", "handle", "run_front", "serve_workers", "start_workers", "stop_workers", "worker_env"]

MAX_HEAD = handoff.MAX_HEAD  # bytes of request line and headers
CHUNK = 65536
HEAD_TIMEOUT = 30.0  # s a client may take to send its request head
DEATH_WAIT = 1.0  # s a worker that closed a connection unanswered is given to be seen dead (503) before a 502
RETRY_AFTER = 1  # s a client is asked to wait before retrying a restarting worker


@dataclass
class Router:
    """Which worker a request goes to (see the module docstring)."""

    workers: list[Worker]
    home: str = "w0"
    _next: int = 0
    _by_tag: dict[str, Worker] = field(default_factory=dict)
    upgrades: Counter[str] = field(default_factory=Counter)
    """WebSocket upgrades by what became of them: a :class:`server.front.handoff.Outcome`'s value, or
    ``piped`` for a worker without a handoff socket."""

    def __post_init__(self) -> None:
        self._by_tag = {w.tag: w for w in self.workers}

    def pick(self, method: str, target: str) -> Worker:
        """The worker for a request line's method and target."""
        path = target.split("?", 1)[0]
        if method == "POST" and path.rstrip("/") == "/api/sessions":  # the next worker that is up
            n = len(self.workers)
            order = [self.workers[(self._next + k) % n] for k in range(n)]
            worker = next((w for w in order if w.up), order[0])
            self._next = self.workers.index(worker) + 1
            return worker
        sid = session_of_path(path)
        if sid is None:
            return self._by_tag[self.home]
        return self._by_tag[route(sid, self._by_tag, self.home)]


def _is_upgrade(head: bytes) -> bool:
    """The request head asks for an upgrade (a WebSocket)."""
    lines = head.lower().split(b"\r\n")[1:]
    return any(line.startswith(b"connection:") and b"upgrade" in line for line in lines) and any(
        line.startswith(b"upgrade:") for line in lines
    )


def _rewrite_head(head: bytes, upgrade: bool) -> bytes:
    """The request head with ``Connection: close`` unless it asks for an ``upgrade`` (a WebSocket)."""
    if upgrade:
        return head
    lines = head.split(b"\r\n")
    kept = [line for line in lines[1:] if line and not line.lower().startswith((b"connection:", b"keep-alive:"))]
    return b"\r\n".join([lines[0], *kept, b"Connection: close", b"", b""])


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, copied: list[int] | None = None) -> None:
    """Copy bytes until end of file (counting them in ``copied[0]``), then half-close the writer."""
    while True:
        data = await reader.read(CHUNK)
        if not data:
            break
        if copied is not None:
            copied[0] += len(data)
        writer.write(data)
        await writer.drain()
    if writer.can_write_eof() and (copied is None or copied[0]):  # nothing copied: the caller answers
        with contextlib.suppress(OSError):
            writer.write_eof()


async def _answer(writer: asyncio.StreamWriter, status: str, text: str, extra: str = "") -> None:
    body = json.dumps({"detail": text}).encode()
    writer.write(
        f"HTTP/1.1 {status}\r\nContent-Type: application/json\r\nContent-Length: {len(body)}\r\n{extra}Connection: close\r\n\r\n".encode()
        + body
    )
    with contextlib.suppress(OSError):
        await writer.drain()


async def _no_answer(writer: asyncio.StreamWriter, worker: Worker, restarting: str) -> None:
    """Answer a request the worker closed without a byte: 503 when it died (given up to
    ``DEATH_WAIT`` s to be seen dead), else 502."""
    for _ in range(int(DEATH_WAIT / 0.05)):
        if worker.exited() or not worker.up:
            await _answer(writer, "503 Service Unavailable", restarting, f"Retry-After: {RETRY_AFTER}\r\n")
            return
        await asyncio.sleep(0.05)
    await _answer(writer, "502 Bad Gateway", f"worker {worker.tag} closed the connection without an answer")


async def _hand_off(
    reader: asyncio.StreamReader, writer: asyncio.StreamWriter, path: str, head: bytes
) -> handoff.Outcome:
    """Offer the client's connection, whose ``head`` was read, to the worker's handoff socket at
    ``path`` (``server/front/handoff.py``); refused without asking when more than the head was read
    (those bytes would be lost). The client is not read meanwhile, and again once refused."""
    transport = writer.transport
    sock = writer.get_extra_info("socket")
    if sock is None or not isinstance(transport, asyncio.ReadTransport):
        return handoff.REFUSED
    transport.pause_reading()
    held = vars(reader).get("_buffer")  # (the bytes the reader holds beyond the head; unknown: not handed)
    if held is None or held:
        transport.resume_reading()
        return handoff.REFUSED
    outcome = await handoff.offer(path, sock.fileno(), head)
    if outcome is handoff.REFUSED:
        transport.resume_reading()
    return outcome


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
        restarting = f"worker {worker.tag} is restarting; retry shortly"
        if not worker.up:
            await _answer(writer, "503 Service Unavailable", restarting, f"Retry-After: {RETRY_AFTER}\r\n")
            return
        upgrade = _is_upgrade(head)
        if upgrade:
            outcome = await _hand_off(reader, writer, worker.handoff, head) if worker.handoff is not None else None
            router.upgrades[outcome.value if outcome is not None else "piped"] += 1
            if outcome is not None and outcome is not handoff.REFUSED:  # (the worker has it, or may: never piped then)
                return
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", worker.port)
        except OSError:
            if worker.exited():  # died a moment ago: the supervisor has not seen it yet
                await _answer(writer, "503 Service Unavailable", restarting, f"Retry-After: {RETRY_AFTER}\r\n")
            else:
                await _answer(writer, "502 Bad Gateway", f"worker {worker.tag} is not reachable")
            return
        up_writer.write(_rewrite_head(head, upgrade))
        answered = [0]
        tasks = [
            asyncio.ensure_future(_pipe(reader, up_writer)),
            asyncio.ensure_future(_pipe(up_reader, writer, answered)),
        ]
        # the answer's end (the worker closes) ends the connection; the client's end of file only half-closes
        await asyncio.wait([tasks[1]])
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, OSError, ConnectionError):
                await task
        if not answered[0]:  # closed with no answer: the worker died with the request in its backlog
            await _no_answer(writer, worker, restarting)
    finally:
        for w in (writer, up_writer):
            if w is not None:
                w.close()
                with contextlib.suppress(OSError, ConnectionError):
                    await w.wait_closed()


async def run_front(sock: socket.socket, router: Router, supervisor: Supervisor) -> str:
    """Serve ``sock`` until SIGTERM/SIGINT or a worker dies past its restart budget; then stop
    the front and the workers (no restart while stopping). Returns why it stopped."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    server = await asyncio.start_server(lambda r, w: handle(router, r, w), sock=sock, limit=MAX_HEAD)
    kept = asyncio.ensure_future(supervisor.run())
    signalled = asyncio.ensure_future(stop.wait())
    await asyncio.wait([kept, signalled], return_when=asyncio.FIRST_COMPLETED)
    supervisor.stopping = True
    why = kept.result() if kept.done() else "stopped"
    for task in (kept, signalled):
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
    server.close()  # no new connections; open ones end as the workers close them
    await asyncio.to_thread(stop_workers, supervisor.workers)
    return why


def serve_workers(
    sock: socket.socket, workers: list[Worker], *, token: str | None, restarts: int = 5, window: float = 60.0
) -> int:
    """Route ``sock`` to the started ``workers`` until stopped, restarting those that die (at most
    ``restarts`` per ``window`` s each, with the lab's ``token``), then stop them; returns the exit status."""
    router = Router(workers, home=workers[0].tag)
    supervisor = Supervisor(workers, token=token, restarts=restarts, window=window)
    try:
        why = asyncio.run(run_front(sock, router, supervisor))
    finally:
        stop_workers(workers)
    if why != "stopped":
        print(f"error: {why}; the lab stopped", file=sys.stderr)
        return 1
    return 0
