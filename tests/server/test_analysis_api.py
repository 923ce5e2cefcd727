"""``GET /api/sessions/{id}/analysis``: the stability analysis of a session's live configuration."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from sim_core import resolve
from sim_core.analysis import analyse


def test_analysis_follows_the_live_gains(client: TestClient) -> None:
    made = client.post("/api/sessions", json={"preset": "sim-s2", "reading": "lab-choices"})
    assert made.status_code == 201, made.text
    sid = made.json()["id"]
    doc = client.get(f"/api/sessions/{sid}/analysis").json()
    live = client.get(f"/api/sessions/{sid}").json()["config"]
    expected = analyse(resolve(live)).to_json()
    assert doc["preset"] == "sim-s2" and doc["controller"] == "astw"
    assert doc["margin"]["dI_max"] == pytest.approx(expected["margin"]["dI_max"])
    assert doc["margin"]["percent_of_I_model"] == pytest.approx(expected["margin"]["percent_of_I_model"])
    got = [z["re"] for z in doc["zero_dynamics"]["eigenvalues"]]
    assert got == pytest.approx([z["re"] for z in expected["zero_dynamics"]["eigenvalues"]])
    assert doc["margin"]["dI_max"] == pytest.approx(0.05)  # alpha1 of the preset (closed form)
    # a slider move (PATCH) changes the margin to alpha1's new value at once
    r = client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.alpha1": 0.4})
    assert r.status_code == 200, r.text
    after = client.get(f"/api/sessions/{sid}/analysis").json()
    assert after["margin"]["dI_max"] == pytest.approx(0.4)
    assert after["margin"]["stable"] is True and after["zero_dynamics"]["stable"] is True
    assert after["margin"]["percent_of_I_model"] == pytest.approx(100 * 0.4 / after["plant"]["I_model"])


def test_analysis_of_an_unknown_session_is_404(client: TestClient) -> None:
    assert client.get("/api/sessions/no-such-session/analysis").status_code == 404


@pytest.mark.parametrize(("reading", "alpha1", "stable"), [("lab-choices", 0.05, False), ("paper-alpha1", 0.4, True)])
def test_analysis_follows_the_session_s_reading(client: TestClient, reading: str, alpha1: float, stable: bool) -> None:
    made = client.post("/api/sessions", json={"preset": "sim-s2", "reading": reading})
    assert made.status_code == 201, made.text
    doc = client.get(f"/api/sessions/{made.json()['id']}/analysis").json()
    assert doc["alpha1"] == alpha1 and doc["margin"]["dI_max"] == pytest.approx(alpha1)
    assert doc["margin"]["stable"] is stable and doc["zero_dynamics"]["stable"] is stable
