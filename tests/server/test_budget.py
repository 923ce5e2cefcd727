"""Log budgets: a session's log and the server's sessions together stay within their bytes,
refusals carry the estimate and change nothing, a running session pauses at its budget."""

from __future__ import annotations

from collections.abc import Callable

from fastapi.testclient import TestClient

from server.realtime.schedule import tick_all
from server.sessions.manager import SessionManager
from sim_core.engine import layout as Lo

from .helpers import lab_settings, manager_of

ROW = 8 * len(Lo.COLUMNS)  # an independent count: one float64 per column


def test_a_session_at_dt_1e_5_is_refused_beyond_its_budget(make_client: Callable[..., TestClient]) -> None:
    budget = 10_000_000  # bytes: 46,296 rows
    client = make_client(session_log_budget=budget, runlib=False)  # every row in memory (no window)
    r = client.post("/api/sessions", json={"id": "fine", "params": {"sim.dt": 1e-5}})
    assert r.status_code == 201 and r.json()["dt"] == 1e-5
    r = client.post("/api/sessions/fine/control", json={"action": "step", "steps": 100_000})
    assert r.status_code == 409, r.text
    body = r.json()
    assert "budget" in body["detail"] and f"{ROW} B" in body["detail"]
    assert body["estimate"]["rows"] == 100_000 and body["estimate"]["bytes"] == 100_000 * ROW
    assert body["estimate"]["limit_rows"] == budget // ROW
    session = manager_of(client).get("fine")
    assert session.sim.k == 0 and session.sim.events == []  # refused before any work
    limit = budget // ROW
    assert client.post("/api/sessions/fine/control", json={"action": "step", "steps": limit}).json()["step"] == limit
    assert session.sim._log.nbytes <= budget  # the allocation itself stays within the budget
    r = client.post("/api/sessions/fine/control", json={"action": "step", "steps": 1})
    assert r.status_code == 409 and r.json()["estimate"]["used_rows"] == limit


def test_a_running_session_pauses_with_budget_reached() -> None:
    from .test_units import FakeClock

    clock = FakeClock()
    manager = SessionManager(lab_settings(tick_hz=50.0, session_log_budget=50 * ROW), clock=clock)
    s = manager.create("a", start=True, speed=10.0)
    for _ in range(10):
        tick_all(manager)
        clock.now += 0.02
    assert s.sim.k == 50 and s.state == "paused"
    assert s.reason is not None and s.reason.startswith("budget reached")
    s.control("reset")
    s.control("start")
    assert s.state == "running" and s.reason is None


def test_the_server_wide_budget_refuses_sessions_and_dt_changes(make_client: Callable[..., TestClient]) -> None:
    # without the run library each session at dt = 1e-3 reserves 3600 s / 1e-3 = 3.6e6 rows (max_run_time)
    per = 3_600_000 * ROW
    client = make_client(
        server_log_budget=3 * per + per // 2, session_log_budget=3 * per + per // 2, max_run_time=3600.0, runlib=False
    )
    assert client.post("/api/sessions", json={"id": "b"}).status_code == 201
    assert client.post("/api/sessions", json={"id": "c"}).status_code == 201
    r = client.post("/api/sessions", json={"id": "d"})  # default + b + c already reserve 3 of 3.5
    assert r.status_code == 409 and "IWIP_SERVER_LOG_BUDGET" in r.json()["detail"]
    assert r.json()["estimate"]["reserved"] == 3 * per and r.json()["estimate"]["bytes"] == per
    assert manager_of(client).ids() == ["default", "b", "c"]
    r = client.patch("/api/sessions/c/params", json={"sim.dt": 5e-4})  # would reserve twice as much
    assert r.status_code == 409 and r.json()["estimate"]["bytes"] == 2 * per
    assert manager_of(client).get("c").sim.pending == {}
    assert client.patch("/api/sessions/c/params", json={"sim.dt": 2e-3}).status_code == 200  # less is fine
    r = client.post("/api/sessions/b/control", json={"action": "reset", "preset": "exp1-stw"})  # dt 6 ms
    assert r.status_code == 200


def test_compare_and_heavy_steps_are_refused_up_front(make_client: Callable[..., TestClient]) -> None:
    client = make_client(session_log_budget=10_000_000, max_request_substeps=100_000)
    r = client.post(
        "/api/compare",
        json={"session": "default", "controllers": ["astw"], "duration": 100, "params": {"sim.dt": 1e-4}},
    )
    assert r.status_code == 409 and r.json()["estimate"]["rows"] == 1_000_000, r.text
    client.patch("/api/sessions/default/params", json={"sim.substeps": 1000})
    client.post("/api/sessions/default/control", json={"action": "reset"})
    r = client.post("/api/sessions/default/control", json={"action": "step", "steps": 101})
    assert r.status_code == 409 and r.json()["estimate"] == {"substeps": 101_000, "limit": 100_000}
    assert client.post("/api/sessions/default/control", json={"action": "step", "steps": 100}).json()["step"] == 100
