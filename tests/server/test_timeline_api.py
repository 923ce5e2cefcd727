"""The timeline API (issue 10 item 1): view time for the 3D scene, resume from a past moment."""

from __future__ import annotations

import gc
import json
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from iwip_lab.cli import main as cli
from server.api.web_mount import make_reader
from sim_core.engine import layout as Lo

from .helpers import headless, manager_of, same

PRESET = "exp1-astw"  # the testbed's sensors: quantisation and the inclinometer's noise generator


def _session(client: TestClient) -> str:
    r = client.post("/api/sessions", json={"preset": PRESET})
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def _step(client: TestClient, sid: str, n: int) -> dict[str, Any]:
    r = client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": n})
    assert r.status_code == 200, r.text
    return dict(r.json())


def _loc(r: Any) -> list[Any]:
    assert r.status_code == 422, r.text
    return list(r.json()["detail"][0]["loc"])


def test_resume_from_the_past_continues_with_today_s_gain_and_its_replay_is_byte_identical(
    client: TestClient, tmp_path: Path
) -> None:
    """Step 700 of exp1-astw (mu changed at 300, a push at 500), fork at t = 2.4 s (step 400)
    with mu changed again now: the first 400 rows are the original's, mu's value of now acts
    from step 400 (a headless twin agrees), the push is gone, and ``iwip-lab simulate
    --replay`` of the fork's configuration export gives its CSV export byte for byte."""
    sid = _session(client)
    _step(client, sid, 300)
    assert client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.05}).status_code == 200
    _step(client, sid, 200)
    assert client.post(f"/api/sessions/{sid}/disturbance", json={"force": 6.0}).status_code == 200
    _step(client, sid, 200)
    before = manager_of(client).get(sid).sim.log.copy()
    assert client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.2}).status_code == 200

    r = client.post(f"/api/sessions/{sid}/fork", json={"t": 2.4, "start": False})
    assert r.status_code == 200, r.text
    out = r.json()
    assert (out["forked"], out["step"], out["session"]["step"], out["session"]["state"]) == (True, 400, 400, "paused")
    _step(client, sid, 500)
    doc = client.get(f"/api/sessions/{sid}/config").json()
    assert doc["steps"] == 900
    assert [(e["step"], e["kind"], e["changes"]) for e in doc["events"]] == [
        (300, "set", {"controller.astw.mu": 0.05}),
        (400, "set", {"controller.astw.mu": 0.2}),
    ]
    log = manager_of(client).get(sid).sim.log
    assert same(log[:400], before[:400])
    assert not np.any(log[400:, Lo.L_PUSH])
    twin = headless(PRESET)
    twin.step(300)
    twin.set({"controller.astw.mu": 0.05})
    twin.step(100)
    twin.set({"controller.astw.mu": 0.2})
    twin.step(500)
    assert same(twin.log, log)

    exported = client.get(f"/api/sessions/{sid}/export.csv").content
    run_json = tmp_path / "fork.json"
    run_json.write_text(json.dumps(doc))
    replayed = tmp_path / "replayed.csv"
    assert cli.main(["simulate", "--replay", str(run_json), "--out", str(replayed)]) == 0
    assert replayed.read_bytes() == exported


def test_fork_and_view_refuse_times_outside_the_run_naming_the_field_and_change_nothing(client: TestClient) -> None:
    sid = _session(client)
    _step(client, sid, 100)  # t = 0.6 s
    session = manager_of(client).get(sid)
    events = list(session.sim.events)
    for body, field in (
        ({"t": -0.1}, "t"),
        ({"t": 0.7}, "t"),
        ({"step": 101}, "step"),
        ({"step": -1}, "step"),
    ):
        assert _loc(client.post(f"/api/sessions/{sid}/fork", json=body)) == ["body", field], body
        assert _loc(client.put(f"/api/sessions/{sid}/view", json={"t": body.get("t", 9.0)})) == ["body", "t"]
    bad: dict[str, Any]  # bodies of any JSON the routes refuse
    for bad in ({}, {"t": 0.1, "step": 3}, {"t": "0.1"}, {"t": 0.1, "speed": 2}, {"step": 2.5}):
        assert client.post(f"/api/sessions/{sid}/fork", json=bad).status_code == 422, bad
    for bad in ({}, {"t": "1"}, {"t": True}, {"t": 0.1, "x": 1}):
        assert client.put(f"/api/sessions/{sid}/view", json=bad).status_code == 422, bad
    assert client.post("/api/sessions/nobody/fork", json={"t": 0.1}).status_code == 404
    assert client.put("/api/sessions/nobody/view", json={"t": 0.1}).status_code == 404
    assert session.sim.k == 100 and session.sim.events == events


