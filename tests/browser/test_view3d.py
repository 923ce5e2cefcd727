"""The 3D view in Debian's Chromium (issue 11, item 4): viser's panel and toast hidden, keys
pressed in the 3D view reach the page, the camera re-framed when a preset changes the
testbed's size, and a first load under 1.5 MB with the plot window backfilled. Pages are
1440x900, as in ``iwip-lab bench --web``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from bench.web import FIRST_LOAD_TARGET, VIEWPORT, load_counted, wait_3d
from sim_core.io.logcsv import column_names

from .conftest import RETURNING_VISITOR, LabServer, body_pixels, new_session, session_info, shot

# Visible leaves of the frame's document that belong to viser's panel or its notices.
VISER_UI_SHOWN = """() => {
  const texts = ["Save Canvas", "Dev Settings", "Scene tree", "Software WebGL", "IWIP Lab"];
  const shown = [];
  for (const el of document.body.querySelectorAll("*")) {
    if (el.children.length || !el.checkVisibility()) continue;
    const r = el.getBoundingClientRect();
    if (r.width <= 0 || r.height <= 0) continue;
    const text = el.tagName === "INPUT" ? String(el.value) : el.textContent || "";
    if (texts.some((t) => text.includes(t)) || text.startsWith("ws://")) shown.push(text.trim().slice(0, 60));
  }
  return shown;
}"""
# The frame's canvas under its four corners and its top middle (nothing drawn over the scene).
CANVAS_EVERYWHERE = """() => [[0.02, 0.02], [0.98, 0.02], [0.02, 0.98], [0.98, 0.98], [0.5, 0.05]].every(
  ([x, y]) => document.elementFromPoint(x * innerWidth, y * innerHeight)?.tagName === "CANVAS")"""
DROP_FRAME_STYLE = "() => document.head.querySelector('style').remove()"  # the lab's, first in <head>


def frame_of(page: Any) -> Any:
    """The 3D view's frame of a lab page."""
    handle = page.get_by_test_id("viewer-3d").element_handle()
    return handle.content_frame()


def test_viser_s_panel_and_toast_are_hidden_and_keys_reach_the_page(lab: LabServer, open_page: Any) -> None:
    """In the page's 3D view (viser's narrow layout) and with its frame as large as a 1440x900
    window (viser's docked layout) only the scene shows; after a click in the 3D view (the
    focus in its frame) space pauses and resumes and d pushes, as when the page has the focus.
    Without the lab's frame style the same check finds viser's notice and panel bar."""
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    page, console = open_page(f"{lab.base}/?session={sid}", viewport=(VIEWPORT["width"], VIEWPORT["height"]))
    wait_3d(page)
    frame = frame_of(page)
    page.wait_for_timeout(1000)  # viser shows its notice once connected
    assert frame.evaluate(VISER_UI_SHOWN) == []
    assert frame.evaluate(CANVAS_EVERYWHERE)
    shot(page, "view3d-panel-hidden", "viewer-3d")

    page.frame_locator("[data-testid=viewer-3d]").locator("canvas[data-engine]").click(position={"x": 30, "y": 30})
    assert page.evaluate("document.activeElement === document.querySelector('[data-testid=viewer-3d]')")
    assert frame.evaluate("document.hasFocus()")
    page.keyboard.press(" ")
    wait_info(lab, sid, lambda i: i["state"] == "paused")
    page.keyboard.press(" ")
    wait_info(lab, sid, lambda i: i["state"] == "running")
    page.keyboard.press("d")
    wait_info(lab, sid, lambda i: i["config"]["push.t"] not in ("inf", None))

    # the frame as large as a desktop window: viser docks its panel (a bar when minimized)
    page.get_by_test_id("viewer-3d").evaluate(
        "(f) => { f.style.cssText = 'position: fixed; left: 0; top: 0; width: 1440px; height: 900px; z-index: 99'; }"
    )
    frame.wait_for_function("() => innerWidth >= 1400 && innerHeight >= 860")  # less its border
    page.wait_for_timeout(500)
    assert frame.evaluate(VISER_UI_SHOWN) == []
    assert frame.evaluate(CANVAS_EVERYWHERE)
    frame.evaluate(DROP_FRAME_STYLE)
    shown = frame.evaluate(VISER_UI_SHOWN)
    assert any("Software WebGL" in t for t in shown) and any("IWIP Lab" in t for t in shown), shown
    assert console.errors == []


def wait_info(lab: LabServer, session: str, cond: Any, timeout: float = 30.0) -> dict[str, Any]:
    """Poll GET /api/sessions/{id} until ``cond(info)``."""
    deadline = time.monotonic() + timeout
    while True:
        info = session_info(lab, session)
        if cond(info):
            return info
        assert time.monotonic() < deadline, f"condition never held: {str(info)[:300]}"
        time.sleep(0.05)


