"""The Acrobot in the page (issue 27), in Debian's Chromium, as test_systems_page.py the TORA:
chosen in the system menu it loads acrobot-spong, the 3D view draws its links, its stability
panel gives its linear analysis (local only: the saddle's poles), a push by the button shows in
the CSV's push_force, the CSV has t, q1, q1_dot, q2, q2_dot, tau in rad, a mouse drag on its
first link pushes it, and after a push that topples it the panel says the analysis does not apply."""

from __future__ import annotations

from typing import Any

import numpy as np
from playwright import sync_api as playwright_sync

from .conftest import SHOTS, LabServer, body_pixels, new_session
from .test_lab import url, wait_body, wait_server
from .test_systems_page import run_push_export

ACROBOT_HEAD = ["t [s]", "q1 [rad]", "q1_dot [rad/s]", "q2 [rad]", "q2_dot [rad/s]", "tau [N m]"]
TOPPLE = 300.0  # N by the button: acrobot-spong's ASTW, local only, lets go (headless: diverged 2.3 s after)


def _drag_first_link(lab: LabServer, page: Any, sid: str, shot_path: Any) -> list[float]:
    """Grab the first link (the blue in ``shot_path``) in the 3D view, drag it 72 px to the right
    and let go; returns the held forces (N) of the drag's push events, the release's 0 last."""
    pts = body_pixels(shot_path)
    box = page.get_by_test_id("viewer-3d").bounding_box()
    upper = pts[pts[:, 1] <= np.percentile(pts[:, 1], 30)]  # the link's upper part
    gx, gy = np.median(upper, axis=0)
    x0, y0 = box["x"] + float(gx), box["y"] + float(gy)
    page.mouse.move(x0, y0)
    page.mouse.down()
    for i in range(1, 5):
        page.mouse.move(x0 + 6 * i, y0)
        page.wait_for_timeout(40)
    page.wait_for_timeout(200)  # hold
    page.mouse.up()

    def held(info: dict[str, Any]) -> list[float]:
        with lab.client() as client:
            doc = client.get(f"/api/sessions/{sid}/config").json()
        return [e["changes"]["perturb.force"] for e in doc["events"] if "perturb.force" in e["changes"]]

    return held(wait_server(lab, sid, lambda i: 0.0 in held(i)[1:], timeout=20))


def test_the_acrobot_chosen_is_analysed_pushed_exported_and_toppled(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1", reading="lab-choices", params={"init.theta1": 0.0})
    page, console = open_page(url(lab, sid, view3d=True))
    iwip_shot = wait_body(page, "acrobot-iwip")
    page.get_by_test_id("system-select").select_option("acrobot")
    info = wait_server(lab, sid, lambda i: i["preset"] == "acrobot-spong")
    assert info["config"]["system.name"] == "acrobot"
    # the 3D view draws the first link (the IWIP's body blue), 1 m long: another picture
    acrobot_shot = wait_body(page, "acrobot-links", min_pixels=100)
    assert body_pixels(acrobot_shot).shape[0] != body_pixels(iwip_shot).shape[0]

    # the stability panel: the Acrobot's, its open loop the saddle's +-2.24 and +-6.10 1/s, local only
    panel = page.get_by_test_id("analysis-panel")
    playwright_sync.expect(panel).to_have_attribute("data-state", "stable")
    # (waited for: "stable" may still be the IWIP's panel until the Acrobot's answer comes)
    playwright_sync.expect(page.get_by_test_id("analysis-system")).to_have_attribute("data-system", "acrobot")
    open_loop = page.get_by_test_id("analysis-system-open-loop").inner_text()
    assert "2.24" in open_loop and "6.101" in open_loop, open_loop
    assert "-20" in page.get_by_test_id("analysis-system-reaching-pole").inner_text()  # -1/alpha1, alpha1 = 0.05 s
    assert "saddle" in page.get_by_test_id("analysis-system-limits").text_content()
    assert page.get_by_test_id("analysis-system-margin").is_hidden()  # the margin is the TORA's
    assert page.get_by_test_id("analysis-system-s-plane").get_attribute("data-ticks")  # ticks as the IWIP's
    panel.screenshot(path=str(SHOTS / "acrobot-analysis.png"))

    rows, push, first = run_push_export(lab, page, sid, 3.0)
    assert rows[0][:6] == ACROBOT_HEAD, rows[0]
    # the button's force, N, on the first link: the push's smooth pulse peaks at it (sampled at 1 ms)
    assert push[:first].max() == 0.0 and 0.99 * 3.0 < push[first:].max() <= 3.0
    q1 = np.array([float(r[1]) for r in rows[1:]])
    assert abs(q1[0] - 0.05) < 1e-12  # acrobot-spong's init.q1: the first link 0.05 rad off

    page.get_by_test_id("run-start").click()
    wait_server(lab, sid, lambda i: i["state"] == "running")
    held = _drag_first_link(lab, page, sid, acrobot_shot)
    assert held[-1] == 0.0 and max(held) > 0.0, held  # to the right: a positive push, released to 0
    page.get_by_test_id("disturbance-force").fill(f"{TOPPLE:g}")  # (after the run's start: it shows the config's)
    page.get_by_test_id("disturbance-button").click()
    wait_server(lab, sid, lambda i: i["state"] == "diverged" or bool(i.get("fallen")), timeout=60)
    playwright_sync.expect(panel).to_have_attribute("data-state", "not-applicable")
    assert page.get_by_test_id("analysis-summary").inner_text().startswith("Does not apply")
    panel.screenshot(path=str(SHOTS / "acrobot-analysis-toppled.png"))
    viser_drag_note = "Unable to preventDefault inside passive event listener invocation."  # as test_perturb.py
    assert [e for e in console.errors if viser_drag_note not in e] == []
