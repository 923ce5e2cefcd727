"""Issue 11 items 2-3 and issue 10 item 6 in the browser: the fallen banner and badge, reset
to the preset, undo/redo, one PATCH per edit, the controller switch with the scenario's
gains, imports and variants."""

from __future__ import annotations

import io
import json
import os
import re
import time
import tomllib
import zipfile
from pathlib import Path
from typing import Any

from playwright.sync_api import expect

from sim_core.config.presets import presets_dir

from .conftest import LabServer, new_session, session_info, shot

TIMEOUT = 60_000  # ms: waits for events, generous on a loaded machine


def reset_runs(lab: LabServer, sid: str, at_least: int, timeout: float = 60.0) -> dict[str, dict[str, Any]]:
    """The session's runs the run library holds from a reset, by id (waits for ``at_least``)."""
    deadline = time.monotonic() + timeout
    with lab.client() as client:
        while True:
            runs = {
                r["id"]: r for r in client.get("/api/runs").json() if r["session"] == sid and r["reason"] == "reset"
            }
            if len(runs) >= at_least or time.monotonic() > deadline:
                return runs
            time.sleep(0.1)


def url(lab: LabServer, sid: str) -> str:
    return f"{lab.base}/?session={sid}&view3d=0"


def _testbed_set() -> dict[str, Any]:
    return tomllib.loads((presets_dir() / "_testbed.toml").read_text())["set"]


def server_config(lab: LabServer, sid: str, key: str) -> Any:
    return session_info(lab, sid)["config"][key]


def wait_config(page: Any, key: str, value: Any) -> None:
    page.wait_for_function("([k, v]) => window.iwipLab.config[k] === v", arg=[key, value], timeout=TIMEOUT)


def test_fallen_after_a_40_n_push_and_with_no_controller(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="exp2-stw", reading="lab-choices", start=True, speed=2.0, params={"push.t": "inf"})
    page, console = open_page(url(lab, sid))
    page.wait_for_function("window.iwipLab.status && window.iwipLab.status.t > 1", timeout=TIMEOUT)
    badge = page.get_by_test_id("status-state")
    expect(badge).to_have_class("state running")
    banner = page.get_by_test_id("diverged-banner")
    # a gain change, then a 40 N push: fallen; "Undo my last change" takes the change back and resets
    page.get_by_test_id("param-k2-value").fill("0.002")
    page.get_by_test_id("param-k2-value").press("Enter")
    wait_config(page, "controller.stw.k2", 0.002)
    page.get_by_test_id("disturbance-force").fill("40")
    page.get_by_test_id("disturbance-button").click()
    expect(banner).to_be_visible(timeout=TIMEOUT)
    expect(banner).to_have_attribute("data-kind", "fallen")
    expect(page.get_by_test_id("banner-undo")).to_be_enabled()
    fallen_step = session_info(lab, sid)["step"]
    page.get_by_test_id("banner-undo").click()
    expect(banner).to_be_hidden(timeout=TIMEOUT)
    info = session_info(lab, sid)
    assert info["config"]["controller.stw.k2"] == _testbed_set()["controller.stw.k2"] and not info["fallen"]
    # back to t = 0: the fallen run ended there, stored whole (running on: the wait below)
    first = reset_runs(lab, sid, 1)
    assert len(first) == 1 and next(iter(first.values()))["steps"] >= fallen_step, first
    page.wait_for_function("window.iwipLab.status.t > 1.5 && window.iwipLab.status.t < 60", timeout=TIMEOUT)
    page.get_by_test_id("disturbance-force").fill("40")  # the reset showed the preset's 8 N again
    page.get_by_test_id("disturbance-button").click()
    expect(banner).to_be_visible(timeout=TIMEOUT)
    expect(banner).to_have_attribute("data-kind", "fallen", timeout=TIMEOUT)
    expect(banner).to_contain_text("has fallen")
    expect(badge).to_have_class("state fallen")
    info = session_info(lab, sid)
    assert info["fallen"] is True and info["state"] == "running"  # down, not diverged
    for action in ("banner-reset-preset", "banner-reset", "banner-undo"):
        expect(page.get_by_test_id(action)).to_be_visible()
    shot(page, "behave-fallen")
    fallen_step = info["step"]
    page.get_by_test_id("banner-reset-preset").click()
    expect(banner).to_be_hidden(timeout=TIMEOUT)
    info = session_info(lab, sid)
    assert info["fallen"] is False and info["state"] == "running"
    # back to t = 0: the second fallen run ended there, stored whole
    second = {k: r for k, r in reset_runs(lab, sid, 2).items() if k not in first}
    assert len(second) == 1 and next(iter(second.values()))["steps"] >= fallen_step, second

    none = new_session(lab, preset="sim-s1-case1", controller="none", start=True, speed=2.0)
    page.goto(url(lab, none))
    expect(page.get_by_test_id("diverged-banner")).to_have_attribute("data-kind", "fallen", timeout=TIMEOUT)
    expect(page.get_by_test_id("status-state")).to_have_class("state fallen")
    assert [e for e in console.errors if "pageerror" in e] == []


