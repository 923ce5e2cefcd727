"""Issue 11 items 2-3 and issue 10 item 6 on the server: the ``fallen`` state, the scenario's
gains on a controller switch, reset to the preset, variants, imports and the one-moment bundle."""

from __future__ import annotations

import io
import json
import math
import tomllib
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.sessions.fallen import FallenDetector, tilt
from sim_core.config.presets import presets_dir
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import replay
from sim_core.io.logcsv import rows_to_csv

from .helpers import manager_of

REPO_PRESETS = Path(__file__).resolve().parents[2] / "presets"


def _rows(t: np.ndarray, theta1: np.ndarray) -> np.ndarray:
    rows = np.zeros((t.size, Lo.N_L))
    rows[:, Lo.L_T] = t
    rows[:, Lo.L_TH1] = theta1
    return rows


# ------------------------------------------------------------------ the detector
def test_fallen_flips_after_the_hold_and_back_whatever_the_batches() -> None:
    dt = 0.001
    t = np.arange(6000) * dt
    # down (2.5 rad) on [1, 1.3) s: too short; down on [2, 4) s: fallen at 2.5 s; up again
    # from 4 s: recovered at 4.5 s; a full turn (2 pi + 0.1 rad) is upright, not fallen.
    theta = np.full(t.size, 2 * math.pi + 0.1)
    theta[(t >= 1.0) & (t < 1.3)] = 2.5
    theta[(t >= 2.0) & (t < 4.0)] = -2.5
    rows = _rows(t, theta)
    expected = [(2500, True), (4500, False)]
    rng = np.random.default_rng(1)
    for trial in range(5):
        det = FallenDetector(angle=math.pi / 2, hold=0.5)
        got = []
        a = 0
        while a < t.size:
            b = min(t.size, a + int(rng.integers(1, 900)) if trial else t.size)
            got += [(tr.step, tr.fallen) for tr in det.update(rows[a:b], a)]
            a = b
        assert got == expected
    assert tilt(np.array([2 * math.pi + 0.1, -3.0, math.pi]))[0] == pytest.approx(0.1)


def test_the_testbed_falls_under_a_40_n_push_and_stands_an_8_n_one(client: TestClient) -> None:
    for force, falls in ((8.0, False), (40.0, True)):
        sid = client.post("/api/sessions", json={"preset": "exp2-stw"}).json()["id"]
        client.patch(f"/api/sessions/{sid}/params", json={"push.t": "inf"})
        client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 333})  # 2 s at 6 ms
        client.post(f"/api/sessions/{sid}/disturbance", json={"force": force})
        info = client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 667}).json()
        assert info["state"] == "paused"  # never diverged: the run goes on
        assert info["fallen"] is falls, info
        sim = manager_of(client).get(sid).sim
        down = tilt(sim.log[:, Lo.L_TH1]) > math.pi / 2
        assert bool(down[-100:].all()) is falls  # hanging at the end, or balanced
        if falls:  # detected 0.5 s into the first stretch that stays down
            first = int(np.flatnonzero(down)[0])
            assert info["fallen_t"] == pytest.approx(sim.log[first, Lo.L_T] + 0.5, abs=0.007)


def test_without_a_controller_the_pendulum_falls_from_pi_over_2(client: TestClient) -> None:
    sid = client.post("/api/sessions", json={"preset": "sim-s1-case1", "controller": "none"}).json()["id"]
    with client.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        ws.receive_json()  # hello
        info = client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 1000}).json()
        events: list[dict[str, Any]] = []
        while not any(e["changes"].get("state") == "fallen" for e in events):
            msg = ws.receive_json()
            events += [e for e in msg.get("events", []) if e["kind"] == "control"]
    assert info["fallen"] is True and info["state"] == "paused"
    # theta1(0) = pi/2 exactly (not beyond); every later step is beyond, so 0.5 s after step 1
    assert info["fallen_t"] == pytest.approx(0.501, abs=1e-9)
    ev = next(e for e in events if e["changes"].get("state") == "fallen")
    assert ev["step"] == 501 and "90 deg" in ev["changes"]["reason"]
    reset = client.post(f"/api/sessions/{sid}/control", json={"action": "reset"}).json()
    assert reset["fallen"] is False and reset["fallen_t"] is None


