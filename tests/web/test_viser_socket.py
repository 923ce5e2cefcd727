"""viser behind the lab's checks (issue 12, item 6): no TCP port of its own, a private Unix
socket refusing any handshake without the proxy's secret, and through the lab's port the
token, Host and Origin checks apply to the 3D view as to the API."""

from __future__ import annotations

import os
import socket
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest
import websockets.exceptions
import websockets.sync.client
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketDenialResponse

from server.app import create_app
from server.settings import Settings
from server.view3d.viser_socket import HEADER

TOKEN = "a-token-for-the-3d-view"
SUBPROTOCOL = ["viser-v1.1.1"]
CAMERA = {"initialCameraPosition": "1,1,1", "initialCameraLookAt": "0,0,0"}


def tcp_listening_ports() -> set[int]:
    """TCP ports this process listens on (its socket inodes matched against /proc/net/tcp*)."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # state LISTEN
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def settings(**overrides: object) -> Settings:
    values: dict[str, object] = {
        "default_autostart": False,
        "allowed_hosts": ["testserver"],
        "default_preset": "sim-s1-case1",
    }
    values.update(overrides)
    return Settings(**values)  # type: ignore[arg-type]


@pytest.fixture
def lab() -> Iterator[TestClient]:
    """An app on loopback (no token) with its 3D view started."""
    with TestClient(create_app(settings())) as client:
        yield client


def start_view(client: TestClient) -> str:
    """Ask for the 3D page (which starts viser); the Unix socket's path."""
    assert client.get("/viser/default/", params=CAMERA).status_code == 200
    endpoint = client.app.state.scenes.endpoint  # type: ignore[attr-defined]
    assert endpoint is not None
    return str(endpoint.path)


def test_viser_opens_no_tcp_port_only_a_private_unix_socket(lab: TestClient) -> None:
    before = tcp_listening_ports()
    path = start_view(lab)
    assert tcp_listening_ports() == before  # viser added no listening TCP socket
    assert stat.S_ISSOCK(os.stat(path).st_mode)
    assert stat.S_IMODE(os.stat(os.path.dirname(path)).st_mode) == 0o700  # only this user reaches it
    scenes = lab.app.state.scenes  # type: ignore[attr-defined]
    scenes.stop()
    assert not os.path.exists(os.path.dirname(path))  # removed with the view


@pytest.mark.integration  # viser's socket, handshakes
def test_the_socket_refuses_handshakes_and_pages_without_the_proxy_secret(lab: TestClient) -> None:
    path = start_view(lab)
    for headers in ({}, {HEADER: "guess"}, {"Origin": "http://127.0.0.1", "Host": "127.0.0.1"}):
        with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
            websockets.sync.client.unix_connect(
                path, "ws://localhost/", additional_headers=headers, subprotocols=SUBPROTOCOL, open_timeout=5
            )
        assert refused.value.response.status_code == 403
    with socket.socket(socket.AF_UNIX) as raw:  # viser's own HTTP page server: refused too
        raw.settimeout(5)
        raw.connect(path)
        raw.sendall(b"GET / HTTP/1.1\r\nHost: localhost\r\n\r\n")
        assert raw.recv(64).startswith(b"HTTP/1.1 403")
    secret = lab.app.state.scenes.endpoint.secret  # type: ignore[attr-defined]
    with websockets.sync.client.unix_connect(
        path, "ws://localhost/", additional_headers={HEADER: secret}, subprotocols=SUBPROTOCOL, open_timeout=5
    ) as ws:
        assert isinstance(ws.recv(timeout=5), bytes)  # the proxy's way in works


def test_through_the_lab_the_3d_view_needs_the_token_and_a_same_origin() -> None:
    with TestClient(create_app(settings(host="0.0.0.0", token=TOKEN))) as client:
        client.cookies.clear()
        assert client.get("/viser/default/", params=CAMERA).status_code == 401
        with pytest.raises(WebSocketDenialResponse) as denied:
            with client.websocket_connect("/viser/default", subprotocols=SUBPROTOCOL):
                pass
        assert denied.value.status_code == 401
        with pytest.raises(WebSocketDenialResponse) as denied:
            with client.websocket_connect(
                f"/viser/default?token={TOKEN}", subprotocols=SUBPROTOCOL, headers={"Origin": "http://evil.example"}
            ):
                pass
        assert denied.value.status_code == 403
        assert client.get("/viser/default/", params={**CAMERA, "token": TOKEN}).status_code == 200
        with client.websocket_connect(f"/viser/default?token={TOKEN}", subprotocols=SUBPROTOCOL) as ws:
            assert isinstance(ws.receive_bytes(), bytes)  # viser's messages come through the relay


def test_through_the_lab_without_a_token_a_foreign_host_is_refused(lab: TestClient) -> None:
    start_view(lab)
    with pytest.raises(WebSocketDenialResponse) as denied:
        with lab.websocket_connect("/viser/default", subprotocols=SUBPROTOCOL, headers={"Host": "rebound.example"}):
            pass
    assert denied.value.status_code == 403
    with lab.websocket_connect("/viser/default", subprotocols=SUBPROTOCOL) as ws:
        assert isinstance(ws.receive_bytes(), bytes)
