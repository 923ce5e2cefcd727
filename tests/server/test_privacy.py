"""Private sessions (issue 12, item 5): 128-bit ids, one browser's sessions hidden from the
others (404, as for an id nobody uses), share links, compare results scoped to their session."""

from __future__ import annotations

import base64
import re
from collections.abc import Callable

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server.auth.privacy import OWNER_COOKIE

from .helpers import manager_of

COMPARE = {"preset": "sim-s1-case1", "controllers": ["astw", "stw"], "duration": 0.5}


def other_browser(client: TestClient) -> TestClient:
    """A second browser on the same running app: its own, empty cookie jar."""
    return TestClient(client.app, base_url=str(client.base_url))


def unknown_detail(client: TestClient, session_id: str) -> str:
    """What the API says about an id nobody uses (the answer a private session must give others)."""
    manager_of(client).find(session_id) is None or pytest.fail("the id is in use")
    r = client.get(f"/api/sessions/{session_id}")
    assert r.status_code == 404
    return str(r.json()["detail"])


def test_generated_session_ids_carry_128_random_bits(client: TestClient) -> None:
    ids = []
    for _ in range(12):  # one at a time: a browser may hold IWIP_MAX_SESSIONS_PER_OWNER (4) at once
        ids.append(client.post("/api/sessions", json={}).json()["id"])
        client.delete(f"/api/sessions/{ids[-1]}")
    assert len(set(ids)) == len(ids)
    for sid in ids:
        assert re.fullmatch(r"[A-Za-z0-9_-]{22}", sid), sid
        assert len(base64.urlsafe_b64decode(sid + "==")) == 16  # 128 bits


def test_first_contact_sets_an_httponly_strict_identity_cookie(client: TestClient) -> None:
    client.cookies.clear()
    r = client.get("/api/health")
    cookie = r.headers["set-cookie"]
    assert cookie.startswith(f"{OWNER_COOKIE}=") and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    value = client.cookies[OWNER_COOKIE]
    assert len(base64.urlsafe_b64decode(value + "==")) == 16
    assert "set-cookie" not in client.get("/api/health").headers  # kept, not renewed
    client.cookies.clear()
    renewed = client.get("/api/health", headers={"Cookie": f"{OWNER_COOKIE}=short"})  # malformed: replaced
    assert renewed.headers["set-cookie"].startswith(f"{OWNER_COOKIE}=")
    assert client.cookies[OWNER_COOKIE] not in ("short", value)
    # other apps' cookies on this host (ports do not separate cookies), malformed or not
    client.cookies.clear()
    noisy = f'junk="a b\\"c; {{x}}=1; {OWNER_COOKIE}={value}; z=2'
    assert "set-cookie" not in client.get("/api/health", headers={"Cookie": noisy}).headers
    # a link followed from another site comes without the (Strict) cookie: none is set, so
    # the identity the browser has is not replaced; the page's own requests carry it
    client.cookies.clear()
    assert "set-cookie" not in client.get("/", headers={"Sec-Fetch-Site": "cross-site"}).headers
    assert client.get("/", headers={"Sec-Fetch-Site": "none"}).headers["set-cookie"].startswith(OWNER_COOKIE)


def test_a_refused_request_gets_no_identity(make_client: Callable[..., TestClient]) -> None:
    guarded = make_client(host="0.0.0.0", token="sesame-open-up")
    guarded.cookies.clear()
    r = guarded.get("/api/sessions")
    assert r.status_code == 401 and OWNER_COOKIE not in r.headers.get("set-cookie", "")


def test_each_browser_lists_default_and_its_own_sessions(client: TestClient) -> None:
    other = other_browser(client)
    mine = client.post("/api/sessions", json={}).json()["id"]
    theirs = other.post("/api/sessions", json={"id": "theirs"}).json()["id"]
    assert [s["id"] for s in client.get("/api/sessions").json()] == ["default", mine]
    assert [s["id"] for s in other.get("/api/sessions").json()] == ["default", theirs]
    assert sorted(manager_of(client).ids()) == sorted(["default", mine, theirs])


def test_another_browser_cannot_read_drive_export_stream_view_or_delete(client: TestClient) -> None:
    sid = client.post("/api/sessions", json={"preset": "sim-s1-case1"}).json()["id"]
    session = manager_of(client).get(sid)
    other = other_browser(client)
    nobody = unknown_detail(client, "never-used-id").replace("never-used-id", sid)
    base = f"/api/sessions/{sid}"
    for method, path, body in (
        ("GET", base, None),
        ("PATCH", f"{base}/params", {"controller.astw.mu": 0.5}),
        ("POST", f"{base}/control", {"action": "step", "steps": 10}),
        ("POST", f"{base}/disturbance", {}),
        ("GET", f"{base}/export.csv", None),
        ("GET", f"{base}/config", None),
        ("GET", f"{base}/wizard", None),
        ("PUT", f"{base}/wizard", {}),
        ("GET", f"{base}/tune", None),
        ("POST", f"{base}/ghosts", {"result": "x"}),
        ("POST", f"{base}/share", None),
        ("DELETE", base, None),
    ):
        r = other.request(method, path, json=body)
        assert r.status_code == 404, (method, path, r.text)
        assert r.json()["detail"] == nobody, (method, path)  # the same words as for an unused id
    r = other.post("/api/compare", json={**COMPARE, "session": sid, "preset": None})
    assert r.status_code == 404
    assert session.sim.k == 0 and session.sim.events == [] and manager_of(client).find(sid) is session
    with other.websocket_connect(f"{base}/stream") as ws:
        assert ws.receive_json() == {"type": "error", "detail": f"unknown session {sid!r}"}
    assert other.get(f"/viser/{sid}/", params={"initialCameraPosition": "1,1,1"}).status_code == 404
    with pytest.raises(WebSocketDisconnect) as refused:  # closed before the handshake is accepted
        with other.websocket_connect(f"/viser/{sid}", subprotocols=["viser-v1.1.1"]):
            pass
    assert refused.value.code == 4404
    # the creator can do all of it
    assert client.get(base).status_code == 200
    assert client.post(f"{base}/control", json={"action": "step", "steps": 10}).json()["step"] == 10
    assert client.get(f"{base}/export.csv").text.count("\n") == 11  # header + 10 rows
    with client.websocket_connect(f"{base}/stream") as ws:
        assert ws.receive_json()["type"] == "hello"
    assert client.delete(base).status_code == 204