def test_view_time_puts_the_3d_scene_at_the_logged_moment_and_lapses_on_start(client: TestClient) -> None:
    """Paused at step 700 after a push at step 500, the view at t = 3.018 s (step 503, mid-push)
    gives the scene the logged theta1, theta2 and push force of that row; start: live again."""
    sid = _session(client)
    _step(client, sid, 500)
    client.post(f"/api/sessions/{sid}/disturbance", json={"force": 6.0})
    _step(client, sid, 200)
    twin = headless(PRESET)
    twin.step(500)
    twin.push(force=6.0)
    twin.step(200)
    r = client.put(f"/api/sessions/{sid}/view", json={"t": 3.018})
    assert r.status_code == 200, r.text
    view = r.json()["view"]
    row = twin.log[503]
    assert view["step"] == 503 and view["t"] == pytest.approx(3.018)
    assert (view["theta1"], view["theta2"], view["push_force"]) == (row[Lo.L_TH1], row[Lo.L_TH2], row[Lo.L_PUSH])
    assert row[Lo.L_PUSH] != 0.0
    inp = make_reader(manager_of(client))(sid)
    assert inp is not None and inp.still
    assert (inp.t, inp.theta1, inp.push_force) == (view["t"], row[Lo.L_TH1], row[Lo.L_PUSH])

    client.post(f"/api/sessions/{sid}/control", json={"action": "start"})
    assert client.put(f"/api/sessions/{sid}/view", json={"t": 1.0}).status_code == 409  # running: pause first
    assert client.get(f"/api/sessions/{sid}/view").json()["live"] is True
    inp = make_reader(manager_of(client))(sid)
    assert inp is not None and not inp.still and inp.t >= 700 * twin.dt


def test_a_fork_tells_stream_clients_where_the_rows_restart(client: TestClient) -> None:
    """A stream client gets ``fork`` with the step, then rows from that step on."""
    sid = _session(client)
    _step(client, sid, 300)
    with client.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        assert ws.receive_json()["type"] == "hello"
        assert client.post(f"/api/sessions/{sid}/fork", json={"step": 120, "start": False}).status_code == 200
        while (msg := ws.receive_json())["type"] != "fork":
            pass
        assert (msg["step"], msg["status"]["step"]) == (120, 120)
        _step(client, sid, 30)
        while (msg := ws.receive_json())["type"] != "batch" or not msg["rows"]:
            pass
        assert msg["first_step"] == 120
        assert msg["rows"][0][0] == pytest.approx(120 * 0.006)


def test_resume_at_the_present_runs_on_without_forking(client: TestClient) -> None:
    sid = _session(client)
    _step(client, sid, 50)
    r = client.post(f"/api/sessions/{sid}/fork", json={"step": 50, "start": False})
    assert r.status_code == 200 and r.json()["forked"] is False
    assert manager_of(client).get(sid).sim.k == 50


