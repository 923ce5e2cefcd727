"""nginx's bounds in front of a lab process (deploy/nginx/iwip-lab.conf, docs/deployment.md): a
client address beyond ``limit_conn`` gets 503 and a body beyond ``client_max_body_size`` 413
before it is sent (a chunked one: once it passes the limit), each as JSON naming the bound,
while another client is served; a body that does not come and a head never finished are
closed (nginx logs them as 408, sends nothing). The shipped file runs with three values lowered
so the test is short: 20 connections per address, 2 s for a head, 5 s between two reads of a body.
"""

from __future__ import annotations

import json
import os
import re
import socket
from pathlib import Path

import httpx

from bench.served import free_port

from .drive import wait_health
from .labs import CONF, LabProcess, lab_env, nginx

PER_ADDRESS = 20
OPENED = 300
OTHER = "127.0.0.2"  # another client address on the loopback network
LOWERED = {
    "limit_conn iwip_per_address 200;": f"limit_conn iwip_per_address {PER_ADDRESS};",
    "client_header_timeout 10s;": "client_header_timeout 2s;",
    "client_body_timeout 30s;": "client_body_timeout 5s;",  # well beyond the time 300 heads take to send
}


def _lowered() -> str:
    conf = CONF.read_text()
    for shipped, lowered in LOWERED.items():
        conf, n = re.subn(re.escape(shipped), lowered, conf)
        assert n == 1, shipped
    return conf


def _answer(sock: socket.socket) -> bytes:
    """What nginx sends until it closes the connection (a reset after its answer ends it too)."""
    got = b""
    try:
        while chunk := sock.recv(65536):
            got += chunk
    except ConnectionResetError:
        pass
    return got


def _chunked(size: int) -> bytes:
    """A chunked request body of ``size`` bytes (64 KiB chunks) and its last chunk."""
    chunk = b"x" * 65536
    return b"".join(b"%x\r\n%s\r\n" % (len(chunk), chunk) for _ in range(size // len(chunk))) + b"0\r\n\r\n"


def _detail(answer: bytes) -> str:
    detail: str = json.loads(answer.split(b"\r\n\r\n", 1)[1])["detail"]
    return detail


def test_nginx_caps_a_client_times_out_its_bodies_and_refuses_a_large_one(tmp_path: Path) -> None:
    ports = {"w0": free_port(), "w1": free_port()}  # w1 is not started: every request here goes to w0
    env = lab_env("w0", ports, None, {**os.environ, "IWIP_DATA_DIR": str(tmp_path / "data")})
    lab = LabProcess("w0", ports["w0"], env)
    front = free_port()
    head = f"POST /api/sessions HTTP/1.1\r\nHost: 127.0.0.1:{front}\r\nContent-Type: application/json\r\n"
    lab.start()
    try:
        lab.wait_up(180.0, None)
        with nginx(tmp_path, front, ports, conf=_lowered()):
            base = f"http://127.0.0.1:{front}"
            wait_health(base, timeout=30)
            other = httpx.Client(transport=httpx.HTTPTransport(local_address=OTHER), base_url=base, timeout=30)

            with socket.create_connection(("127.0.0.1", front), timeout=60) as large:
                large.sendall(f"{head}Content-Length: {100 * 2**20}\r\n\r\n".encode())  # the body never sent
                answer = _answer(large)
            assert answer.startswith(b"HTTP/1.1 413 ") and "client_max_body_size" in _detail(answer)
            with socket.create_connection(("127.0.0.1", front), timeout=60) as streamed:
                try:  # 2 MiB sent chunked, no Content-Length: refused once the limit is passed
                    streamed.sendall(f"{head}Transfer-Encoding: chunked\r\n\r\n".encode() + _chunked(2 * 2**20))
                except OSError:  # closed by nginx after its 413
                    pass
                answer = _answer(streamed)
            assert answer.startswith(b"HTTP/1.1 413 ") and "client_max_body_size" in _detail(answer), answer[:200]

            held = [socket.create_connection(("127.0.0.1", front), timeout=60) for _ in range(OPENED)]
            try:
                for sock in held:  # a head and part of its body: the rest never comes
                    sock.sendall(f'{head}Content-Length: 100\r\n\r\n{{"start"'.encode())
                assert other.get("/api/health").status_code == 200  # while this address holds its most
                answers = [_answer(sock) for sock in held]
            finally:
                for sock in held:
                    sock.close()
            timed_out = [a for a in answers if a == b""]  # nginx closes without an answer (its log says 408)
            refused = [a for a in answers if a.startswith(b"HTTP/1.1 503 ")]
            assert len(timed_out) == PER_ADDRESS and len(refused) == OPENED - PER_ADDRESS
            assert "limit_conn" in _detail(refused[0]) and b"retry-after: 1" in refused[0].lower()

            with socket.create_connection(("127.0.0.1", front), timeout=60) as partial:
                partial.sendall(f"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1:{front}\r\n".encode())  # never finished
                assert b" 200 " not in _answer(partial)  # closed: the head did not come within its time
            assert httpx.get(f"{base}/api/health", timeout=30).status_code == 200  # this address again
            other.close()
    finally:
        lab.stop()