def test_the_default_session_is_shared_with_everybody(client: TestClient) -> None:
    other = other_browser(client)
    assert other.post("/api/sessions/default/control", json={"action": "step"}).status_code == 200
    assert client.get("/api/sessions/default").json()["step"] == 1
    assert client.post("/api/sessions/default/share").status_code == 409  # nothing to share


def test_a_share_link_admits_another_browser_until_revoked(client: TestClient) -> None:
    sid = client.post("/api/sessions", json={}).json()["id"]
    shared = client.post(f"/api/sessions/{sid}/share").json()
    key = shared["key"]
    assert len(base64.urlsafe_b64decode(key + "==")) == 16
    assert shared["link"] == f"/?session={sid}#share={key}"  # the key in the fragment: never sent in a request line
    assert client.post(f"/api/sessions/{sid}/share").json()["key"] == key  # stable until revoked
    other = other_browser(client)
    assert (
        other.post(f"/api/sessions/{sid}/join", json={"key": key[:-1] + ("B" if key[-1] == "A" else "A")}).status_code
        == 404
    )
    assert other.get(f"/api/sessions/{sid}").status_code == 404
    joined = other.post(f"/api/sessions/{sid}/join", json={"key": key})
    assert joined.status_code == 200 and joined.json()["id"] == sid
    assert sid in [s["id"] for s in other.get("/api/sessions").json()]
    assert other.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 3}).status_code == 200
    with other.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        assert ws.receive_json()["type"] == "hello"
    assert other.delete(f"/api/sessions/{sid}/share").status_code == 409  # only the creator revokes
    third = other_browser(client)
    assert client.delete(f"/api/sessions/{sid}/share").status_code == 204
    assert other.get(f"/api/sessions/{sid}").status_code == 404  # membership went with the key
    assert third.post(f"/api/sessions/{sid}/join", json={"key": key}).status_code == 404
    assert client.get(f"/api/sessions/{sid}").json()["step"] == 3  # the creator keeps it
    assert client.post(f"/api/sessions/{sid}/join", json={"key": key}).status_code == 200  # even with an old link
    assert client.post(f"/api/sessions/{sid}/share").json()["key"] != key  # a fresh key


def test_compare_results_have_random_ids_and_stay_with_their_session(client: TestClient) -> None:
    sid = client.post("/api/sessions", json={"preset": "sim-s1-case1"}).json()["id"]
    body = {"controllers": ["astw", "stw"], "duration": 0.5, "session": sid}
    first = client.post("/api/compare", json=body).json()["id"]
    second = client.post("/api/compare", json=body).json()["id"]
    for rid in (first, second):
        assert len(base64.urlsafe_b64decode(rid + "==")) == 16
    assert first != second
    other = other_browser(client)
    theirs = other.post("/api/sessions", json={}).json()["id"]
    # another browser, knowing the id, can put it on neither its own session nor the shared one
    for target in (theirs, "default"):
        r = other.post(f"/api/sessions/{target}/ghosts", json={"result": first})
        assert r.status_code == 404 and "unknown compare result" in r.json()["detail"]
    # nor can the result of one session be shown on another session of the same browser
    assert client.post("/api/sessions/default/ghosts", json={"result": first}).status_code == 404
    ok = client.post(f"/api/sessions/{sid}/ghosts", json={"result": first})
    assert ok.status_code == 200 and ok.json()["result"] == first
    # a compare without a session belongs to the browser that asked for it
    loose = client.post("/api/compare", json=COMPARE).json()["id"]
    assert other.post(f"/api/sessions/{theirs}/ghosts", json={"result": loose}).status_code == 404
    assert client.post("/api/sessions/default/ghosts", json={"result": loose}).status_code == 200
    client.delete("/api/sessions/default/ghosts")


def test_a_reused_id_does_not_inherit_a_deleted_session_s_ghosts(client: TestClient) -> None:
    assert client.post("/api/sessions", json={"id": "bench-1"}).status_code == 201
    rid = client.post("/api/compare", json={**COMPARE, "session": "bench-1", "preset": None}).json()["id"]
    assert client.post("/api/sessions/bench-1/ghosts", json={"result": rid}).status_code == 200
    assert client.delete("/api/sessions/bench-1").status_code == 204
    other = other_browser(client)
    assert other.post("/api/sessions", json={"id": "bench-1"}).status_code == 201
    assert other.get("/api/sessions/bench-1/ghosts").json()["result"] is None
    assert client.get("/api/sessions/bench-1").status_code == 404  # and the first creator has no say
