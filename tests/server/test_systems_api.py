"""GET /api/systems (issue 27): each system of system.name, its coordinates' names and units, and its preset."""

from __future__ import annotations

from fastapi.testclient import TestClient

from sim_core.config.presets import load_preset

from .helpers import PRESET


def test_each_system_names_its_coordinates_units_and_the_preset_that_starts_it(module_client: TestClient) -> None:
    r = module_client.get("/api/systems")
    assert r.status_code == 200, r.text
    systems = {s["name"]: s for s in r.json()}
    assert list(systems) == ["iwip", "tora", "acrobot"]  # iwip-lab systems' order
    units = {name: [c["unit"] for c in s["coordinates"]] for name, s in systems.items()}
    # the issue: the TORA's q1 the cart position in m, its q2 the rotor angle; the Acrobot's two angles
    assert units == {"iwip": ["rad", "rad"], "tora": ["m", "rad"], "acrobot": ["rad", "rad"]}
    assert [c["name"] for c in systems["iwip"]["coordinates"]] == ["theta1", "theta2"]
    assert [c["name"] for c in systems["tora"]["coordinates"]] == ["x", "theta"]
    assert all(c["meaning"] for s in systems.values() for c in s["coordinates"])
    assert {n: s["preset"] for n, s in systems.items()} == {
        "iwip": PRESET,
        "tora": "tora-rtac",
        "acrobot": "acrobot-spong",
    }
    for name, s in systems.items():  # each preset runs its system
        assert load_preset(s["preset"]).overrides.get("system.name", "iwip") == name
