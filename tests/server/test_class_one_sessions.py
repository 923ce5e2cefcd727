"""Sessions of the TORA and the Acrobot (issue 27): they run in the lab's kernel; the stability analysis is theirs
(tests/server/test_system_analysis_api.py); the wizard and the tuner run on them (tests/server/test_wizard_systems.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from iwip_lab.cli import main as cli
from sim_core import Simulation, metrics
from sim_core.config.presets import load_preset
from sim_core.engine import layout as Lo

from .helpers import headless, manager_of, same


@pytest.mark.parametrize("preset", ["tora-rtac", "acrobot-spong"])
def test_a_session_runs_the_system_with_its_own_analysis_and_wizard(client: TestClient, preset: str) -> None:
    made = client.post("/api/sessions", json={"id": f"s-{preset}", "preset": preset})
    assert made.status_code == 201, made.text
    sid = made.json()["id"]
    cfg = client.get(f"/api/sessions/{sid}").json()["config"]
    assert cfg["system.name"] == load_preset(preset).overrides["system.name"]
    r = client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 500})
    assert r.status_code == 200, r.text
    sim = Simulation(load_preset(preset).config())  # the same 500 steps headless: the same run
    sim.step(500)
    live = client.get(f"/api/sessions/{sid}").json()["metrics"]
    want = metrics.compute(sim.log, sim.dt)
    assert live["ise"] == pytest.approx(want["ise"], rel=1e-12) and live["ise"] > 0.0
    assert live["final_theta1"] == pytest.approx(want["final_theta1"], rel=1e-12, abs=1e-15)
    analysis = client.get(f"/api/sessions/{sid}/analysis")  # the system's own (test_system_analysis_api.py)
    assert analysis.status_code == 200 and analysis.json()["system"] == cfg["system.name"]
    # the wizard and the tuner run on them (tests/server/test_wizard_systems.py walks and tunes)
    wizard = client.put(f"/api/sessions/{sid}/wizard", json={"preset": preset, "apply": False})
    assert wizard.status_code == 200 and wizard.json()["system"] == cfg["system.name"], wizard.text


@pytest.mark.parametrize("preset", ["tora-rtac", "acrobot-spong"])
def test_a_system_s_timeline_fork_and_replay_give_the_uninterrupted_run(
    client: TestClient, preset: str, tmp_path: Path
) -> None:
    """The timeline and replay on the TORA and the Acrobot (issue 27: every lab feature for each):
    300 steps, mu changed, a push, 300 steps; a fork at step 300 with mu changed again; 300 steps.
    The first 300 rows are the original's, the push is gone, a headless twin of the same events
    gives the same log bit for bit, and ``simulate --replay`` of the configuration export gives
    the session's CSV export byte for byte."""
    sid = client.post("/api/sessions", json={"preset": preset}).json()["id"]

    def step(n: int) -> None:
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": n}).status_code == 200

    step(300)
    assert client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.001}).status_code == 200
    assert client.post(f"/api/sessions/{sid}/disturbance", json={"force": 2.0}).status_code == 200
    step(300)
    before = manager_of(client).get(sid).sim.log.copy()
    assert np.any(before[300:, Lo.L_PUSH])
    assert client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.01}).status_code == 200
    r = client.post(f"/api/sessions/{sid}/fork", json={"step": 300, "start": False})
    assert r.status_code == 200 and r.json()["step"] == 300, r.text
    step(300)
    log = manager_of(client).get(sid).sim.log
    assert same(log[:300], before[:300]) and not np.any(log[300:, Lo.L_PUSH])
    twin = headless(preset)
    twin.step(300)
    twin.set({"controller.astw.mu": 0.01})
    twin.step(300)
    assert same(twin.log, log)
    doc = client.get(f"/api/sessions/{sid}/config").json()
    (tmp_path / "run.json").write_text(json.dumps(doc))
    out = tmp_path / "replayed.csv"
    assert cli.main(["simulate", "--replay", str(tmp_path / "run.json"), "--out", str(out)]) == 0
    assert out.read_bytes() == client.get(f"/api/sessions/{sid}/export.csv").content
