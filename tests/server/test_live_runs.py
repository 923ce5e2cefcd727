"""A live run gives the numbers of a headless run with the same inputs at the same steps.

The twins are built directly on ``sim_core.Simulation`` (not from the server's replay
document), so these tests compare the server against the core, not against itself.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from iwip_lab.cli import main as cli
from sim_core.engine import layout as Lo
from sim_core.io.logcsv import header, iter_csv

from .helpers import headless, manager_of, same, wait_for

GAIN = {"controller.astw.alpha1": 0.1}


def step(client: TestClient, n: int, session: str = "default") -> dict:
    r = client.post(f"/api/sessions/{session}/control", json={"action": "step", "steps": n})
    assert r.status_code == 200, r.text
    return r.json()


def test_live_gain_change_alters_the_trajectory_from_the_next_step_like_headless(client: TestClient) -> None:
    step(client, 300)
    r = client.patch("/api/sessions/default/params", json=GAIN)
    assert r.status_code == 200 and r.json() == {"applied": GAIN, "pending": {}, "step": 300, "t": 0.3}
    step(client, 700)
    live = manager_of(client).get("default").sim.log.copy()

    twin = headless()
    twin.step(300)
    twin.set(GAIN)
    twin.step(700)
    assert same(live, twin.log)

    unchanged = headless()
    unchanged.step(1000)
    differs = ~np.all((live == unchanged.log) | (np.isnan(live) & np.isnan(unchanged.log)), axis=1)
    assert not differs[:300].any()  # nothing before the change
    assert differs[300]  # the very next step's torque already differs
    assert live[300, Lo.L_TAU] != unchanged.log[300, Lo.L_TAU]
    assert live[301, Lo.L_TH1D] != unchanged.log[301, Lo.L_TH1D]  # and so the state after it
    events = client.get("/api/sessions/default/config").json()["events"]
    assert events == [{"step": 300, "t": 0.3, "kind": "set", "changes": GAIN}]


def test_realtime_run_with_changes_matches_headless_at_the_reported_steps(client: TestClient) -> None:
    """Paced by the loop (ticks of varying step counts), changes land where the API said."""
    session = manager_of(client).get("default")
    client.post("/api/sessions/default/control", json={"action": "start", "speed": 5.0})
    assert wait_for(lambda: session.sim.k > 500)
    k1 = client.patch("/api/sessions/default/params", json=GAIN).json()["step"]
    assert wait_for(lambda: session.sim.k > k1 + 500)
    push = client.post("/api/sessions/default/disturbance", json={"force": 6.0, "duration": 0.04}).json()
    assert wait_for(lambda: session.sim.k > push["step"] + 300)
    end = client.post("/api/sessions/default/control", json={"action": "pause"}).json()["step"]
    k2 = push["step"]
    assert 0 < k1 < k2 < end
    live = manager_of(client).get("default").sim.log.copy()

    twin = headless()
    twin.step(k1)
    twin.set(GAIN)
    twin.step(k2 - k1)
    twin.push(force=6.0, duration=0.04)
    twin.step(end - k2)
    assert same(live, twin.log)


def test_push_shows_in_the_log_at_its_time_and_in_the_events(client: TestClient) -> None:
    step(client, 500)
    r = client.post("/api/sessions/default/disturbance", json={})
    assert r.status_code == 200
    assert r.json() == {"step": 500, "t": 0.5, "changes": {"push.t": 0.5}}
    step(client, 100)
    log = manager_of(client).get("default").sim.log
    cfg = client.get("/api/sessions/default").json()["config"]
    force, duration = cfg["push.force"], cfg["push.duration"]
    assert cfg["push.shape"] == "half-sine"
    # Independent expectation: F sin(pi (t - t0) / duration) on [t0, t0 + duration), zero elsewhere.
    t = np.arange(600) * 1e-3
    s = (t - 0.5) / duration
    expected = np.where((t >= 0.5) & (s < 1.0 - 1e-9), force * np.sin(np.pi * np.clip(s, 0, 1)), 0.0)
    assert np.allclose(log[:, Lo.L_PUSH], expected, rtol=1e-9, atol=1e-9)
    assert np.count_nonzero(log[:, Lo.L_PUSH]) == round(duration / 1e-3) - 1  # the half-sine is 0 at its start
    unpushed = headless()
    unpushed.step(600)
    assert same(log[:501], unpushed.log[:501])
    assert log[502, Lo.L_TH1D] != unpushed.log[502, Lo.L_TH1D]
    events = client.get("/api/sessions/default/config").json()["events"]
    assert events == [{"step": 500, "t": 0.5, "kind": "push", "changes": {"push.t": 0.5}}]


def parse_csv(text: str) -> np.ndarray:
    return np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)


def test_export_has_one_row_per_control_step_and_the_core_csv_bytes(client: TestClient) -> None:
    step(client, 1234)
    r = client.get("/api/sessions/default/export.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    text = r.text
    assert text.startswith(header(system="iwip"))
    rows = parse_csv(text)
    assert rows.shape == (1234, len(Lo.COLUMNS) + 4)  # the log's columns, then q1, q1_dot, q2, q2_dot
    assert np.allclose(rows[:, Lo.L_T], np.arange(1234) * 1e-3, rtol=0, atol=1e-12)
    twin = headless()
    twin.step(1234)
    assert text == "".join(iter_csv(twin.log))

    win = client.get("/api/sessions/default/export.csv", params={"t0": 0.1, "t1": 0.2}).text
    assert win == "".join(iter_csv(twin.log[100:201]))
    tail = client.get("/api/sessions/default/export.csv", params={"t0": 1.2}).text
    assert parse_csv(tail).shape[0] == 34
    empty = client.get("/api/sessions/default/export.csv", params={"t0": 5.0}).text
    assert empty == header(system="iwip")


def test_export_while_running_is_a_gapless_snapshot(client: TestClient) -> None:
    client.post("/api/sessions/default/control", json={"action": "start", "speed": 10.0})
    assert wait_for(lambda: manager_of(client).get("default").sim.k > 1000)
    rows = parse_csv(client.get("/api/sessions/default/export.csv").text)
    client.post("/api/sessions/default/control", json={"action": "pause"})
    n = rows.shape[0]
    assert n > 0
    assert np.allclose(rows[:, Lo.L_T], np.arange(n) * 1e-3, rtol=0, atol=1e-12)


def test_replay_document_reproduces_the_exported_csv_byte_for_byte(client: TestClient, tmp_path: Path) -> None:
    step(client, 200)
    client.patch("/api/sessions/default/params", json={"sim.seed": 7, "sensors.mode": "testbed"})  # seed: pending
    client.post("/api/sessions/default/control", json={"action": "reset"})  # pending applied, log restarts
    step(client, 150)
    client.patch("/api/sessions/default/params", json={"controller.astw.omega1": 80.0, "push.height": 0.3})
    step(client, 100)
    client.post("/api/sessions/default/disturbance", json={"force": -5.0})
    session = manager_of(client).get("default")
    client.post("/api/sessions/default/control", json={"action": "start", "speed": 4.0})
    assert wait_for(lambda: session.sim.k > 500)
    k = client.patch("/api/sessions/default/params", json={"controller.name": "stw", "actuator.tau_max": "inf"}).json()[
        "step"
    ]
    assert wait_for(lambda: session.sim.k > k + 300)
    client.post("/api/sessions/default/control", json={"action": "pause"})

    doc = client.get("/api/sessions/default/config").json()
    assert doc["config"]["sim.seed"] == 7 and doc["steps"] == manager_of(client).get("default").sim.k
    assert [e["kind"] for e in doc["events"]] == ["set", "push", "set"]
    exported = client.get("/api/sessions/default/export.csv").content
    run_json = tmp_path / "run.json"
    run_json.write_text(json.dumps(doc))
    out = tmp_path / "replayed.csv"
    assert cli.main(["simulate", "--replay", str(run_json), "--out", str(out)]) == 0
    assert out.read_bytes() == exported
    assert not math.isnan(float(exported.splitlines()[-1].split(b",")[1]))
