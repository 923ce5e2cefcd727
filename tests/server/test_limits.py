"""Input limits: unsimulatable configurations, strict booleans, finite numbers, body size, bounded
error lists and the error answers declared in the OpenAPI."""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from typing import Any

import uvicorn
from fastapi.testclient import TestClient
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.app import create_app
from server.main import bind, uvicorn_config

from .helpers import LiveServer, headless, lab_settings, manager_of, same, wait_for

JSON = {"content-type": "application/json"}
HUGE_INT = "1" + "0" * 400  # a JSON integer above 1e308


def _refused(r: Any, loc: list[Any]) -> str:
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail[0]["loc"] == loc, detail
    return str(detail[0]["msg"])


def test_the_three_500_cases_are_422_naming_the_field_and_nothing_changes(client: TestClient) -> None:
    client.patch("/api/sessions/default/params", json={"controller.name": "lqr"})
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 50})
    session = manager_of(client).get("default")
    config, events, log = dict(session.sim.config), list(session.sim.events), session.sim.log.copy()

    msg = _refused(
        client.patch("/api/sessions/default/params", json={"controller.lqr.q_wheel": 0.0}),
        ["body", "controller.lqr.q_wheel"],
    )
    assert "Riccati" in msg
    zero = {"plant.i1": 0.0, "plant.l": 0.0, "plant.L1": 0.0}
    msg = _refused(client.patch("/api/sessions/default/params", json=zero), ["body", "plant.i1"])
    assert "inertia" in msg and "0 kg m^2" in msg
    raw = f'{{"plant.m": {HUGE_INT}}}'.encode()
    msg = _refused(
        client.request("PATCH", "/api/sessions/default/params", content=raw, headers=JSON), ["body", "plant.m"]
    )
    assert "largest float" in msg
    # the same refusals when they would only apply at the next reset, or on a new session
    pending = {"sim.dt": 0.05, "plant.i1": 0.0, "plant.l": 0.0, "plant.L1": 0.0}
    _refused(client.patch("/api/sessions/default/params", json=pending), ["body", "plant.i1"])
    r = client.post("/api/sessions", json={"params": zero})
    _refused(r, ["body", "params", "plant.i1"])
    r = client.post("/api/sessions", json={"controller": "lqr", "params": {"controller.lqr.q_wheel": 0.0}})
    _refused(r, ["body", "params", "controller.lqr.q_wheel"])

    assert session.sim.config == config and session.sim.events == events and session.sim.pending == {}
    assert same(session.sim.log, log) and manager_of(client).ids() == ["default"]
    info = client.post("/api/sessions/default/control", json={"action": "step", "steps": 50}).json()
    assert info["step"] == 100  # the session still works


def test_booleans_are_strict_and_numbers_finite(client: TestClient) -> None:
    for value in (0, 1):
        _refused(
            client.patch("/api/sessions/default/params", json={"actuator.motor": value}), ["body", "actuator.motor"]
        )
        r = client.post("/api/sessions", json={"start": value})
        _refused(r, ["body", "start"])
        r = client.put("/api/sessions/default/wizard", json={"apply": value})
        _refused(r, ["body", "apply"])
    assert client.patch("/api/sessions/default/params", json={"actuator.motor": True}).status_code == 200
    for raw in (
        b'{"push.t": 1e400}',
        b'{"push.t": Infinity}',
        b'{"push.t": NaN}',
        f'{{"push.t": {HUGE_INT}}}'.encode(),
    ):
        r = client.request("PATCH", "/api/sessions/default/params", content=raw, headers=JSON)
        _refused(r, ["body", "push.t"])
    # infinity stays writable as the documented string
    assert client.patch("/api/sessions/default/params", json={"push.t": "inf"}).status_code == 200
    r = client.request(
        "POST", "/api/sessions/default/disturbance", content=f'{{"force": {HUGE_INT}}}'.encode(), headers=JSON
    )
    _refused(r, ["body", "force"])


def test_error_lists_are_bounded(make_client: Callable[..., TestClient]) -> None:
    client = make_client(max_errors=5)
    body = {f"no.such.key{i}": 1 for i in range(300)}
    detail = client.patch("/api/sessions/default/params", json=body).json()["detail"]
    assert len(detail) == 6 and detail[-1]["type"] == "too_many_errors" and "295 more" in detail[-1]["msg"]
    assert all(d["loc"][0] == "body" for d in detail[:5])