def test_gains_reset_to_the_preset_undo_redo_and_one_patch_per_edit(lab: LabServer, open_page: Any) -> None:
    tb = _testbed_set()
    sid = new_session(lab, preset="exp1-stw", reading="lab-choices", start=True)
    page, console = open_page(url(lab, sid))
    patches: list[str] = []
    page.on("request", lambda r: patches.append(r.post_data or "") if r.method == "PATCH" else None)
    field = page.get_by_test_id("param-k1-value")
    field.fill("5")
    field.press("Enter")
    wait_config(page, "controller.stw.k1", 5.0)
    field.blur()  # the change event that follows Enter is the same edit
    page.wait_for_timeout(300)
    assert patches == ['{"controller.stw.k1":5}'], patches
    assert server_config(lab, sid, "controller.stw.k1") == 5.0

    # ↺ goes to the preset's value (1.6 on exp1-stw), not the schema's default
    page.get_by_test_id("param-k1-reset").click()
    wait_config(page, "controller.stw.k1", tb["controller.stw.k1"])
    expect(field).to_have_value("1.6")
    # undo: back to 5; redo: 1.6 again; Ctrl+Z undoes too
    page.get_by_test_id("gains-undo").click()
    wait_config(page, "controller.stw.k1", 5.0)
    page.get_by_test_id("gains-redo").click()
    wait_config(page, "controller.stw.k1", 1.6)
    page.locator("body").click(position={"x": 5, "y": 300})
    page.keyboard.press("Control+z")
    wait_config(page, "controller.stw.k1", 5.0)
    assert server_config(lab, sid, "controller.stw.k1") == 5.0

    # reset all to the preset: every gain of the panel at once, in one request
    page.get_by_test_id("param-k2-value").fill("0.5")
    page.get_by_test_id("param-k2-value").press("Enter")
    wait_config(page, "controller.stw.k2", 0.5)
    n = len(patches)
    page.get_by_test_id("gains-reset-all").click()
    wait_config(page, "controller.stw.k2", tb["controller.stw.k2"])
    wait_config(page, "controller.stw.k1", tb["controller.stw.k1"])
    assert len(patches) == n + 1
    cfg = session_info(lab, sid)["config"]
    assert (cfg["controller.stw.k1"], cfg["controller.stw.k2"]) == (1.6, tb["controller.stw.k2"])
    page.get_by_test_id("gains-undo").click()  # one undo takes the whole reset back
    wait_config(page, "controller.stw.k2", 0.5)
    wait_config(page, "controller.stw.k1", 5.0)
    assert [e for e in console.errors if "pageerror" in e] == []


def test_controller_switch_loads_the_scenarios_gains_and_runs_after_a_divergence(
    lab: LabServer, open_page: Any
) -> None:
    tb = _testbed_set()
    sid = new_session(lab, preset="exp1-stw", reading="lab-choices", start=True)
    page, console = open_page(url(lab, sid))
    note = page.get_by_test_id("gains-origin")
    page.get_by_test_id("controller-select").select_option("lqr")
    expect(note).to_have_attribute("data-origin", "untuned", timeout=TIMEOUT)
    expect(note).to_contain_text("untuned defaults")
    page.get_by_test_id("controller-select").select_option("astw")
    wait_config(page, "controller.name", "astw")
    for key in ("controller.astw.km", "controller.astw.mu", "controller.astw.eps"):
        assert server_config(lab, sid, key) == tb[key]
    expect(note).not_to_have_attribute("data-origin", "untuned")

    # after a divergence, a switch resets and runs (plots fill again)
    with lab.client() as client:
        r = client.patch(f"/api/sessions/{sid}/params", json={"controller.name": "none", "sim.theta1_limit": 0.3})
        assert r.status_code == 200
    page.wait_for_function("window.iwipLab.status.state === 'diverged'", timeout=TIMEOUT)
    page.get_by_test_id("controller-select").select_option("stw")
    page.wait_for_function(
        "window.iwipLab.status.state === 'running' && window.iwipLab.ring.length > 20", timeout=TIMEOUT
    )
    assert server_config(lab, sid, "controller.stw.k1") == tb["controller.stw.k1"]
    assert [e for e in console.errors if "pageerror" in e] == []


