"""Issue 27, Remark 1: the wizard's walk and the tuner on the TORA and the Acrobot through the API.

The walk goes 1, 2, 3, 5, 6, 7, 8 from the preset's values (step 4 is passed over, its reason in
``skipped`` and in the step list), with the trials it runs itself; the readouts carry q1's unit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from sim_core.config.presets import load_preset
from sim_core.systems import get_system

from .helpers import wait_for
from .test_wizard_api import wiz

PRESETS = {"tora": "tora-rtac", "acrobot": "acrobot-spong"}
TITLES = {"tora": "the TORA", "acrobot": "the Acrobot"}
Q1_UNIT = {"tora": "m", "acrobot": "rad"}


@pytest.fixture(autouse=True)
def _data(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IWIP_DATA_DIR", str(tmp_path / "data"))


def _session(client: TestClient, system: str) -> str:
    r = client.post("/api/sessions", json={"id": f"w-{system}", "preset": PRESETS[system]})
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


@pytest.mark.timeout(300)
@pytest.mark.parametrize("system", sorted(PRESETS))
def test_the_wizard_walks_every_step_that_applies_to_the_end(client: TestClient, system: str) -> None:
    sid = _session(client, system)
    view = wiz(client, sid, method="PUT")
    assert view["system"] == system and view["current"] == 1 and view["unlocked"] == []
    reason = view["skipped"]["4"]
    assert reason.startswith(f"does not apply on {TITLES[system]}: Theta(q) is Lemma 1's function of the state")
    step4 = view["steps"][3]
    assert step4["applies"] is False and step4["skipped"] == reason
    assert all("applies" not in s for s in view["steps"] if s["number"] != 4)
    # step 1: the model's Theta at the initial state (Lemma 1: m22 - m21 m12/m11 of the module's M(q))
    m = get_system(system).inertia(np.array([float(load_preset(PRESETS[system]).overrides["init.q1"]), 0.0]))
    assert view["readout"]["met"] is True
    assert view["readout"]["values"]["Theta"] == pytest.approx(m[1, 1] - m[0, 1] ** 2 / m[0, 0], rel=1e-12)
    assert view["readout"]["units"]["Theta"] == "kg m^2"
    # a key at step 1 is locked there: Theta(q) is the model's, not a gain
    r = client.post(f"/api/sessions/{sid}/wizard/choose", json={"values": {"controller.astw.Theta": 0.01}})
    assert r.status_code == 422 and "sets no key" in r.text
    visited = [1]
    for n in (2, 3):
        view = wiz(client, sid, "next")
        assert view["current"] == n
        view = wiz(client, sid, "choose", prescribed=True)
        assert view["readout"]["met"], view["readout"]["explanation"]
        visited.append(n)
    for n in (5, 6, 7, 8):
        view = wiz(client, sid, "next")
        assert view["current"] == n  # 3 -> 5: step 4 is passed over, never a dead end
        view = wiz(client, sid, "search")
        assert view["current"] == n and view["tries"], n
        units = view["readout"]["units"]
        assert units["ise"] == f"{Q1_UNIT[system]}^2 s" and units["iae"] == f"{Q1_UNIT[system]} s"
        assert "theta1" not in view["readout"]["explanation"]
        visited.append(n)
    assert visited == [1, 2, 3, 5, 6, 7, 8]
    assert wiz(client, sid, "next")["current"] == 8  # the end
    assert wiz(client, sid, "back")["current"] == 7
    assert [wiz(client, sid, "back")["current"] for _ in range(3)] == [6, 5, 3]
    saved = client.post(f"/api/sessions/{sid}/wizard/save", json={"name": f"tuned-{system}"})
    assert saved.status_code == 201, saved.text
    assert load_preset(f"tuned-{system}").overrides["system.name"] == system


@pytest.mark.timeout(300)
@pytest.mark.parametrize("system", sorted(PRESETS))
def test_the_tuner_runs_on_the_system(client: TestClient, system: str) -> None:
    sid = _session(client, system)
    r = client.post(f"/api/sessions/{sid}/tune", json={"budget": "quick", "seed": 0})
    assert r.status_code == 202, r.text

    def finished() -> bool:
        return bool(client.get(f"/api/sessions/{sid}/tune").json()["state"] != "running")

    assert wait_for(finished, timeout=240, interval=0.1)
    job = client.get(f"/api/sessions/{sid}/tune").json()
    assert job["state"] == "done", job["error"]
    steps = job["result"]["steps"]
    assert [s["number"] for s in steps] == list(range(1, 9))
    assert steps[3]["applies"] is False and steps[3]["skipped"].startswith(f"does not apply on {TITLES[system]}")
    assert job["result"]["completed"] is True
