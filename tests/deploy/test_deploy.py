"""Several lab processes as one lab: the routing front of ``serve --workers`` and the nginx
deployment (deploy/nginx/iwip-lab.conf, README), each in front of the same two lab processes.

The two processes are started as ``serve --workers`` starts them (worker tag, home worker,
peers, one token: ``server.front.workers_front.worker_env``, the variables the README gives for
several hosts). Through each front: sessions made on both workers (their ids say which),
each reached by its id for the API, the binary stream and the 3D view (viser's WebSocket),
``default`` shared, private sessions invisible to another browser, one list spanning both
workers, the token required. nginx is Debian's, run as a plain process with the
repository's configuration file, only its addresses replaced by free loopback ports.
(``iwip-lab serve`` itself with two workers, SIGTERM included: tests/server/test_shutdown.py.)
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import os
import re
import shutil
import socket
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from bench.served import free_port
from server.front.workers_front import Router, Worker, handle, start_workers, stop_workers
from server.main import bind
from server.workers import route, tag_of

from .drive import drive, wait_health

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "deploy" / "nginx" / "iwip-lab.conf"
TOKEN = "a-token-for-the-whole-lab"


def test_route_follows_the_id_tag_else_the_home_worker() -> None:
    tags = {"w0", "w1", "w2"}
    assert route("w2-abcdef", tags, "w0") == "w2"
    assert route("default", tags, "w0") == "w0"
    assert route("w7-abcdef", tags, "w0") == "w0"  # a tag no worker has: the home
    assert route("mine", tags, "w0") == "w0" and tag_of("W1-x") is None and tag_of("w1x") is None


@pytest.fixture(scope="module")
def workers() -> Iterator[list[Worker]]:
    pool = start_workers(2, TOKEN)
    try:
        yield pool
    finally:
        stop_workers(pool)


def _check(found: dict[str, object]) -> None:
    made = found["made"]
    assert isinstance(made, list) and {tag_of(sid) for sid in made} == {"w0", "w1"}  # both hold sessions
    views = found["views"]
    assert isinstance(views, dict) and all(n > 0 for n in views.values())
    assert found["refused_3d"]


@contextlib.contextmanager
def _front(router: Router) -> Iterator[int]:
    """The routing front on a free loopback port, served by a thread's event loop; yields the port."""
    sock = bind("127.0.0.1", 0)
    loop = asyncio.new_event_loop()
    started = threading.Event()
    stop = asyncio.Event()

    async def serve() -> None:
        server = await asyncio.start_server(lambda r, w: handle(router, r, w), sock=sock)
        started.set()
        await stop.wait()
        server.close()
        others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        for task in others:
            task.cancel()
        await asyncio.gather(*others, return_exceptions=True)

    thread = threading.Thread(target=lambda: loop.run_until_complete(serve()), daemon=True)
    thread.start()
    try:
        assert started.wait(10)
        yield sock.getsockname()[1]
    finally:
        loop.call_soon_threadsafe(stop.set)
        thread.join(timeout=10)
        loop.close()


@pytest.mark.timeout(120)
@pytest.mark.parametrize("handoff", [True, False], ids=["handed-off", "piped"])
def test_the_routing_front_makes_two_workers_one_lab(workers: list[Worker], handoff: bool) -> None:
    """With each worker's handoff socket every WebSocket (streams, 3D) is handed to its worker
    (server/front/handoff.py); without, the front pipes them: the same lab either way."""
    assert all(w.handoff is not None for w in workers)  # (start_workers gives each its socket)
    router = Router(workers if handoff else [dataclasses.replace(w, handoff=None) for w in workers], home="w0")
    with _front(router) as port:
        _check(drive(f"127.0.0.1:{port}", token=TOKEN, compare=True))
    # (streams and 3D views on both workers, and the refused ones)
    assert set(router.upgrades) == {"handed" if handoff else "piped"} and sum(router.upgrades.values()) >= 4


@pytest.mark.timeout(60)
def test_an_upgrade_sent_with_more_bytes_than_its_head_is_piped_not_handed(workers: list[Worker]) -> None:
    """Bytes the front read beyond the head would be lost to a handed-off connection: it pipes those."""
    router = Router(workers, home="w0")
    head = (
        "GET /api/sessions/default/stream HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n"
        "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
        f"Authorization: Bearer {TOKEN}\r\n\r\n"
    )
    with _front(router) as port, socket.create_connection(("127.0.0.1", port), timeout=10) as client:
        client.sendall(head.encode() + b"\x81\x82\x00\x00\x00\x00hi")  # (and a masked text frame at once)
        answer = client.recv(4096)
    assert answer.startswith(b"HTTP/1.1 101") and router.upgrades == {"refused": 1}  # the worker answered, piped


def nginx_binary() -> str:
    """Debian's nginx (``./lab test`` installs it when missing)."""
    found = shutil.which("nginx") or ("/usr/sbin/nginx" if os.access("/usr/sbin/nginx", os.X_OK) else None)
    assert found, "nginx is not installed: ./lab test installs Debian's nginx (apt-get install nginx)"
    return found


def render(conf: str, front: int, w0: int, w1: int) -> str:
    """The repository's configuration with its example addresses replaced."""
    conf = conf.replace("127.0.0.1:8101", f"127.0.0.1:{w0}").replace("127.0.0.1:8102", f"127.0.0.1:{w1}")
    out, n = re.subn(r"listen 8000;", f"listen 127.0.0.1:{front};", conf)
    assert n == 1
    return out


@pytest.mark.timeout(120)
def test_nginx_routes_two_lab_processes_by_session_id(workers: list[Worker], tmp_path: Path) -> None:
    nginx = nginx_binary()
    front = free_port()
    by_tag = {w.tag: w.port for w in workers}
    (tmp_path / "iwip-lab.conf").write_text(render(CONF.read_text(), front, by_tag["w0"], by_tag["w1"]))
    (tmp_path / "logs").mkdir()
    temp = tmp_path / "temp"
    temp.mkdir()
    paths = "\n".join(
        f"    {kind}_temp_path {temp}/{kind};" for kind in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi")
    )
    (tmp_path / "nginx.conf").write_text(
        f"pid {tmp_path}/nginx.pid;\ndaemon off;\nevents {{ worker_connections 256; }}\n"
        f"http {{\n    access_log off;\n{paths}\n    include {tmp_path}/iwip-lab.conf;\n}}\n"
    )
    args = [nginx, "-p", str(tmp_path), "-e", str(tmp_path / "logs" / "error.log"), "-c", str(tmp_path / "nginx.conf")]
    checked = subprocess.run([*args, "-t"], capture_output=True, text=True)
    assert checked.returncode == 0, checked.stderr
    proxy = subprocess.Popen(args, stderr=subprocess.PIPE)
    try:
        wait_health(f"http://127.0.0.1:{front}", timeout=20, token=TOKEN)
        _check(drive(f"127.0.0.1:{front}", token=TOKEN))
    finally:
        proxy.terminate()
        try:
            proxy.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proxy.kill()
            proxy.wait()