# ------------------------------------------------------------------ the scenario's gains
def _toml(name: str) -> dict:
    return tomllib.loads((presets_dir() / f"{name}.toml").read_text())


def test_controller_switch_loads_the_scenarios_gains_or_says_untuned(client: TestClient) -> None:
    testbed = _toml("_testbed")["set"]
    sid = client.post("/api/sessions", json={"preset": "exp1-stw", "reading": "lab-choices"}).json()["id"]
    info = client.get(f"/api/sessions/{sid}").json()
    assert info["preset_config"]["controller.stw.k1"] == testbed["controller.stw.k1"] == 1.6
    # every STW number cites the paper; only the anti-windup switch is this lab's
    assert info["gains"]["origin"] == "lab" and info["gains"]["text"].endswith("not the paper's) for: antiwindup")
    client.patch(f"/api/sessions/{sid}/params", json={"controller.stw.k1": 5.0, "uncertainty.dI": 10.0})
    astw = client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "controller": "astw"}).json()
    for key in ("controller.astw.mu", "controller.astw.km", "controller.astw.omega1"):
        assert astw["config"][key] == testbed[key]
    assert astw["config"]["uncertainty.dI"] == 10.0  # the user's other keys stay
    back = client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "controller": "stw"}).json()
    assert back["config"]["controller.stw.k1"] == 1.6  # the scenario's, not the edit
    smc = client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "controller": "smc"}).json()
    assert smc["gains"]["origin"] == "lab" and "not the paper's" in smc["gains"]["text"]
    lqr = client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "controller": "lqr"}).json()
    assert lqr["gains"]["origin"] == "untuned" and "untuned defaults" in lqr["gains"]["text"]

    # a simulation preset: the STW gets the paper's Scenario 3 gains
    s3 = _toml("sim-s3-stw")["set"]
    sid = client.post("/api/sessions", json={"preset": "sim-s1-case1", "reading": "lab-choices"}).json()["id"]
    stw = client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "controller": "stw"}).json()
    assert stw["config"]["controller.stw.k1"] == s3["controller.stw.k1"] == 195.0
    assert stw["config"]["controller.stw.k2"] == s3["controller.stw.k2"]
    assert "Scenario 3" in stw["gains"]["sources"]["controller.stw.k1"]
    rise = client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "controller": "rise"}).json()
    assert rise["gains"]["origin"] == "untuned"
    off = client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "controller": "none"}).json()
    assert off["gains"] == {
        "controller": "none",
        "origin": "none",
        "sources": {},
        "text": "no controller (the pendulum left to itself): no gains",
    }


def test_variants_and_reset_to_the_preset(client: TestClient) -> None:
    variants = _toml("sim-s1-case1")["variants"]
    sid = client.post("/api/sessions", json={"preset": "sim-s1-case1", "reading": "lab-choices"}).json()["id"]
    client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.5})
    info = client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "variant": 2}).json()
    assert info["variant"] == 2
    for key, value in variants[2]["set"].items():
        assert info["config"][key] == value == info["preset_config"][key]
    assert info["config"]["controller.astw.mu"] == 1e-4  # back to the preset's
    bad = client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "variant": 9})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][-1] == "variant"
    assert client.get(f"/api/sessions/{sid}").json()["variant"] == 2  # untouched by the refusal


# ------------------------------------------------------------------ imports and the bundle
def _run_with_changes(client: TestClient) -> str:
    sid = client.post("/api/sessions", json={"preset": "exp2-astw"}).json()["id"]
    client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 200})
    client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.2})
    client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 100})
    client.post(f"/api/sessions/{sid}/disturbance", json={"force": 12.0})
    client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 300})
    return sid