def marked_pixels(png: Path) -> np.ndarray:
    """(x, y) px of the pendulum's blue body and the swinging mass's red bob in a screenshot."""
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(np.int32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    red = (r > 120) & (g < 0.45 * r) & (b < 0.45 * r)
    ys, xs = np.nonzero(red)
    return np.concatenate([body_pixels(png), np.stack([xs, ys], axis=1)])


def drawn_box(page: Any, name: str, timeout: float = 30.0, min_pixels: int = 60) -> np.ndarray:
    """(x0, y0, x1, y1) px around the body and the bob in the 3D view, once it has been the
    same twice: how large the testbed is drawn."""
    deadline = time.monotonic() + timeout
    last = None
    while True:
        path: Path = shot(page, name, "viewer-3d")
        pts = marked_pixels(path)
        if pts.shape[0] >= min_pixels:
            box = np.array([*np.percentile(pts, 1, axis=0), *np.percentile(pts, 99, axis=0)])
            if last is not None and np.abs(box - last).max() < 2.0:
                return box
            last = box
        assert time.monotonic() < deadline, f"no steady pendulum in the 3D view (see {path})"
        page.wait_for_timeout(400)


def test_the_camera_is_re_framed_when_the_preset_changes_the_size(lab: LabServer, open_page: Any) -> None:
    """A page on a simulation preset switched to the (smaller) testbed's shows the testbed as
    the same page loaded afresh does; kept at the simulation's camera it would look smaller."""
    sid = new_session(lab, preset="sim-s1-case1", reading="lab-choices")  # paused at t = 0
    with lab.client() as client:
        sim_camera = client.get(f"/viser/{sid}/", follow_redirects=False).headers["location"].split("?")[1]
    page, console = open_page(f"{lab.base}/?session={sid}", viewport=(VIEWPORT["width"], VIEWPORT["height"]))
    drawn_box(page, "view3d-sim")
    page.get_by_test_id("preset-select").select_option("exp1-astw")
    wait_info(lab, sid, lambda i: i["config"]["plant.L1"] == 0.18)
    switched = drawn_box(page, "view3d-testbed-switched")
    page.reload()
    fresh = drawn_box(page, "view3d-testbed-fresh")
    assert np.abs(switched - fresh).max() < 0.04 * VIEWPORT["height"], f"switched {switched} vs fresh {fresh}"

    # the counterfactual: the testbed seen from the simulation's camera is clearly smaller
    page.get_by_test_id("viewer-3d").evaluate("(f, q) => { f.src = f.src.split('?')[0] + '?' + q; }", sim_camera)
    page.wait_for_timeout(1500)
    stale = drawn_box(page, "view3d-testbed-sim-camera", min_pixels=30)
    assert stale[3] - stale[1] < 0.85 * (fresh[3] - fresh[1]), f"from the simulation's camera {stale} vs framed {fresh}"
    assert np.abs(switched - fresh).max() < 0.3 * np.abs(stale - fresh).max()  # the check tells them apart
    assert console.errors == []


def test_first_load_is_small_and_backfills_the_plot_window(lab: LabServer, browser: Any) -> None:
    """A fresh page with the 3D view on a 25 s run transfers under 1.5 MB over HTTP, and its
    plots hold the window's 20 s of past: true rows of the log (as in the CSV export)."""
    sid = new_session(lab, preset="sim-s1-case1")
    with lab.client() as client:
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 25_000}).status_code == 200
        csv = client.get(f"/api/sessions/{sid}/export.csv", params={"t0": 4.0, "t1": 25.0}).text.splitlines()
    ctx = browser.new_context(viewport=VIEWPORT)
    ctx.add_init_script(RETURNING_VISITOR)
    try:
        ctx.add_cookies([lab.browser_cookie()])
        page = ctx.new_page()
        load = load_counted(page, lab, sid)
        assert load["bytes"] < FIRST_LOAD_TARGET, load
        window = float(page.locator("#window").input_value())
        t_first, t_last, n = page.evaluate(
            "() => { const r = window.iwipLab.ring; return [r.at('t', 0), r.last('t'), r.length]; }"
        )
        assert t_last == pytest.approx(24.999) and abs(t_first - (25.0 - window)) < 0.02 and 500 < n <= 4001
        names = column_names(csv[0])
        by_t = {round(float(line.split(",")[0]), 6): line.split(",") for line in csv[1:]}
        for i in (0, n // 3, n - 1):
            got = page.evaluate(
                "(i) => { const r = window.iwipLab.ring; return [r.at('t', i), r.at('theta1', i), r.at('tau', i)]; }", i
            )
            row = by_t[round(got[0], 6)]  # the CSV writes 10 significant digits
            want = [float(row[names.index(c)]) for c in ("t", "theta1", "tau")]
            assert got == pytest.approx(want, rel=1e-9, abs=1e-12)
    finally:
        ctx.close()
