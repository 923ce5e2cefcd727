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


def test_analysis_answers_the_verdict_and_the_gain_check(client: TestClient) -> None:
    """The new fields, equal to the library's; a Theta = 1e-6 slider move turns the verdict from verified."""
    made = client.post("/api/sessions", json={"preset": "sim-s1-case1", "reading": "remark7-plant"})
    assert made.status_code == 201, made.text
    sid = made.json()["id"]
    doc = client.get(f"/api/sessions/{sid}/analysis").json()
    expected = analyse(resolve(client.get(f"/api/sessions/{sid}").json()["config"])).to_json()
    for key in ("verdict", "verdict_reasons", "linearisation_assumes", "reaching", "chattering", "verification"):
        assert doc[key] == expected[key], key
    assert doc["verdict"] == "verified"
    assert doc["verification"]["assumes"].startswith("a 5 s run")
    assert doc["chattering"]["assumes"].startswith("sampled at dt")
    r = client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.Theta": 1e-6})
    assert r.status_code == 200, r.text
    after = client.get(f"/api/sessions/{sid}/analysis").json()
    assert after["stable"] is True  # the linearisation cannot see it
    assert after["verdict"] in ("not verified", "unstable")
    assert after["reaching"]["ok"] is False and after["verification"]["fallen"] is True
