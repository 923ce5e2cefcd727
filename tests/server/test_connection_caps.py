"""One lab process bounds what one client can hold (server/connections.py, docs/deployment.md): a
client address beyond IWIP_MAX_CONNECTIONS_PER_CLIENT gets 503 at once, a connection without a
complete head within IWIP_HEADER_TIMEOUT and a body not complete within IWIP_BODY_TIMEOUT are
closed (408 when part of a request came), while another client is served throughout; a proxy's
address (IWIP_PROXY_ADDRESSES) is held to the total cap only; a closed WebSocket frees its place;
the refusals are one log line per interval with the count of the rest (server/log_limits.py), in
a served lab's stderr too; the cap on connections stays below the process's file descriptors."""

from __future__ import annotations

import json
import logging
import resource
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest
import websockets.sync.client

from bench.served import served_lab
from server.log_limits import SUMMARY, RepeatLimit

from .helpers import LiveServer, wait_for

PER_CLIENT = 20
OPENED = 300
OTHER = "127.0.0.2"  # another client address on the loopback network


class Lines(logging.Handler):
    """The messages of the records that pass its filters."""

    def __init__(self) -> None:
        super().__init__()
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


class Clock:
    """A clock the test moves."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _answer(sock: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection."""
    got = b""
    while chunk := sock.recv(65536):
        got += chunk
    return got


def _detail(answer: bytes) -> str:
    detail: str = json.loads(answer.split(b"\r\n\r\n", 1)[1])["detail"]
    return detail


def _other_client_served(port: int) -> bool:
    transport = httpx.HTTPTransport(local_address=OTHER)
    with httpx.Client(transport=transport, timeout=30) as other:
        return other.get(f"http://127.0.0.1:{port}/api/health").status_code == 200


@pytest.fixture
def refusals() -> Iterator[tuple[Lines, RepeatLimit, Clock]]:
    """The lines of the connection bounds' logger, through a repeat limit of one hour on a test clock."""
    clock = Clock()
    limit = RepeatLimit(3600.0, clock=clock)
    lines = Lines()
    lines.addFilter(limit)
    logger = logging.getLogger("iwip.connections")
    logger.addHandler(lines)
    try:
        yield lines, limit, clock
    finally:
        logger.removeHandler(lines)


def _connect(port: int, n: int) -> list[socket.socket]:
    return [socket.create_connection(("127.0.0.1", port), timeout=60) for _ in range(n)]


def test_one_client_is_capped_and_timed_out_while_another_is_served(
    live_server: Callable[..., LiveServer], refusals: tuple[Lines, RepeatLimit, Clock]
) -> None:
    lab = live_server(max_connections_per_client=PER_CLIENT, body_timeout=1.0)
    bounds = lab.app.state.connections
    held = _connect(lab.port, OPENED)  # accepted in this order: the first PER_CLIENT admitted, the rest refused
    try:
        refused = [_answer(sock) for sock in held[PER_CLIENT:]]
        assert _other_client_served(lab.port)  # while this client holds its most
        for sock in held[:PER_CLIENT]:  # the admitted ones are served
            sock.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        served = [_answer(sock) for sock in held[:PER_CLIENT]]
    finally:
        for sock in held:
            sock.close()
    assert all(a.startswith(b"HTTP/1.1 503 ") for a in refused)
    assert "IWIP_MAX_CONNECTIONS_PER_CLIENT" in _detail(refused[0]) and b"retry-after: 1" in refused[0]
    assert all(a.startswith(b"HTTP/1.1 200 ") for a in served)
    assert wait_for(lambda: "127.0.0.1" not in bounds.per_host)

    lines, limit, clock = refusals  # 280 refusals: one line, and the count of the rest once the hour is over
    said = [m for m in lines.messages if "IWIP_MAX_CONNECTIONS_PER_CLIENT" in m]
    assert len(said) == 1
    clock.now += 3600.0
    assert limit.flush() == 1
    assert lines.messages[-1].endswith(f"[{OPENED - PER_CLIENT - 1} more like this in 3600 s, not logged]")

    bodies = _connect(lab.port, PER_CLIENT)  # a head and part of a body each, the rest never sent
    heads = _connect(lab.port, 1)  # beyond the cap
    try:
        for sock in bodies:
            sock.sendall(b'POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 100\r\n\r\n{"a"')
        assert _answer(heads[0]).startswith(b"HTTP/1.1 503 ")
        assert _other_client_served(lab.port)
        late = [_answer(sock) for sock in bodies]
    finally:
        for sock in bodies + heads:
            sock.close()
    assert all(a.startswith(b"HTTP/1.1 408 ") for a in late)
    assert "IWIP_BODY_TIMEOUT" in _detail(late[0])
    assert wait_for(lambda: "127.0.0.1" not in bounds.per_host)
    assert httpx.get(f"{lab.http}/api/health", timeout=30).status_code == 200  # this client again, once closed


def test_a_head_not_complete_in_time_is_closed(live_server: Callable[..., LiveServer]) -> None:
    lab = live_server(header_timeout=1.0)
    with (
        socket.create_connection(("127.0.0.1", lab.port), timeout=60) as silent,
        socket.create_connection(("127.0.0.1", lab.port), timeout=60) as partial,
    ):
        partial.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # a head never finished
        assert _answer(silent) == b""  # nothing sent: closed without a word
        answer = _answer(partial)
    assert answer.startswith(b"HTTP/1.1 408 ") and "IWIP_HEADER_TIMEOUT" in _detail(answer)
    assert wait_for(lambda: not lab.app.state.connections.open)


