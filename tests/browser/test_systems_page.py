"""The TORA in the page (issue 27), in Debian's Chromium: chosen in the system menu it loads
tora-rtac, the plots name its coordinates (x in m, theta), the 3D view draws its cart, a push
by the button shows in the log's push_force, and the page's CSV has t, q1, q1_dot, q2, q2_dot, tau;
its stability panel is the TORA's; its compare panel and runs drawer name the cart's x in m.
:func:`run_push_export` is the Acrobot's test's too."""

from __future__ import annotations

import csv
import io
from typing import Any

import numpy as np
from playwright import sync_api as playwright_sync

from .conftest import SHOTS, LabServer, body_pixels, new_session, open_tool
from .test_compare import PICK, pick_controllers, run_compare
from .test_lab import url, wait_body, wait_server
from .test_small_items import stored_run

TORA_HEAD = ["t [s]", "q1 [m]", "q1_dot [m/s]", "q2 [rad]", "q2_dot [rad/s]", "tau [N m]"]


def _pushes(lab: LabServer, sid: str) -> list[dict[str, Any]]:
    with lab.client() as client:
        doc = client.get(f"/api/sessions/{sid}/config").json()
    return [e for e in doc["events"] if e["kind"] == "push"]


def run_push_export(lab: LabServer, page: Any, sid: str, force: float) -> tuple[list[list[str]], np.ndarray, int]:
    """In ``page`` (session ``sid``): run, push by the button with ``force`` N, pause and export
    the CSV; returns its rows (the header first, one row a step), its push_force column (N) and
    the push's step."""
    page.get_by_test_id("run-start").click()
    wait_server(lab, sid, lambda i: i["state"] == "running" and i["t"] > 0.3)
    page.get_by_test_id("disturbance-force").fill(f"{force:g}")
    page.get_by_test_id("disturbance-button").click()
    wait_server(lab, sid, lambda i: bool(_pushes(lab, sid)) and i["t"] > _pushes(lab, sid)[0]["t"] + 0.2)
    page.get_by_test_id("run-pause").click()
    info = wait_server(lab, sid, lambda i: i["state"] == "paused")
    with page.expect_download() as dl:
        page.get_by_test_id("export-csv").click()
    rows = list(csv.reader(io.StringIO(dl.value.path().read_text())))
    assert len(rows) - 1 == info["step"]
    push = np.array([float(r[rows[0].index("push_force [N]")]) for r in rows[1:]])
    return rows, push, int(_pushes(lab, sid)[0]["step"])


def test_the_tora_chosen_runs_is_pushed_named_and_exported(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1", reading="lab-choices", params={"init.theta1": 0.0})
    page, console = open_page(url(lab, sid, view3d=True))
    iwip_shot = wait_body(page, "systems-iwip")
    assert "θ1" in page.get_by_test_id("plot-theta1").locator(".plot-title").inner_text()
    page.get_by_test_id("system-select").select_option("tora")
    info = wait_server(lab, sid, lambda i: i["preset"] == "tora-rtac")
    assert info["config"]["system.name"] == "tora"
    # the plots name the TORA's coordinates and their units
    title = page.get_by_test_id("plot-theta1").locator(".plot-title")
    title.filter(has_text="x").wait_for()
    assert title.inner_text().endswith("(m)") and "θ1" not in title.inner_text()
    assert page.get_by_test_id("plot-wheel").locator(".plot-title").inner_text() == "theta rate (rad/s)"
    assert page.get_by_test_id("plot-theta1-dot").locator(".plot-title").inner_text().endswith("(m/s)")
    # the 3D view draws the cart (the IWIP's body blue) where the pendulum was: another picture
    tora_shot = wait_body(page, "systems-tora", min_pixels=100)
    assert body_pixels(tora_shot).shape[0] != body_pixels(iwip_shot).shape[0]

    # the stability panel: the TORA's linear analysis, its margin alpha1/c = 0.02 s / 10 s/(kg m)
    panel = page.get_by_test_id("analysis-panel")
    playwright_sync.expect(panel).to_have_attribute("data-state", "stable")
    assert page.get_by_test_id("analysis-system-margin").get_attribute("data-value") == "0.002"
    assert "0.002 kg m" in page.get_by_test_id("analysis-system-margin").inner_text()
    assert page.get_by_test_id("analysis-iwip").is_hidden()
    panel.screenshot(path=str(SHOTS / "tora-analysis.png"))

    rows, push, first = run_push_export(lab, page, sid, 3.0)
    assert rows[0][:6] == TORA_HEAD, rows[0]
    # the button's force, N, on the cart: the push's smooth pulse peaks at it (sampled at 1 ms)
    assert push[:first].max() == 0.0 and 0.99 * 3.0 < push[first:].max() <= 3.0
    cart = np.array([float(r[1]) for r in rows[1:]])
    assert abs(cart[0] - 0.02) < 1e-12  # tora-rtac's init.q1: the cart 2 cm out
    assert console.errors == []


def test_the_tora_s_compare_panel_and_runs_drawer_name_its_cart_in_m(lab: LabServer, open_page: Any) -> None:
    """The issue: on the TORA q1 is the cart's position x in m, so its ISE (51) is in m^2 s; the
    scope's A|B read-out, the compare panel and the runs drawer say so (GET /api/systems' and the answer's units), not θ1 in rad."""
    sid = new_session(lab, preset="tora-rtac")
    run = stored_run(lab, sid)
    assert run["system"] == "tora"
    page, console = open_page(url(lab, sid))
    # the scope's A|B read-out: Δx in m, its rate in m/s (the plots' names: system_names.js)
    page.get_by_test_id("plot-theta1").locator(".plot-title").filter(has_text="x").wait_for()
    page.get_by_test_id("scope-measure-toggle-theta1").click()
    readout = page.get_by_test_id("scope-measure-theta1").inner_text()
    assert "Δx " in readout and readout.endswith(" m") and "rad" not in readout, readout
    assert page.get_by_test_id("scope-measure-theta1-dot").inner_text().endswith(" m/s")
    page.get_by_test_id("scope-measure-toggle-theta1").click()
    pick_controllers(page, PICK)
    title = page.get_by_test_id("compare-panel").locator(".compare-plots h3").first  # q1's plot
    assert title.inner_text() == "x [m]"  # before a comparison: the session's system
    run_compare(page)
    assert title.inner_text() == "x [m]"  # the answer's system
    heads = page.get_by_test_id("compare-metrics").locator("th")
    titles = [heads.nth(i).get_attribute("title") for i in range(heads.count())]
    assert "ISE [m² s]" in titles and "IAE [m s]" in titles, titles
    assert not any("rad" in str(t) for t in titles), titles
    assert "θ1" not in page.get_by_test_id("compare-panel").inner_text()

    open_tool(page, "runs")
    page.get_by_test_id(f"runs-select-{run['id']}").check()
    page.get_by_test_id("runs-compare").click()
    assert page.get_by_test_id("runs-metric-ise").locator("th").get_attribute("title") == "m² s"
    peak = page.get_by_test_id("runs-metric-max_abs_theta1").locator("th")
    assert (peak.inner_text(), peak.get_attribute("title")) == ("max |x|", "m")
    assert console.errors == []
