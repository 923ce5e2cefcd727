"""The standalone recording (issue 10 item 7) in Debian's Chromium, opened from file:// with
every network request refused: the 3D view and the plots play the run back, and the slider
shows the run's own values at the chosen time (checked against a replay of the run's
configuration, which is the same run to the last bit)."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Route

from server.view3d.geometry import Geometry, torque_arc
from server.view3d.motion import PHI_RAISED, SceneInput, still_pose
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import replay

from .conftest import SHOTS, LabServer, body_angle, new_session
from .test_lab import wait_server


def test_recording_plays_offline_from_file_and_shows_the_run_at_the_slider_s_time(
    lab: LabServer, browser: Any, tmp_path: Path
) -> None:
    sid = new_session(lab, preset="sim-s1-case1", reading="lab-choices", start=True)  # theta1(0) = pi/2: swings up
    wait_server(lab, sid, lambda i: i["t"] > 4.0, timeout=30)
    with lab.client() as client:
        assert client.post(f"/api/sessions/{sid}/disturbance", json={"force": 6.0}).status_code == 200
        wait_server(lab, sid, lambda i: i["t"] > 5.0, timeout=30)
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "pause"}).status_code == 200
        wait_server(lab, sid, lambda i: i["state"] == "paused")
        rec = client.get(f"/api/sessions/{sid}/recording.html")
        doc = client.get(f"/api/sessions/{sid}/config").json()
    assert rec.status_code == 200 and "attachment" in rec.headers["content-disposition"]
    html = rec.text
    assert "http://" not in html.split("<script>window.IWIP_RECORDING", 1)[0].replace("http://www.w3.org", "")
    path = tmp_path / "recording.html"
    path.write_text(html, encoding="utf-8")
    rows = replay(doc).log  # the run exactly (the replay of its configuration is the same run)

    ctx = browser.new_context(viewport={"width": 1300, "height": 900}, offline=True)
    requests: list[str] = []

    def refuse(route: Route) -> None:
        requests.append(route.request.url)
        route.abort()

    ctx.route(re.compile(r"^(https?|wss?)://"), refuse)
    try:
        page = ctx.new_page()
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(path.as_uri())
        page.wait_for_function("window.iwipRecording && window.iwipRecording.n > 0", timeout=10_000)
        n, duration = page.evaluate("[window.iwipRecording.n, window.iwipRecording.duration]")
        assert 2 <= n <= 20_000 and abs(duration - rows[-1, Lo.L_T]) < 1e-9
        assert page.locator("[data-testid=rec-plots] canvas").count() >= 3  # uPlot ran (inlined)
        shots = []
        for t in (0.0, 4.5):
            page.evaluate(f"window.iwipRecording.setTime({t})")
            st = page.evaluate("window.iwipRecording.state()")
            k = int(np.searchsorted(rows[:, Lo.L_T], st["t"] - 1e-12))
            assert abs(rows[k, Lo.L_T] - st["t"]) < 1e-12 and st["t"] <= t + 1e-9
            assert st["theta1"] == rows[k, Lo.L_TH1]  # the run's own value at that time, exactly
            assert abs(float(page.get_by_test_id("rec-theta1").inner_text()) - rows[k, Lo.L_TH1]) < 1e-5
            SHOTS.mkdir(parents=True, exist_ok=True)
            shot = SHOTS / f"recording-t{t:g}.png"
            page.get_by_test_id("rec-view").screenshot(path=str(shot))
            shots.append(body_angle(shot))
        lying, standing = shots
        assert min(lying, 180 - lying) < 35 and abs(standing - 90) < 25, shots  # pi/2 at t = 0, up at 4.5 s
        check_the_gantry_mass_and_torque_arc(page, rows, Geometry.from_config(doc["config"]), SHOTS)
        # the slider and play move the same time
        page.get_by_test_id("rec-slider").fill("0")
        page.get_by_test_id("rec-speed").select_option("10")
        page.get_by_test_id("rec-play").click()
        page.wait_for_function("window.iwipRecording.state().t > 1.0", timeout=10_000)
        slider = int(page.get_by_test_id("rec-slider").input_value())
        assert slider == page.evaluate("window.iwipRecording.state().index") or slider > 0
        page.screenshot(path=str(SHOTS / "recording-page.png"))
        assert requests == [] and errors == []
    finally:
        ctx.close()


def _rgb(png: Path) -> np.ndarray:
    """The screenshot's pixels (rows x columns x RGB, ints)."""
    return np.asarray(Image.open(png).convert("RGB")).astype(int)


def check_the_gantry_mass_and_torque_arc(page: Any, rows: np.ndarray, geom: Geometry, shots: Path) -> None:
    """Issue 30 point 10: the recording's 3D draws the swinging mass on its gantry, posed as the live
    3D's still pose (against the body during the push, else raised), and the torque arc whose
    extent is the live 3D's (server/view3d/geometry.py's torque_arc) for the row's torque."""
    pushed = np.nonzero(rows[:, Lo.L_PUSH] != 0.0)[0]
    assert pushed.size, "no push in the run"
    for t in (4.5, float(rows[pushed[pushed.size // 2], Lo.L_T])):
        page.evaluate(f"window.iwipRecording.setTime({t})")
        st = page.evaluate("window.iwipRecording.state()")
        k = int(np.searchsorted(rows[:, Lo.L_T], st["t"] - 1e-12))
        tau, force = float(rows[k, Lo.L_TAU]), float(rows[k, Lo.L_PUSH])
        scene = SceneInput(t=st["t"], theta1=rows[k, Lo.L_TH1], theta2=0.0, theta2_dot=0.0, tau=tau, config={})
        pose = still_pose(replace(scene, push_force=force), geom)
        assert st["parts"]["phi"] == pytest.approx(pose.hammer_phi, abs=1e-9), (t, force)
        assert force != 0.0 or abs(st["parts"]["phi"]) == pytest.approx(PHI_RAISED)
        arc = torque_arc(tau, geom)
        tip = arc[0, 1] if arc.shape[0] == 1 else arc[-3, 1]  # the arc's last point, before the arrowhead
        extent = np.arctan2(tip[0], tip[2]) if np.any(tip) else 0.0
        assert st["parts"]["arc"] == pytest.approx(extent, abs=1e-5) and abs(extent) > 0.05, (t, tau)
        x, y = st["parts"]["mass"]
        assert 0 < x < 560 and 0 < y < 460, st["parts"]  # the mass in the view
        shot = shots / f"recording-parts-t{t:g}.png"
        page.get_by_test_id("rec-view").screenshot(path=str(shot))
        img = _rgb(shot)
        r, g, b = img[:, :, 0], img[:, :, 1], img[:, :, 2]
        steel = (np.abs(r - 173) < 40) & (np.abs(g - 181) < 40) & (np.abs(b - 189) < 40) & (b > r) & (r > 80)
        assert int(np.sum(steel[: img.shape[0] // 3])) > 100, "no gantry above the post"  # the post ends lower
        if force == 0.0:  # raised and held in view (against the body, the wheel in front hides it)
            assert int(np.sum((r > 90) & (g < 60) & (b < 60))) > 100, "no mass drawn"  # BOB, shaded
        assert int(np.sum((g > 120) & (r < 90) & (b < 110) & (g - r > 60))) > 30, "no torque arc drawn"