def test_beyond_the_total_cap_a_connection_gets_503_naming_it(live_server: Callable[..., LiveServer]) -> None:
    lab = live_server(max_connections=10)
    held = _connect(lab.port, 10)
    try:
        assert wait_for(lambda: len(lab.app.state.connections.open) == 10)
        with socket.create_connection(("127.0.0.1", lab.port), timeout=60) as beyond:
            answer = _answer(beyond)
    finally:
        for sock in held:
            sock.close()
    assert answer.startswith(b"HTTP/1.1 503 ") and "IWIP_MAX_CONNECTIONS" in _detail(answer)
    assert b"retry-after: 1" in answer.lower()
    assert wait_for(lambda: httpx.get(f"{lab.http}/api/health", timeout=30).status_code == 200)


def test_a_proxy_address_is_held_to_the_total_cap_only(live_server: Callable[..., LiveServer]) -> None:
    lab = live_server(max_connections_per_client=2, proxy_addresses=["127.0.0.1"])
    held = _connect(lab.port, 5)  # nginx's connections, all from one address
    try:
        assert wait_for(lambda: len(lab.app.state.connections.open) == 5)
        assert httpx.get(f"{lab.http}/api/health", timeout=30).status_code == 200  # a sixth
    finally:
        for sock in held:
            sock.close()


def test_a_closed_websocket_frees_its_place(live_server: Callable[..., LiveServer]) -> None:
    lab = live_server(max_connections_per_client=2)
    for _ in range(6):  # three times the cap, one after the other
        with websockets.sync.client.connect(f"{lab.ws}/api/sessions/default/stream", open_timeout=30) as ws:
            assert json.loads(ws.recv(timeout=30))["type"] == "hello"
        assert wait_for(lambda: "127.0.0.1" not in lab.app.state.connections.per_host)
    assert httpx.get(f"{lab.http}/api/health", timeout=30).status_code == 200


@pytest.mark.integration
@pytest.mark.timeout(300)
def test_a_served_lab_logs_a_flood_of_refusals_in_one_line() -> None:
    env = {
        "IWIP_MAX_CONNECTIONS_PER_CLIENT": "10",
        "IWIP_LOG_REPEAT_INTERVAL": "3600",
        "IWIP_DEFAULT_AUTOSTART": "false",
    }
    with served_lab(env, start_timeout=180.0) as (proc, port):
        held = _connect(port, 210)  # 10 held, 200 refused
        try:
            refused = [a for a in (_answer(sock) for sock in held[10:]) if a.startswith(b"HTTP/1.1 503 ")]
        finally:
            for sock in held:
                sock.close()
        assert len(refused) == 200
    assert proc.stderr is not None
    said = [line for line in proc.stderr.read().decode().splitlines() if "IWIP_MAX_CONNECTIONS_PER_CLIENT" in line]
    assert len(said) == 1, said[:3]


def test_repeats_are_one_line_per_kind_per_interval_with_the_count() -> None:
    clock = Clock()
    limit = RepeatLimit(10.0, clock=clock)
    lines = Lines()
    lines.addFilter(limit)
    logger = logging.getLogger("iwip.test-repeats")  # a logger of this test alone
    logger.propagate = False
    logger.setLevel(logging.INFO)
    logger.addHandler(lines)
    try:
        for i in range(5):
            logger.warning("disk full on %s", "runs.sqlite")
            logger.error("Too many open files")
            logger.info("row %d", i)  # below WARNING: never limited
        assert lines.messages == ["disk full on runs.sqlite", "Too many open files"] + [f"row {i}" for i in range(5)]
        clock.now = 9.9
        logger.warning("disk full on %s", "runs.sqlite")
        assert limit.flush() == 0  # the interval is not over
        clock.now = 10.0
        logger.warning("disk full on %s", "runs.sqlite")  # the next interval's first: with the repeats before
        assert lines.messages[-1] == "disk full on runs.sqlite [5 more like this in 10 s, not logged]"
        clock.now = 20.0
        assert limit.flush() == 1  # the quiet kind's repeats, counted once its interval is over
        assert lines.messages[-1] == "Too many open files [4 more like this in 10 s, not logged]"
        assert limit.flush() == 0
    finally:
        logger.removeHandler(lines)


CAP = """
import json, sys
from server.connections import connection_cap
from server.settings import Settings
print(json.dumps(connection_cap(Settings(max_connections=1000, fd_reserve=256))))
"""


@pytest.mark.integration
@pytest.mark.parametrize(("soft", "hard", "cap"), [(300, 300, 44), (1024, 4096, 1000)])
def test_the_connection_cap_stays_below_the_file_descriptor_limit(soft: int, hard: int, cap: int) -> None:
    def limit() -> None:  # the child's RLIMIT_NOFILE
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))

    root = Path(__file__).resolve().parents[2]
    done = subprocess.run(
        [sys.executable, "-c", CAP], cwd=root, capture_output=True, text=True, preexec_fn=limit, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == cap  # 300 - 256 when the hard limit is 300; raised to 1256 otherwise
    assert ("capped at 44" in done.stderr) == (cap == 44)
    assert ("one client can hold them all" in done.stderr) == (cap == 44)  # the per-client cap, 200, is not below


def test_summary_records_are_never_limited() -> None:
    limit = RepeatLimit(10.0, clock=Clock())
    record = logging.LogRecord("x", logging.WARNING, __file__, 1, "m", None, None)
    setattr(record, SUMMARY, True)
    assert limit.filter(record) and limit.filter(record)