def test_an_imported_replay_document_repeats_the_run_byte_for_byte(client: TestClient) -> None:
    sid = _run_with_changes(client)
    doc = client.get(f"/api/sessions/{sid}/config").json()
    original = client.get(f"/api/sessions/{sid}/export.csv").text
    other = client.post("/api/sessions", json={}).json()["id"]
    r = client.post(f"/api/sessions/{other}/import", json={"replay": doc, "start": False})
    assert r.status_code == 200, r.text
    assert r.json()["imported"] == {"kind": "replay", "events": 2, "steps": 600}
    client.post(f"/api/sessions/{other}/control", json={"action": "step", "steps": doc["steps"]})
    assert client.get(f"/api/sessions/{other}/export.csv").text == original

    bad = json.loads(json.dumps(doc))
    bad["events"][0]["changes"] = {"controller.astw.muu": 1.0}
    r = client.post(f"/api/sessions/{other}/import", json={"replay": bad})
    assert r.status_code == 422
    loc = r.json()["detail"][0]["loc"]
    assert loc[:4] == ["body", "replay", "events", 0] and loc[-1] == "controller.astw.muu"
    bad = {**doc, "config": {**doc["config"], "plant.m": -1.0}}
    r = client.post(f"/api/sessions/{other}/import", json={"replay": bad})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "plant.m"
    assert client.get(f"/api/sessions/{other}/export.csv").text == original  # untouched by refusals


def test_an_imported_preset_goes_to_the_users_folder_and_runs(client: TestClient, tmp_path: Path) -> None:
    sid = client.post("/api/sessions", json={}).json()["id"]
    before = sorted(p.name for p in REPO_PRESETS.glob("*.toml"))
    text = (
        'title = "mine"\nextends = "_sim-astw"\n[set]\n"controller.astw.omega1" = 90.0\n'
        '[source]\n"controller.astw.omega1" = "assumption: a try"\n'
    )
    r = client.post(f"/api/sessions/{sid}/import", json={"preset": {"name": "mine-1", "toml": text}})
    assert r.status_code == 200, r.text
    info = r.json()
    assert info["preset"] == info["imported"]["name"] and info["config"]["controller.astw.omega1"] == 90.0
    assert info["imported"]["label"] == "mine-1" and info["preset"].startswith("mine-1.")  # + its own key
    assert info["state"] == "running"
    saved = Path(info["imported"]["path"])
    assert saved.read_text().split("\n", 1)[1] == text and REPO_PRESETS not in saved.parents  # after its owner's mark
    assert sorted(p.name for p in REPO_PRESETS.glob("*.toml")) == before
    again = client.post(f"/api/sessions/{sid}/import", json={"preset": {"name": "mine-1", "toml": text}})
    assert again.status_code == 422 and "overwrite" in again.json()["detail"][0]["msg"]
    unsourced = text.replace('[source]\n"controller.astw.omega1" = "assumption: a try"\n', "")
    r = client.post(f"/api/sessions/{sid}/import", json={"preset": {"name": "mine-2", "toml": unsourced}})
    assert r.status_code == 422 and "controller.astw.omega1" in r.json()["detail"][0]["loc"][-1]
    r = client.post(f"/api/sessions/{sid}/import", json={"preset": {"name": "exp1-stw", "toml": text}})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "name"


def test_the_bundle_holds_the_csv_and_replay_of_one_step(client: TestClient) -> None:
    sid = _run_with_changes(client)
    client.post(f"/api/sessions/{sid}/control", json={"action": "start", "speed": 10.0})
    r = client.get(f"/api/sessions/{sid}/bundle.zip")
    assert r.status_code == 200
    zf = zipfile.ZipFile(io.BytesIO(r.content))
    moment = json.loads(zf.read("moment.json"))
    doc = json.loads(zf.read("replay.json"))
    csv = zf.read("run.csv").decode()
    assert moment["step"] == doc["steps"] == int(r.headers["X-IWIP-Step"]) == csv.count("\n") - 1
    assert rows_to_csv(replay(doc).log, "iwip") == csv.split("\n", 1)[1]  # the replay repeats the CSV exactly


