"""``GET /api/sessions/{id}/analysis`` of a TORA or Acrobot session (issue 27): their linear analysis
about the upright, checked against the plants' linearisations written out here and the TORA's
margin c Delta(m e) < alpha1 (docs/systems.md)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from sim_core.config.presets import load_preset


def _analysis(client: TestClient, preset: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
    body: dict[str, Any] = {"preset": preset} | ({"params": params} if params else {})
    made = client.post("/api/sessions", json=body)
    assert made.status_code == 201, made.text
    r = client.get(f"/api/sessions/{made.json()['id']}/analysis")
    assert r.status_code == 200, r.text
    return dict(r.json())


def _poles(zs: Any) -> np.ndarray:
    return np.array(sorted((complex(z["re"], z["im"]) for z in zs), key=lambda z: (z.real, z.imag)))


def test_the_tora_s_analysis_has_its_spring_mode_its_reaching_pole_and_its_margin(client: TestClient) -> None:
    ov = load_preset("tora-rtac").overrides
    doc = _analysis(client, "tora-rtac")
    assert doc["system"] == "tora" and doc["controller"] == "astw" and doc["stable"] is True
    # open loop: the cart on its spring with the rotor free, omega^2 = k J / ((M + m) J - (m e)^2), J = I + m e^2
    m, e, big_m, k, inertia = (float(ov[f"tora.{n}"]) for n in ("m", "e", "M", "k", "I"))
    j = inertia + m * e * e
    omega = math.sqrt(k * j / ((big_m + m) * j - (m * e) ** 2))
    assert max(abs(z.imag) for z in _poles(doc["open_loop"])) == pytest.approx(omega, rel=1e-6)
    alpha1, c = float(ov["controller.astw.alpha1"]), float(ov["tora.design.c"])
    assert doc["reaching_pole"] == pytest.approx(-1.0 / alpha1)
    assert len(doc["zero_dynamics"]) == 3 and all(z.real < 0 for z in _poles(doc["zero_dynamics"]))
    assert doc["margin"] == {
        "me_delta": 0.0,
        "me_margin": pytest.approx(alpha1 / c),
        "c": c,
        "alpha1": alpha1,
        "inside": True,
    }
    assert doc["discrete_poles"] == [] and doc["local_only"] is False


@pytest.mark.parametrize(("dparam", "inside"), [(20.0, True), (50.0, False)])
def test_the_tora_s_verdict_turns_at_the_margin(client: TestClient, dparam: float, inside: bool) -> None:
    ov = load_preset("tora-rtac").overrides
    params = {"uncertainty.param": "tora.e", "uncertainty.dparam": dparam, "uncertainty.target": "plant"}
    doc = _analysis(client, "tora-rtac", params)
    me = float(ov["tora.m"]) * float(ov["tora.e"])
    margin = doc["margin"]
    assert isinstance(margin, dict)
    assert margin["me_delta"] == pytest.approx(me * dparam / 100.0, rel=1e-9)
    assert margin["inside"] is inside and doc["stable"] is inside  # Hurwitz iff c Delta(m e) < alpha1
    assert bool(max(z.real for z in _poles(doc["zero_dynamics"])) < 0) is inside


def test_the_acrobot_s_analysis_is_local_with_its_saddle_and_sliding_mode(client: TestClient) -> None:
    ov = load_preset("acrobot-spong").overrides
    doc = _analysis(client, "acrobot-spong")
    # open loop: M s^2 q = G q at the upright (Spong's links, inertias about the centres of mass)
    m1, m2, l1, lc1, lc2, i1, i2, g = (
        float(ov[f"acrobot.{n}"]) for n in ("m1", "m2", "l1", "lc1", "lc2", "I1", "I2", "g")
    )
    m12 = i2 + m2 * (lc2**2 + l1 * lc2)
    mass = np.array([[i1 + i2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2), m12], [m12, i2 + m2 * lc2**2]])
    grav = g * np.array([[m1 * lc1 + m2 * l1 + m2 * lc2, m2 * lc2], [m2 * lc2, m2 * lc2]])
    s = np.sqrt(np.linalg.eigvals(np.linalg.solve(mass, grav)).real)
    np.testing.assert_allclose(_poles(doc["open_loop"]).real, np.sort(np.concatenate([-s, s])), rtol=1e-6)
    assert doc["system"] == "acrobot" and doc["local_only"] is True and doc["margin"] is None
    assert doc["reaching_pole"] == pytest.approx(-1.0 / float(ov["controller.astw.alpha1"]))
    assert doc["stable"] is True and "local only" in str(doc["note"])


def test_the_acrobot_s_lqr_analysis_gives_its_sampled_poles(client: TestClient) -> None:
    doc = _analysis(client, "acrobot-spong", {"controller.name": "lqr"})
    dt = float(doc["dt"])
    z = _poles(doc["discrete_poles"])
    s = _poles(doc["closed_loop"])
    assert doc["how"].startswith("discrete LQR") and doc["reaching_pole"] is None and doc["zero_dynamics"] is None
    np.testing.assert_allclose(np.sort(np.abs(z)), np.sort(np.exp(s.real * dt)), rtol=1e-9)
