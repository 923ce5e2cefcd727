"""The REST contract of docs/api.md: meta endpoints, sessions' life cycle, the session limit."""

from __future__ import annotations

from collections.abc import Callable

from fastapi.testclient import TestClient

from server.auth.owned_presets import all_imports
from sim_core import CONTROLLERS, REGISTRY
from sim_core.config.presets import list_presets

from .helpers import PRESET, manager_of

INFO_KEYS = {
    "id",
    "preset",
    "controller",
    "state",
    "t",
    "step",
    "speed",
    "rtf",
    "lag",
    "reason",
    "config",
    "pending",
    "metrics",
    "clients",
}


def test_meta_endpoints_describe_presets_controllers_and_every_key(client: TestClient) -> None:
    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["sessions"] == 1 and health["version"]
    presets = client.get("/api/presets").json()
    imported = {i.name for i in all_imports()}  # other browsers' imports (other tests'): not listed to this one
    assert [p["name"] for p in presets] == [n for n in list_presets() if n not in imported]
    assert {"name", "title", "description", "controller", "variants"} <= set(presets[0])
    controllers = client.get("/api/controllers").json()
    assert [c["name"] for c in controllers] == list(CONTROLLERS)
    astw = next(c for c in controllers if c["name"] == "astw")
    assert "controller.astw.mu" in {p["key"] for p in astw["params"]}
    params = client.get("/api/params").json()
    assert [p["key"] for p in params] == list(REGISTRY.specs)


def test_openapi_documents_the_params_schema_and_every_route(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    paths = doc["paths"]
    for path in (
        "/api/health",
        "/api/presets",
        "/api/controllers",
        "/api/sessions",
        "/api/sessions/{session_id}",
        "/api/sessions/{session_id}/params",
        "/api/sessions/{session_id}/control",
        "/api/sessions/{session_id}/disturbance",
        "/api/sessions/{session_id}/export.csv",
        "/api/sessions/{session_id}/config",
    ):
        assert path in paths, path
    schema = paths["/api/sessions/{session_id}/params"]["patch"]["requestBody"]["content"]["application/json"]["schema"]
    mu = schema["properties"]["controller.astw.mu"]
    assert mu["type"] == "number" and mu["minimum"] == REGISTRY["controller.astw.mu"].minimum
    assert client.get("/docs").status_code == 200


def test_default_session_exists_and_sessions_are_created_read_listed_deleted(client: TestClient) -> None:
    info = client.get("/api/sessions/default").json()
    assert INFO_KEYS <= set(info)
    assert info["id"] == "default" and info["preset"] == PRESET and info["state"] == "paused" and info["step"] == 0

    r = client.post("/api/sessions", json={"id": "lab-1", "preset": "exp1-stw", "params": {"controller.stw.k1": 2.5}})
    assert r.status_code == 201, r.text
    made = r.json()
    assert made["id"] == "lab-1" and made["preset"] == "exp1-stw" and made["controller"] == "stw"
    assert made["config"]["controller.stw.k1"] == 2.5
    auto = client.post("/api/sessions", json={"controller": "lqr"}).json()
    assert auto["controller"] == "lqr" and auto["preset"] == PRESET and auto["id"] not in ("default", "lab-1")

    assert [s["id"] for s in client.get("/api/sessions").json()] == ["default", "lab-1", auto["id"]]
    assert client.post("/api/sessions", json={"id": "lab-1"}).status_code == 409

    assert client.delete("/api/sessions/lab-1").status_code == 204
    r = client.get("/api/sessions/lab-1")
    assert r.status_code == 404 and "lab-1" in r.json()["detail"]
    assert client.delete("/api/sessions/lab-1").status_code == 404
    r = client.delete("/api/sessions/default")
    assert r.status_code == 409 and "default" in r.json()["detail"]
    assert [s["id"] for s in client.get("/api/sessions").json()] == ["default", auto["id"]]


def test_session_limit_gives_a_clear_error_and_frees_up_on_delete(make_client: Callable[..., TestClient]) -> None:
    client = make_client(max_sessions=3)
    assert client.post("/api/sessions", json={"id": "a"}).status_code == 201
    assert client.post("/api/sessions", json={"id": "b"}).status_code == 201
    r = client.post("/api/sessions", json={"id": "c"})
    assert r.status_code == 409 and "limit" in r.json()["detail"] and "3" in r.json()["detail"]
    assert manager_of(client).ids() == ["default", "a", "b"]
    client.delete("/api/sessions/a")
    assert client.post("/api/sessions", json={"id": "c"}).status_code == 201


def test_control_actions_speed_preset_and_controller(client: TestClient) -> None:
    r = client.post("/api/sessions/default/control", json={"action": "step", "steps": 250})
    assert r.json()["step"] == 250 and r.json()["state"] == "paused"
    r = client.post("/api/sessions/default/control", json={"action": "pause", "speed": 2.5})
    assert r.json()["speed"] == 2.5
    r = client.post("/api/sessions/default/control", json={"action": "reset"})
    assert r.json()["step"] == 0 and r.json()["t"] == 0.0
    r = client.post("/api/sessions/default/control", json={"action": "step", "controller": "smc"})
    info = r.json()
    assert info["controller"] == "smc" and info["step"] == 1 and info["preset"] == PRESET
    r = client.post("/api/sessions/default/control", json={"action": "pause", "preset": "exp2-rise"})
    info = r.json()
    assert info["preset"] == "exp2-rise" and info["controller"] == "rise" and info["step"] == 0
    r = client.post("/api/sessions/default/control", json={"action": "start"})
    assert r.json()["state"] == "running"


def test_past_events_give_a_late_page_every_kind_of_marker(client: TestClient) -> None:
    """GET .../events: every kind the stream published (the replay document holds only set and
    push), oldest first, the newest ``limit``; a bad limit is a 422 naming it."""
    sid = client.post("/api/sessions", json={"preset": "sim-s1-case1", "controller": "stw"}).json()["id"]
    client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "controller": "astw"})
    client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 100})
    client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.02})
    client.post(f"/api/sessions/{sid}/disturbance", json={"force": 5.0})
    client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 100})
    events = client.get(f"/api/sessions/{sid}/events").json()
    kinds = [e["kind"] for e in events]
    assert events[0]["changes"].get("controller") == "astw" and events[0]["step"] == 0  # the switch
    assert {"control", "set", "push"} <= set(kinds)
    assert [e["step"] for e in events] == sorted(e["step"] for e in events)
    replay_kinds = {e["kind"] for e in client.get(f"/api/sessions/{sid}/config").json()["events"]}
    assert "control" not in replay_kinds  # what the page had before
    assert client.get(f"/api/sessions/{sid}/events", params={"limit": 2}).json() == events[-2:]
    for bad in ("0", "1001", "x"):
        r = client.get(f"/api/sessions/{sid}/events", params={"limit": bad})
        assert r.status_code == 422 and "limit" in r.text
