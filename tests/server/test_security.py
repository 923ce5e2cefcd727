"""Loopback by default; a token beyond it, on every HTTP request and WebSocket handshake; Origin checks."""

from __future__ import annotations

import socket
from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketDenialResponse

import server.main as main_mod
from server.app import create_app
from server.auth.security import is_loopback, resolve_token, token_matches
from server.settings import Settings

from .helpers import lab_settings, manager_of

TOKEN = "correct-horse-battery-staple"


def fresh(client: TestClient) -> TestClient:
    client.cookies.clear()
    return client


@pytest.fixture
def guarded(make_client: Callable[..., TestClient]) -> TestClient:
    """An app as bound beyond loopback: host 0.0.0.0 with a token (served here through TestClient)."""
    return make_client(host="0.0.0.0", token=TOKEN)


def test_http_requires_the_token_by_header_query_or_cookie(guarded: TestClient) -> None:
    for path in ("/api/health", "/api/sessions", "/docs", "/openapi.json", "/api/sessions/default/export.csv"):
        r = fresh(guarded).get(path)
        assert r.status_code == 401, path
        assert "token" in r.json()["detail"]
    assert fresh(guarded).get("/api/health", headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert fresh(guarded).get("/api/health", params={"token": TOKEN[:-1]}).status_code == 401
    assert fresh(guarded).get("/api/health", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200

    r = fresh(guarded).get("/api/health", params={"token": TOKEN})
    assert r.status_code == 200
    set_cookie = r.headers["set-cookie"]
    assert f"iwip_token={TOKEN}" in set_cookie and "HttpOnly" in set_cookie and "SameSite=Strict" in set_cookie
    assert guarded.get("/api/sessions").status_code == 200  # the cookie alone now
    assert fresh(guarded).get("/api/sessions", headers={"Cookie": "iwip_token=nope"}).status_code == 401


def test_changes_without_the_token_change_nothing(guarded: TestClient) -> None:
    session = manager_of(guarded).get("default")
    for method, path, body in (
        ("POST", "/api/sessions/default/control", {"action": "step", "steps": 10}),
        ("PATCH", "/api/sessions/default/params", {"controller.astw.mu": 0.5}),
        ("POST", "/api/sessions/default/disturbance", {}),
        ("POST", "/api/sessions", {"id": "intruder"}),
        ("DELETE", "/api/sessions/default", None),
    ):
        r = fresh(guarded).request(method, path, json=body)
        assert r.status_code == 401, path
    assert session.sim.k == 0 and session.sim.events == [] and manager_of(guarded).ids() == ["default"]
    r = fresh(guarded).post(
        "/api/sessions/default/control", json={"action": "step"}, headers={"Authorization": f"Bearer {TOKEN}"}
    )
    assert r.status_code == 200 and session.sim.k == 1


def test_websocket_handshake_requires_the_token_and_a_same_origin(guarded: TestClient) -> None:
    with pytest.raises(WebSocketDenialResponse) as denied:
        with fresh(guarded).websocket_connect("/api/sessions/default/stream"):
            pass
    assert denied.value.status_code == 401
    with pytest.raises(WebSocketDenialResponse) as denied:
        with fresh(guarded).websocket_connect("/api/sessions/default/stream?token=guess"):
            pass
    assert denied.value.status_code == 401
    with fresh(guarded).websocket_connect(f"/api/sessions/default/stream?token={TOKEN}") as ws:
        assert ws.receive_json()["type"] == "hello"
    with fresh(guarded).websocket_connect(
        "/api/sessions/default/stream", headers={"Cookie": f"iwip_token={TOKEN}"}
    ) as ws:
        assert ws.receive_json()["type"] == "hello"
    with fresh(guarded).websocket_connect(
        f"/api/sessions/default/stream?token={TOKEN}", headers={"Origin": "http://testserver"}
    ) as ws:
        assert ws.receive_json()["type"] == "hello"
    with pytest.raises(WebSocketDenialResponse) as denied:
        with fresh(guarded).websocket_connect(
            f"/api/sessions/default/stream?token={TOKEN}", headers={"Origin": "http://evil.example"}
        ):
            pass
    assert denied.value.status_code == 403


def test_loopback_without_token_checks_host_and_origin(client: TestClient) -> None:
    assert client.get("/api/health").status_code == 200
    assert client.get("http://127.0.0.1/api/health").status_code == 200
    assert client.get("http://localhost:8000/api/health").status_code == 200
    r = client.get("/api/health", headers={"Host": "rebound.evil.example"})
    assert r.status_code == 403 and "host" in r.json()["detail"]
    # A cross-site page may not change state, nor open the stream.
    r = client.post("/api/sessions/default/control", json={"action": "step"}, headers={"Origin": "http://evil.example"})
    assert r.status_code == 403 and manager_of(client).get("default").sim.k == 0
    ok = client.post("/api/sessions/default/control", json={"action": "step"}, headers={"Origin": "http://testserver"})
    assert ok.status_code == 200
    with pytest.raises(WebSocketDenialResponse) as denied:
        with client.websocket_connect("/api/sessions/default/stream", headers={"Origin": "http://evil.example"}):
            pass
    assert denied.value.status_code == 403
    with pytest.raises(WebSocketDenialResponse):
        with client.websocket_connect("/api/sessions/default/stream", headers={"Origin": "null"}):
            pass


def test_allowed_origins_setting_admits_a_named_origin(make_client: Callable[..., TestClient]) -> None:
    client = make_client(allowed_origins=["http://lab.example:9000"])
    with client.websocket_connect("/api/sessions/default/stream", headers={"Origin": "http://lab.example:9000"}) as ws:
        assert ws.receive_json()["type"] == "hello"


def test_binding_beyond_loopback_without_a_token_is_refused() -> None:
    with pytest.raises(ValueError, match="token"):
        create_app(Settings(host="0.0.0.0"))
    create_app(Settings(host="::1"))  # loopback: fine without


def test_token_resolution_generates_enough_randomness_beyond_loopback() -> None:
    assert resolve_token("127.0.0.1", None) == (None, False)
    assert resolve_token("localhost", None) == (None, False)
    assert resolve_token("0.0.0.0", "given") == ("given", False)
    a, generated = resolve_token("0.0.0.0", None)
    b, _ = resolve_token("192.168.1.5", None)
    assert generated and a and b and a != b
    assert len(a) >= 32  # 24 random bytes, urlsafe base64: 192 bits >= 128
    assert is_loopback("127.8.9.10") and is_loopback("[::1]") and not is_loopback("10.0.0.1")
    assert token_matches(TOKEN, TOKEN) and not token_matches("", TOKEN) and not token_matches(None, TOKEN)


def test_serve_beyond_loopback_prints_a_url_with_a_generated_token(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``serve(host="0.0.0.0")`` as the CLI calls it, without binding beyond loopback in the test."""
    captured: dict[str, Any] = {}
    sockets: list[socket.socket] = []

    def fake_bind(host: str, port: int) -> socket.socket:
        captured["bind"] = (host, port)
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        sockets.append(sock)
        return sock

    def fake_run(self: Any, sockets: Any = None) -> None:
        captured["app"] = self.config.app
        captured["deflate"] = self.config.ws_per_message_deflate

    monkeypatch.setattr(main_mod, "bind", fake_bind)
    monkeypatch.setattr(main_mod.uvicorn.Server, "run", fake_run)
    assert main_mod.serve(host="0.0.0.0", port=8123, token=None) == 0
    out = capsys.readouterr().out
    token = captured["app"].state.settings.token
    assert token and f"?token={token}" in out and captured["bind"] == ("0.0.0.0", 8123)
    assert captured["deflate"] is False
    client = TestClient(captured["app"], base_url="http://127.0.0.1")
    assert client.get("/api/health").status_code == 401
    assert client.get("/api/health", params={"token": token}).status_code == 200

    monkeypatch.setenv("IWIP_TOKEN", "from-env")
    main_mod.serve(host="0.0.0.0", port=8124, token=None)
    assert captured["app"].state.settings.token == "from-env"
    main_mod.serve(host="127.0.0.1", port=8125, token=None)
    assert captured["app"].state.settings.token == "from-env"  # a token given is enforced on loopback too
    monkeypatch.delenv("IWIP_TOKEN")
    main_mod.serve(host="127.0.0.1", port=8126, token=None)
    assert captured["app"].state.settings.token is None
    assert "http://127.0.0.1:" in capsys.readouterr().out
    for sock in sockets:
        sock.close()


def test_settings_read_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IWIP_MAX_SESSIONS", "3")
    monkeypatch.setenv("IWIP_IDLE_TIMEOUT", "12.5")
    s = lab_settings()
    assert s.max_sessions == 3 and s.idle_timeout == 12.5


def test_the_token_is_never_echoed_into_a_redirect(guarded: TestClient) -> None:
    r = fresh(guarded).get("/viser/default/", params={"token": TOKEN, "x": "1"}, follow_redirects=False)
    assert r.status_code == 307
    location = r.headers["location"]
    assert TOKEN not in location and "token" not in location and "x=1" in location
    assert f"iwip_token={TOKEN}" in r.headers["set-cookie"]  # the cookie carries it instead


def test_host_is_one_exact_host_in_every_mode(client: TestClient, guarded: TestClient) -> None:
    """A Host list, a Host with junk around it or a name not the lab's is refused, with or without a token."""
    for bad in ("127.0.0.1:8000, evil.example", "127.0.0.1 evil.example", "evil.example@127.0.0.1", "127.0.0.1:80/x"):
        r = client.get("/api/health", headers={"Host": bad})
        assert r.status_code == 403 and "Host" in r.json()["detail"], bad
        r = fresh(guarded).get("/api/health", params={"token": TOKEN}, headers={"Host": bad})
        assert r.status_code == 403 and "Host" in r.json()["detail"], bad
        for lab, query in ((client, ""), (fresh(guarded), f"?token={TOKEN}")):  # the stream's handshake too
            with pytest.raises(WebSocketDenialResponse) as denied:
                with lab.websocket_connect(f"/api/sessions/default/stream{query}", headers={"Host": bad}):
                    pass
            assert denied.value.status_code == 403, bad
    assert client.get("/api/health", headers={"Host": "127.0.0.1:8000"}).status_code == 200
    assert client.get("/api/health", headers={"Host": "[::1]:8000"}).status_code == 200
    # with a token: a name the lab does not know (DNS rebinding) is refused, addresses and known names pass
    r = fresh(guarded).get("/api/health", params={"token": TOKEN}, headers={"Host": "rebound.evil.example"})
    assert r.status_code == 403 and "IWIP_ALLOWED_HOSTS" in r.json()["detail"]
    for good in ("192.168.1.5:8000", "[fe80::1]:8000", f"{socket.gethostname()}:8000", "testserver"):
        assert fresh(guarded).get("/api/health", params={"token": TOKEN}, headers={"Host": good}).status_code == 200


def test_an_origin_of_another_scheme_is_refused(client: TestClient) -> None:
    session = manager_of(client).get("default")
    r = client.post("/api/sessions/default/control", json={"action": "step"}, headers={"Origin": "https://testserver"})
    assert r.status_code == 403 and session.sim.k == 0
    with pytest.raises(WebSocketDenialResponse) as denied:
        with client.websocket_connect("/api/sessions/default/stream", headers={"Origin": "https://testserver"}):
            pass
    assert denied.value.status_code == 403
    https = TestClient(client.app, base_url="https://testserver")  # the same lab served over TLS
    r = https.post("/api/sessions/default/control", json={"action": "step"}, headers={"Origin": "https://testserver"})
    assert r.status_code == 200 and session.sim.k == 1
    r = https.post("/api/sessions/default/control", json={"action": "step"}, headers={"Origin": "http://testserver"})
    assert r.status_code == 403


def test_the_page_and_the_3d_view_may_be_framed_by_the_lab_only(client: TestClient) -> None:
    assert client.get("/").headers["content-security-policy"] == "frame-ancestors 'self'"
    r = client.get("/viser/default/", params={"initialCameraPosition": "1,1,1", "initialCameraLookAt": "0,0,0"})
    assert r.status_code == 200 and r.headers["content-security-policy"] == "frame-ancestors 'self'"
    assert "frame-ancestors 'self'" in client.get("/docs").headers["content-security-policy"]


def test_options_and_405_list_every_method_of_the_path(client: TestClient) -> None:
    expected = {
        "/api/sessions": "GET, OPTIONS, POST",  # two routes: the list and the creation
        "/api/sessions/default": "DELETE, GET, OPTIONS",
        "/api/sessions/default/params": "OPTIONS, PATCH",
        "/api/health": "GET, OPTIONS",
        "/css/lab.css": "GET, HEAD, OPTIONS",
    }
    for path, allow in expected.items():
        r = client.options(path)
        assert (r.status_code, r.headers.get("allow")) == (204, allow), path
    r = client.put("/api/sessions")
    assert r.status_code == 405 and r.headers.get_list("allow") == ["GET, OPTIONS, POST"]
    assert client.options("/api/no-such-route").status_code == 404
