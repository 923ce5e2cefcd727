"""The WebSocket stream: hello, batches holding every control step, events, reset, history, closing."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketTestSession
from starlette.websockets import WebSocketDisconnect

from sim_core.engine import layout as Lo

from .helpers import headless, manager_of, rows_of, same


def collect(ws: WebSocketTestSession, until_step: int, limit: int = 500) -> list[dict[str, Any]]:
    """Batches until one ends at ``until_step``."""
    out = []
    for _ in range(limit):
        msg = ws.receive_json()
        if msg["type"] == "batch":
            out.append(msg)
            if msg["first_step"] + len(msg["rows"]) >= until_step:
                return out
    raise AssertionError(f"no batch reached step {until_step}")


def contiguous(batches: list[dict[str, Any]], start: int) -> bool:
    k = start
    for b in batches:
        if b["first_step"] != k or b["missed"] != 0:
            return False
        k += len(b["rows"])
    return True


def test_stream_sends_hello_then_every_row_exactly_with_events_and_status(client: TestClient) -> None:
    with client.websocket_connect("/api/sessions/default/stream") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["session"] == "default"
        assert hello["columns"] == list(Lo.COLUMNS) and hello["first_step"] == 0 and hello["dt"] == 1e-3
        assert hello["config"]["controller.name"] == "astw" and hello["status"]["state"] == "paused"
        client.post("/api/sessions/default/control", json={"action": "step", "steps": 400})
        client.post("/api/sessions/default/disturbance", json={"force": 3.0})
        client.post("/api/sessions/default/control", json={"action": "step", "steps": 600})
        batches = collect(ws, 1000)
    assert contiguous(batches, 0)
    twin = headless()
    twin.step(400)
    twin.push(force=3.0)
    twin.step(600)
    assert same(rows_of(batches), twin.log)  # exact floats; NaN sent as null
    events = [e for b in batches for e in b["events"]]
    pushes = [e for e in events if e["kind"] == "push"]
    assert pushes == [{"step": 400, "t": 0.4, "kind": "push", "changes": {"push.t": 0.4, "push.force": 3.0}}]
    assert [e["changes"].get("action") for e in events if e["kind"] == "control"] == ["step", "step"]
    status = batches[-1]["status"]
    assert {"t", "step", "state", "speed", "rtf", "lag", "saturated", "reason", "metrics"} <= set(status)
    assert status["step"] == 1000 and status["metrics"]["samples"] == 1000
    assert [b["seq"] for b in batches] == sorted(b["seq"] for b in batches)


def test_reset_message_restarts_the_rows_and_history_replays_the_past(client: TestClient) -> None:
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 300})
    client.patch("/api/sessions/default/params", json={"controller.astw.mu": 0.001})
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 20})
    with client.websocket_connect("/api/sessions/default/stream?history=1") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello"
        past = collect(ws, 320)
        assert contiguous(past, 0)
        assert same(rows_of(past), manager_of(client).get("default").sim.log)
        assert any(e["kind"] == "set" and e["step"] == 300 for b in past for e in b["events"])
        client.post("/api/sessions/default/control", json={"action": "reset"})
        while (msg := ws.receive_json())["type"] != "reset":
            assert msg["type"] == "batch"
        assert msg["status"]["step"] == 0 and msg["config"]["controller.astw.mu"] == 0.001
        client.post("/api/sessions/default/control", json={"action": "step", "steps": 50})
        after = collect(ws, 50)
    assert after[0]["first_step"] == 0 and contiguous([b for b in after if b["rows"]], 0)


def test_unknown_session_stream_is_closed_with_an_error(client: TestClient) -> None:
    with client.websocket_connect("/api/sessions/nobody/stream") as ws:
        msg = ws.receive_json()
        assert msg["type"] == "error" and "nobody" in msg["detail"]
        with pytest.raises(WebSocketDisconnect) as exc:
            ws.receive_json()
        assert exc.value.code == 4404


def test_deleting_a_session_closes_its_streams(client: TestClient) -> None:
    client.post("/api/sessions", json={"id": "gone"})
    with client.websocket_connect("/api/sessions/gone/stream") as ws:
        assert ws.receive_json()["type"] == "hello"
        assert client.get("/api/sessions/gone").json()["clients"] == 1
        client.delete("/api/sessions/gone")
        while (msg := ws.receive_json())["type"] != "closed":
            pass
        assert "deleted" in msg["reason"]
        with pytest.raises(WebSocketDisconnect) as exc:
            ws.receive_json()
        assert exc.value.code == 4410


def test_status_reports_saturation_and_metrics_like_the_core(client: TestClient) -> None:
    client.patch("/api/sessions/default/params", json={"actuator.tau_max": 0.2})
    info = client.post("/api/sessions/default/control", json={"action": "step", "steps": 50}).json()
    log = manager_of(client).get("default").sim.log
    assert info["saturated"] is bool(log[-1, Lo.L_SAT]) is True
    assert info["metrics"]["saturated_time"] == pytest.approx(float(np.sum(log[:, Lo.L_SAT])) * 1e-3)