def _raw_http(port: int, head: bytes, body: bytes = b"") -> bytes:
    """Send ``head`` (+ ``body``) and read the whole answer (a server that waits for a body
    never sent answers nothing: the read times out after 60 s, an error)."""
    with socket.create_connection(("127.0.0.1", port), timeout=60) as sock:
        sock.sendall(head + body)
        chunks = []
        while True:
            try:
                data = sock.recv(65536)
            except ConnectionResetError:
                break
            if not data:
                break
            chunks.append(data)
            if b"\r\n\r\n" in b"".join(chunks) and b'"}' in data:
                break
    return b"".join(chunks)


def test_a_2_mb_body_gets_413_without_being_read(live_server: Callable[..., LiveServer]) -> None:
    server = live_server()
    size = 2 * 1024 * 1024
    head = (
        f"PATCH /api/sessions/default/params HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
        f"Content-Type: application/json\r\nContent-Length: {size}\r\n\r\n"
    ).encode()
    answer = _raw_http(server.port, head)  # the body is never sent: answered all the same
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    assert b"IWIP_MAX_BODY_BYTES" in answer
    # chunked (no Content-Length): refused once the counted bytes pass the limit
    chunk = b"x" * 65536
    body = b"".join(b"%x\r\n%s\r\n" % (len(chunk), chunk) for _ in range(32)) + b"0\r\n\r\n"
    head = (
        f"PATCH /api/sessions/default/params HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
        "Content-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n"
    ).encode()
    answer = _raw_http(server.port, head, body)
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    assert server.manager.get("default").sim.events == []


def test_a_body_within_the_limit_is_passed_on_whole(make_client: Callable[..., TestClient]) -> None:
    client = make_client(max_body_bytes=4096)
    pad = " " * 3000
    r = client.request(
        "PATCH", "/api/sessions/default/params", content=f'{{"controller.astw.mu": 0.02{pad}}}'.encode(), headers=JSON
    )
    assert r.status_code == 200 and r.json()["applied"] == {"controller.astw.mu": 0.02}
    r = client.request(
        "PATCH",
        "/api/sessions/default/params",
        content=f'{{"controller.astw.mu": 0.03{pad * 2}}}'.encode(),
        headers=JSON,
    )
    assert r.status_code == 413 and "4 KiB" in r.json()["detail"]
    assert manager_of(client).get("default").sim.config["controller.astw.mu"] == 0.02


def test_every_operation_declares_its_error_answers(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    ops = [(p, m, op) for p, item in doc["paths"].items() for m, op in item.items()]
    assert len(ops) >= 25
    for path, method, op in ops:
        codes = set(op["responses"])
        assert {"401", "403"} <= codes, (method, path)
        if "{" in path:
            assert "404" in codes, (method, path)
        if method in ("post", "put", "patch"):
            assert {"400", "413", "422"} <= codes, (method, path)
        if op.get("parameters"):
            assert "422" in codes, (method, path)
        if path.startswith("/api/sessions") and method != "get":
            assert "409" in codes, (method, path)
        if "compare" in path:
            assert "429" in codes, (method, path)
        for code, answer in op["responses"].items():
            if code[0] == "4":
                ref = answer["content"]["application/json"]["schema"]["$ref"]
                assert ref.split("/")[-1] in doc["components"]["schemas"]


def test_a_refused_body_leaves_the_twin_run_identical(client: TestClient) -> None:
    client.patch("/api/sessions/default/params", json={"actuator.motor": 1})
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 200})
    assert same(manager_of(client).get("default").sim.log, (lambda s: (s.step(200), s)[1])(headless()).log)