def test_a_session_adopting_a_run_with_rows_knows_whether_it_has_fallen(client: TestClient) -> None:
    """A run that already has rows (a fork of the timeline) starts with their fallen state."""
    sid = client.post("/api/sessions", json={"preset": "sim-s1-case1", "controller": "none"}).json()["id"]
    session = manager_of(client).get(sid)
    sim = session.sim
    sim.step(1000)  # down since 0.5 s
    session.control("pause", new_sim=sim)
    info = client.get(f"/api/sessions/{sid}").json()
    assert info["fallen"] is True and info["fallen_t"] == pytest.approx(0.501, abs=1e-9)


def test_the_cli_and_the_lab_give_a_controller_the_same_scenario_gains(capsys: pytest.CaptureFixture[str]) -> None:
    from iwip_lab.cli.main import main
    from server.sessions.scenario import scenario_config

    for preset, controller in (("sim-s1-case1", "stw"), ("exp1-astw", "smc"), ("sim-s2", "lqr")):
        assert main(["simulate", "--preset", preset, "--controller", controller, "--print-config"]) == 0
        cli = json.loads(capsys.readouterr().out)
        assert cli["config"] == scenario_config(preset, controller, cli["reading"]), (preset, controller)


def test_a_gains_table_is_validated_naming_the_field() -> None:
    from sim_core.config.presets import PresetError, parse_preset

    base = 'extends = "_sim-astw"\n'
    cases = {
        "[gains.foo]\nset = {}\n": "gains.foo",
        '[gains.stw]\nset = { "controller.astw.mu" = 1.0 }\n': "gains.stw.set.controller.astw.mu",
        '[gains.stw]\nset = { "controller.stw.k1" = 5.0 }\n': "gains.stw.source.controller.stw.k1",
        '[gains.stw]\nset = { "controller.stw.k1" = -5.0 }\nsource = { "controller.stw.k1" = "x" }\n': "gains.stw.set",
    }
    for text, where in cases.items():
        with pytest.raises(PresetError) as err:
            parse_preset("t", base + text)
        assert where in err.value.key, (text, err.value.key)
    ok = parse_preset(
        "t",
        base
        + '[gains.rise]\nset = { "controller.rise.ks" = 2.0 }\nsource = { "controller.rise.ks" = "assumption: t" }\n',
    )
    assert ok.controller_gains("rise") == ({"controller.rise.ks": 2.0}, {"controller.rise.ks": "assumption: t"})
    assert ok.controller_gains("stw")[0]["controller.stw.k1"] == 195.0  # the base's table


def test_the_compiled_detector_matches_a_row_by_row_reading_of_its_rule() -> None:
    """Random angles around the threshold (wrapped turns included), random batch sizes: the
    transitions are those of the module docstring's rule applied one row at a time."""
    rng = np.random.default_rng(7)
    dt, angle, hold = 0.01, math.pi / 2, 0.05
    t = np.arange(4000) * dt
    theta = np.repeat(rng.uniform(-2.2, 2.2, 400), 10) + 2 * math.pi * rng.integers(-2, 3, 4000)
    theta[::97] = math.nan  # a NaN angle is not "down"
    expected, fallen, streak = [], False, None
    for i, (ti, th) in enumerate(zip(t, theta, strict=True)):
        down = abs(math.remainder(th, 2 * math.pi)) > angle if math.isfinite(th) else False
        if down == fallen:
            streak = None
            continue
        streak = ti if streak is None else streak
        if ti - streak >= hold - 1e-12:
            fallen, streak = not fallen, None
            expected.append((i, fallen))
    assert len(expected) > 20
    det, got, a = FallenDetector(angle=angle, hold=hold), [], 0
    while a < t.size:
        b = min(t.size, a + int(rng.integers(1, 50)))
        got += [(tr.step, tr.fallen) for tr in det.update(_rows(t[a:b], theta[a:b]), a)]
        a = b
    assert got == expected
    assert det.fallen is expected[-1][1]
