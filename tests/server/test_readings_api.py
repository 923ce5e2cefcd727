"""Readings in the lab's API: listed, chosen when a session loads a preset, validated, named in
the session's info and its replay document, and the replay repeats the run."""

from __future__ import annotations

import json
from pathlib import Path

from fastapi.testclient import TestClient

from iwip_lab.cli import main as cli
from sim_core.config.readings import DEFAULT_READING, reading_names

from .helpers import headless, manager_of, same


def test_readings_are_listed_with_exactly_one_default(client: TestClient) -> None:
    items = client.get("/api/readings").json()
    assert [r["name"] for r in items] == reading_names()
    assert [r["name"] for r in items if r["default"]] == [DEFAULT_READING]
    alpha = next(r for r in items if r["name"] == "paper-alpha1")
    assert alpha["rules"][0]["presets"] == ["sim-*"] and alpha["rules"][0]["set"]["controller.astw.alpha1"] == 0.4
    assert "Experiment 1" in alpha["rules"][0]["source"]["controller.astw.alpha1"]


def test_a_session_loads_a_preset_under_a_reading(client: TestClient) -> None:
    r = client.post("/api/sessions", json={"id": "r1", "preset": "sim-s2", "reading": "model-uncertainty"})
    assert r.status_code == 201, r.text
    info = r.json()
    assert info["reading"] == "model-uncertainty" and info["config"]["uncertainty.target"] == "model"
    twin = headless("sim-s2", reading="model-uncertainty")
    assert info["config"] == client.get("/api/sessions/r1").json()["config"]
    assert manager_of(client).get("r1").sim.config == twin.config
    assert client.get("/api/sessions/default").json()["reading"] == DEFAULT_READING  # none given: the default


def test_switching_reading_keeps_the_preset_and_restarts(client: TestClient) -> None:
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 50})
    r = client.post("/api/sessions/default/control", json={"action": "reset", "reading": "paper-alpha1"})
    assert r.status_code == 200, r.text
    info = r.json()
    assert info["reading"] == "paper-alpha1" and info["preset"] == "sim-s1-case1" and info["step"] == 0
    assert info["config"]["controller.astw.alpha1"] == 0.4
    # a new preset keeps the session's reading
    info = client.post("/api/sessions/default/control", json={"action": "reset", "preset": "sim-s2"}).json()
    assert info["reading"] == "paper-alpha1" and info["config"]["controller.astw.alpha1"] == 0.4
    info = client.post("/api/sessions/default/control", json={"action": "reset", "reading": "lab-choices"}).json()
    assert info["config"]["controller.astw.alpha1"] == 0.05


def test_an_unknown_reading_is_a_422_naming_the_field_and_changes_nothing(client: TestClient) -> None:
    before = client.get("/api/sessions/default").json()
    for path, body in (
        ("/api/sessions", {"id": "bad", "reading": "nope"}),
        ("/api/sessions/default/control", {"action": "reset", "reading": "nope"}),
        ("/api/sessions/default/control", {"action": "reset", "reading": 3}),
    ):
        r = client.post(path, json=body)
        assert r.status_code == 422, r.text
        assert any(d["loc"][-1] == "reading" for d in r.json()["detail"]), r.text
    after = client.get("/api/sessions/default").json()
    assert after["config"] == before["config"] and after["reading"] == before["reading"]
    assert "bad" not in {s["id"] for s in client.get("/api/sessions").json()}


def test_the_replay_document_names_the_reading_and_repeats_the_run(client: TestClient, tmp_path: Path) -> None:
    client.post(
        "/api/sessions/default/control", json={"action": "reset", "preset": "exp2-astw", "reading": "voltage-command"}
    )
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 300})
    client.post("/api/sessions/default/disturbance", json={"force": 6.0})
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 200})
    doc = client.get("/api/sessions/default/config").json()
    assert doc["reading"] == "voltage-command" and doc["config"]["actuator.command"] == "voltage"
    run_json = tmp_path / "run.json"
    run_json.write_text(json.dumps(doc))
    out = tmp_path / "replayed.csv"
    assert cli.main(["simulate", "--replay", str(run_json), "--out", str(out)]) == 0
    assert out.read_bytes() == client.get("/api/sessions/default/export.csv").content
    # and the live run is the headless run of preset + reading (no push in the first 300 steps)
    twin = headless("exp2-astw", reading="voltage-command")
    twin.step(300)
    assert same(twin.log, manager_of(client).get("default").sim.log[:300])


def test_the_wizard_walks_the_sessions_preset_under_its_reading(client: TestClient) -> None:
    client.post("/api/sessions", json={"id": "w1", "preset": "exp2-astw", "reading": "astw-theta-remark7"})
    r = client.put("/api/sessions/w1/wizard", json={"apply": True})
    assert r.status_code == 200, r.text
    assert r.json()["values"]["controller.astw.Theta"] == 0.0092  # the reading's, not the preset's 0.795
    info = client.get("/api/sessions/w1").json()
    assert info["reading"] == "astw-theta-remark7" and info["config"]["controller.astw.Theta"] == 0.0092