def test_a_runs_changes_are_bounded_and_the_refusal_changes_nothing(make_client: Callable[..., TestClient]) -> None:
    """Every change since the reset stays in memory (replay document, fork): at ``max_run_events``
    the next one is a 409 naming the setting, the run and its replay are untouched, a drag's
    release still goes through, and a reset starts a new count."""
    client = make_client(max_run_events=3)
    url = "/api/sessions/default"
    for k1 in (1.0, 2.0):  # push.force in N: a live key of every preset
        assert client.patch(f"{url}/params", json={"push.force": k1}).status_code == 200
    assert client.post(f"{url}/disturbance", json={"force": 5.0}).status_code == 200
    client.post(f"{url}/control", json={"action": "step", "steps": 50})
    before = client.get(f"{url}/config").json()
    for refused in (
        client.patch(f"{url}/params", json={"push.force": 9.0}),
        client.post(f"{url}/disturbance", json={}),
    ):
        assert refused.status_code == 409 and "IWIP_MAX_RUN_EVENTS" in refused.json()["detail"]
    session = manager_of(client).get("default")
    assert client.get(f"{url}/config").json() == before and len(session.sim.events) == 3
    session.hold_push(0.0)  # releasing a held force is never refused
    assert len(session.sim.events) == 4
    client.post(f"{url}/control", json={"action": "reset"})
    assert client.patch(f"{url}/params", json={"push.force": 9.0}).status_code == 200


def test_a_websocket_message_beyond_the_body_limit_closes_the_socket_with_1009() -> None:
    """The lab's own uvicorn configuration (server/main.py): a message of 128 KiB on the stream of
    a lab whose IWIP_MAX_BODY_BYTES is 64 KiB closes it with 1009 (uvicorn's default took 16 MiB);
    a small message on a new stream is read as before."""
    settings = lab_settings(max_body_bytes=64 * 1024)
    sock = bind("127.0.0.1", 0)
    server = uvicorn.Server(uvicorn_config(create_app(settings), settings))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        assert wait_for(lambda: server.started, timeout=60)
        url = f"ws://127.0.0.1:{sock.getsockname()[1]}/api/sessions/default/stream"
        with connect(url, max_size=None) as ws:
            assert '"hello"' in str(ws.recv(timeout=30))
            ws.send("x" * (128 * 1024))
            code = None
            try:
                for _ in range(100):  # (the stream's own messages, until the close)
                    ws.recv(timeout=10)
            except ConnectionClosed as exc:
                code = exc.rcvd.code if exc.rcvd is not None else None
            except TimeoutError:
                pass
        assert code == 1009
        with connect(url, max_size=None) as ws:
            assert '"hello"' in str(ws.recv(timeout=30))
            ws.send("x" * 1024)
            ws.recv(timeout=30)  # the stream goes on
    finally:
        server.should_exit = True
        thread.join(timeout=30)
        sock.close()


def _send_while_reading(port: int, head: bytes, body: bytes) -> bytes:
    """Send ``head`` then ``body`` (as a client that streams it) while reading the answer; the
    server may close before the body is all sent (the send then fails, the answer stays read)."""
    answer: list[bytes] = []
    with socket.create_connection(("127.0.0.1", port), timeout=60) as sock:

        def read() -> None:
            while True:
                try:
                    data = sock.recv(65536)
                except OSError:
                    return
                if not data:
                    return
                answer.append(data)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        try:
            sock.sendall(head)
            for at in range(0, len(body), 65536):
                sock.sendall(body[at : at + 65536])
        except OSError:  # closed by the server after its 413
            pass
        reader.join(timeout=60)
    return b"".join(answer)


def test_a_large_body_sent_in_full_gets_413_however_it_is_framed(live_server: Callable[..., LiveServer]) -> None:
    """16 MiB actually sent (not only declared), with a Content-Length and chunked: 413 naming the
    setting both ways, nothing applied."""
    server = live_server()
    size = 16 * 2**20
    start = f"PATCH /api/sessions/default/params HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
    head = f"{start}Content-Type: application/json\r\nContent-Length: {size}\r\n\r\n".encode()
    answer = _send_while_reading(server.port, head, b"x" * size)
    assert answer.startswith(b"HTTP/1.1 413") and b"IWIP_MAX_BODY_BYTES" in answer, answer[:200]
    chunk = b"x" * 65536
    chunked = b"".join(b"%x\r\n%s\r\n" % (len(chunk), chunk) for _ in range(size // len(chunk))) + b"0\r\n\r\n"
    head = f"{start}Content-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n".encode()
    answer = _send_while_reading(server.port, head, chunked)
    assert answer.startswith(b"HTTP/1.1 413") and b"IWIP_MAX_BODY_BYTES" in answer, answer[:200]
    assert server.manager.get("default").sim.events == []
