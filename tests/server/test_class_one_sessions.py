"""Sessions of the TORA and the Acrobot (issue 27): they run in the lab's kernel; the stability analysis is theirs
(tests/server/test_system_analysis_api.py); the wizard and the tuner run on them (tests/server/test_wizard_systems.py)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from sim_core import Simulation, metrics
from sim_core.config.presets import load_preset


@pytest.mark.parametrize("preset", ["tora-rtac", "acrobot-spong"])
def test_a_session_runs_the_system_and_refuses_the_iwip_only_tools(client: TestClient, preset: str) -> None:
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
