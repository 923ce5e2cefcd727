"""A lab process bounds the connections it serves (uvicorn's public settings, docs/deployment.md):
beyond ``IWIP_MAX_CONNECTIONS`` new requests get 503 until some close, and an idle keep-alive
connection is closed after ``IWIP_KEEP_ALIVE_TIMEOUT``."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

import httpx
import pytest

from bench.served import served_lab

pytestmark = pytest.mark.integration  # a lab in a subprocess
BOUND = 10


def _wait(found: Callable[[], bool], what: str, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while not found():
        assert time.monotonic() < end, f"{what} within {timeout:g} s"
        time.sleep(0.05)


def _health(port: int) -> int:
    return httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=10).status_code


@pytest.mark.timeout(300)
def test_beyond_max_connections_requests_get_503_and_an_idle_keep_alive_is_closed() -> None:
    env = {"IWIP_MAX_CONNECTIONS": str(BOUND), "IWIP_KEEP_ALIVE_TIMEOUT": "1", "IWIP_DEFAULT_AUTOSTART": "false"}
    with served_lab(env, start_timeout=180.0) as (_, port):
        assert _health(port) == 200
        held = [socket.create_connection(("127.0.0.1", port), timeout=30) for _ in range(BOUND)]
        try:
            for sock in held:  # a request head never finished: each connection stays open
                sock.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
            _wait(lambda: _health(port) == 503, "no 503 with the bound's connections held")
        finally:
            for sock in held:
                sock.close()
        _wait(lambda: _health(port) == 200, "no 200 once they closed")
        with socket.create_connection(("127.0.0.1", port), timeout=30) as idle:
            idle.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            answer = b""
            while b"\r\n\r\n" not in answer:
                answer += idle.recv(4096)
            assert answer.startswith(b"HTTP/1.1 200")
            rest = idle.recv(4096)  # the body, then nothing until the server closes the idle connection
            while rest:
                rest = idle.recv(4096)