def test_a_fork_beyond_the_in_memory_window_keeps_memory_bounded_and_its_past_in_the_library(
    make_client: Callable[..., TestClient], tmp_path: Path
) -> None:
    """0.5 s of log in memory (84 rows at 6 ms): after 3000 steps, the view at step 200 and a
    fork at step 2000 read the rows from the run library; the fork holds a window, not 2000
    rows; the discarded run is stored as ``forked`` with its 3000 steps; the fork's export (its
    first rows from the library, copied from its parent) matches ``--replay`` of its document."""
    client = make_client(runlib_path=str(tmp_path / "runs.sqlite"), log_window=0.5, runlib_checkpoint=1e-6)
    sid = _session(client)
    _step(client, sid, 300)
    client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.05})
    _step(client, sid, 2700)
    session = manager_of(client).get(sid)
    assert session.sim.log_start > 1000
    twin = headless(PRESET)
    twin.step(300)
    twin.set({"controller.astw.mu": 0.05})
    twin.step(2700)

    view = client.put(f"/api/sessions/{sid}/view", json={"t": 1.2}).json()["view"]  # step 200: only in the library
    assert (view["step"], view["theta1"], view["tau"]) == (200, twin.log[200, Lo.L_TH1], twin.log[200, Lo.L_TAU])
    client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.2})
    r = client.post(f"/api/sessions/{sid}/fork", json={"step": 2000, "start": False})
    assert r.status_code == 200, r.text
    parent = r.json()["archived"]
    assert session.sim.k == 2000 and 0 < session.sim.log_start and session.sim.log.shape[0] < 2000
    _step(client, sid, 200)
    assert client.app.state.runs.flush()  # type: ignore[attr-defined]  # the library's writer took it all
    stored = client.get(f"/api/runs/{parent}").json()
    assert (stored["reason"], stored["steps"]) == ("forked", 3000)
    assert client.get(f"/api/runs/{parent}/export.csv").content.count(b"\n") == 3001

    doc = client.get(f"/api/sessions/{sid}/config").json()
    exported = client.get(f"/api/sessions/{sid}/export.csv").content
    assert exported.count(b"\n") == 2201
    run_json = tmp_path / "fork.json"
    run_json.write_text(json.dumps(doc))
    replayed = tmp_path / "replayed.csv"
    assert cli.main(["simulate", "--replay", str(run_json), "--out", str(replayed)]) == 0
    assert replayed.read_bytes() == exported
    twin = headless(PRESET)
    twin.step(300)
    twin.set({"controller.astw.mu": 0.05})
    twin.step(1700)
    twin.set({"controller.astw.mu": 0.2})
    twin.step(200)
    rows = client.get(f"/api/sessions/{sid}/rows?columns=theta1").json()["rows"]
    assert np.array_equal(np.array(rows)[:, 0], twin.log[:, Lo.L_TH1])


def test_a_diverged_run_resumes_from_before_its_divergence_with_the_controller_set_back(client: TestClient) -> None:
    """Controller switched off at step 200: the run falls and diverges. Switched back to the
    ASTW now, a fork at step 230 balances again; a fork at the diverging step is refused."""
    sid = _session(client)
    _step(client, sid, 200)
    client.patch(f"/api/sessions/{sid}/params", json={"controller.name": "none", "sim.theta1_limit": 1.0})
    client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 5000})
    info = client.get(f"/api/sessions/{sid}").json()
    assert info["state"] == "diverged"
    end = info["step"]
    r = client.post(f"/api/sessions/{sid}/fork", json={"step": end, "start": False})
    assert r.status_code == 409 and "earlier" in r.json()["detail"]
    client.patch(f"/api/sessions/{sid}/params", json={"controller.name": "astw", "sim.theta1_limit": 3.0})
    r = client.post(f"/api/sessions/{sid}/fork", json={"step": 230, "start": False})
    assert r.status_code == 200, r.text
    _step(client, sid, 1000)
    session = manager_of(client).get(sid)
    assert session.state == "paused" and abs(session.sim.log[-1, Lo.L_TH1]) < 0.05


def test_a_stale_view_keeps_no_old_run_alive(client: TestClient) -> None:
    """The view of a run replaced by another preset lapses and holds no reference to its log."""
    sid = _session(client)
    _step(client, sid, 300)
    assert client.put(f"/api/sessions/{sid}/view", json={"t": 1.0}).status_code == 200
    old = weakref.ref(manager_of(client).get(sid).sim)
    client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "preset": "sim-s1-case1"})
    gc.collect()
    assert old() is None
    assert client.get(f"/api/sessions/{sid}/view").json()["live"] is True
