"""Idle reaping, and what the session manager offers the 3D scene (state, config, event listeners)."""

from __future__ import annotations

import time
from collections.abc import Callable

from fastapi.testclient import TestClient

from server.sessions.notices import Created, Deleted, EventNotice, Notice, Restarted

from .helpers import headless, manager_of, wait_for


def test_idle_sessions_are_reaped_but_not_those_with_clients_and_not_default(
    make_client: Callable[..., TestClient],
) -> None:
    # (1 s idle: the checks between a change and the next reaping have that much margin on a busy machine)
    client = make_client(idle_timeout=1.0, reap_interval=0.05, default_autostart=True)
    manager = manager_of(client)
    client.post("/api/sessions", json={"id": "idle", "start": True})
    client.post("/api/sessions", json={"id": "watched"})
    with client.websocket_connect("/api/sessions/watched/stream") as ws:
        assert ws.receive_json()["type"] == "hello"
        assert wait_for(lambda: manager.find("idle") is None, timeout=20)
        assert manager.find("watched") is not None  # a client keeps it
        default = manager.get("default")
        assert wait_for(lambda: default.state == "paused", timeout=20)  # default: paused, kept
        assert "without clients" in (default.reason or "")
    assert manager.ids() == ["default", "watched"]
    assert wait_for(lambda: manager.find("watched") is None, timeout=20)  # reaped once its client left
    assert manager.ids() == ["default"]


def test_requests_count_as_activity(make_client: Callable[..., TestClient]) -> None:
    client = make_client(idle_timeout=1.0, reap_interval=0.05)
    client.post("/api/sessions", json={"id": "busy"})
    start = time.monotonic()
    while time.monotonic() - start < 1.6:  # longer than the idle timeout, a request every 50 ms
        assert client.get("/api/sessions/busy").status_code == 200
        time.sleep(0.05)
    assert manager_of(client).find("busy") is not None


def test_scene_interface_state_config_and_event_listeners(client: TestClient) -> None:
    manager = manager_of(client)
    seen: list[tuple[str, Notice]] = []
    remove = manager.add_listener(lambda sid, msg: seen.append((sid, msg)))
    session = manager.get("default")
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 120})

    twin = headless()
    twin.step(120)
    assert session.state_now() == twin.state()
    assert session.config()["controller.name"] == "astw" and session.config()["push.t"] == "inf"
    row = session.latest_row()
    assert row is not None and row["t"] == 119 * 1e-3 and row["theta1"] == twin.log[-1, 1]

    client.post("/api/sessions/default/disturbance", json={"force": 4.0})
    pushes = [m for sid, m in seen if sid == "default" and isinstance(m, EventNotice) and m.event["kind"] == "push"]
    assert pushes == [
        EventNotice({"step": 120, "t": 0.12, "kind": "push", "changes": {"push.t": 0.12, "push.force": 4.0}})
    ]
    client.post("/api/sessions/default/control", json={"action": "reset"})
    assert ("default", Restarted()) in seen
    client.post("/api/sessions", json={"id": "x"})
    client.delete("/api/sessions/x")
    assert ("x", Created()) in seen and ("x", Deleted(reason="session deleted", code=4410)) in seen

    own: list[Notice] = []
    remove_own = session.add_listener(lambda sid, msg: own.append(msg))
    remove()
    count = len(seen)
    client.patch("/api/sessions/default/params", json={"controller.astw.mu": 0.002})
    assert len(seen) == count  # removed
    assert isinstance(own[-1], EventNotice) and own[-1].event["changes"] == {"controller.astw.mu": 0.002}
    remove_own()


def test_a_failing_listener_does_not_break_the_session(client: TestClient) -> None:
    def broken(sid: str, msg: Notice) -> None:
        raise RuntimeError("scene bug")

    manager_of(client).add_listener(broken)
    r = client.post("/api/sessions/default/disturbance", json={})
    assert r.status_code == 200 and manager_of(client).get("default").sim.events[-1].kind == "push"