def test_import_a_replay_document_and_pick_a_variant(lab: LabServer, open_page: Any, tmp_path: Path) -> None:
    src = new_session(lab, preset="exp2-astw")
    with lab.client() as client:
        client.post(f"/api/sessions/{src}/control", json={"action": "step", "steps": 150})
        client.patch(f"/api/sessions/{src}/params", json={"controller.astw.mu": 0.2})
        client.post(f"/api/sessions/{src}/disturbance", json={"force": 12.0})
        client.post(f"/api/sessions/{src}/control", json={"action": "step", "steps": 150})
        doc = client.get(f"/api/sessions/{src}/config").json()
        original = client.get(f"/api/sessions/{src}/export.csv").text
        bundle = client.get(f"/api/sessions/{src}/bundle.zip")
    zf = zipfile.ZipFile(io.BytesIO(bundle.content))
    assert json.loads(zf.read("replay.json")) == doc and zf.read("run.csv").decode() == original

    sid = new_session(lab, preset="sim-s1-case1", reading="lab-choices", speed=10.0)
    page, console = open_page(url(lab, sid))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**doc, "events": [{**doc["events"][0], "changes": {"controller.astw.muu": 1}}]}))
    page.get_by_test_id("import-file").set_input_files(str(bad))
    msg = page.get_by_test_id("import-message")
    expect(msg).to_contain_text("replay.events[0].changes.controller.astw.muu", timeout=TIMEOUT)
    good = tmp_path / "run.json"
    good.write_text(json.dumps(doc))
    page.get_by_test_id("import-file").set_input_files(str(good))
    expect(msg).to_contain_text("running the replay of 300 steps with 2 changes", timeout=TIMEOUT)
    page.wait_for_function(f"window.iwipLab.status.step > {doc['steps']}", timeout=TIMEOUT)
    with lab.client() as client:
        t1 = (doc["steps"] - 0.5) * 0.006
        again = client.get(f"/api/sessions/{sid}/export.csv", params={"t1": t1}).text
    assert again == original  # the imported run repeats the original, byte for byte

    # a preset file: saved among the user's presets (never the repository's) and run
    toml = tmp_path / "browser-import.toml"
    toml.write_text(
        'title = "imported"\nextends = "_sim-astw"\n[set]\n"controller.astw.gamma1" = 40.0\n'
        '[source]\n"controller.astw.gamma1" = "assumption: a browser test"\n'
    )
    page.get_by_test_id("import-file").set_input_files(str(toml))
    expect(msg).to_contain_text("running the preset browser-import (saved as your private preset", timeout=TIMEOUT)
    wait_config(page, "controller.astw.gamma1", 40.0)
    (saved,) = (Path(os.environ["IWIP_DATA_DIR"]) / "presets").glob("browser-import.*.toml")  # its key added
    text = saved.read_text()
    assert text.startswith("# iwip-lab import; owner ") and text.endswith(toml.read_text())
    assert not list(presets_dir().glob("browser-import*"))  # never the repository's
    expect(msg).to_contain_text(saved.stem)
    expect(page.get_by_test_id("preset-select")).to_have_value(saved.stem)
    saved.unlink()

    # the preset's variants: the paper's sweep points
    page.get_by_test_id("preset-select").select_option("sim-s1-case1")
    variants = tomllib.loads((presets_dir() / "sim-s1-case1.toml").read_text())["variants"]
    page.wait_for_function("document.querySelectorAll('[data-testid=variant-select] option').length === 5")
    page.get_by_test_id("variant-select").select_option("2")
    for key, value in variants[2]["set"].items():
        wait_config(page, key, value)
    assert session_info(lab, sid)["variant"] == 2
    assert [e for e in console.errors if "pageerror" in e] == []


def test_the_badge_says_when_the_server_is_down(lab: LabServer, open_page: Any) -> None:
    """The stream's WebSocket is cut and every reconnection refused (the server is gone, as the
    page sees it): the badge says so, not only the dot; once it answers again, the badge is back."""
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    down = {"now": False}
    sockets: list[Any] = []
    page, _console = open_page(url(lab, sid), wait_ready=False)

    def route(ws: Any) -> None:
        if down["now"]:
            ws.close(code=1011, reason="server down")
            return
        ws.connect_to_server()
        sockets.append(ws)

    page.route_web_socket(re.compile(r"/stream"), route)
    page.reload()
    page.wait_for_selector("body[data-ready='1']", timeout=TIMEOUT)
    badge = page.get_by_test_id("status-state")
    expect(badge).to_have_class("state running", timeout=TIMEOUT)
    down["now"] = True
    for ws in sockets:
        ws.close(code=1011, reason="server down")
    expect(badge).to_have_text("server unreachable", timeout=TIMEOUT)
    expect(badge).to_have_class("state offline")
    expect(page.get_by_test_id("run-start")).to_be_disabled()
    down["now"] = False  # it answers again: the next reconnection brings the state back
    expect(badge).to_have_class("state running", timeout=TIMEOUT)
