"""Scope tools on the live plots (issue 10, item 2) and plots that read right (issue 11,
item 5), in Debian's Chromium: the live readout against an independent headless run, cursor
sync, drag-to-zoom and autoscale, the measurement cursors, event markers with their text on
hover, tick labels that keep their sign and first digit (read from the rendered ticks and
measured against their axis), NaN-safe ranges, a secondary axis only with data, the torque
drawn over the voltage, and a plot's PNG."""

from __future__ import annotations

import contextlib
import io
import json
import math
import time
from typing import Any

import numpy as np
from PIL import Image
from playwright.sync_api import TimeoutError as PlaywrightTimeout

from sim_core import Simulation, metrics, replay
from sim_core.config.presets import load_preset
from sim_core.config.readings import reading_overrides
from sim_core.engine import layout as Lo

from .conftest import LabServer, new_session, session_info
from .test_lab import url


def twin(info: dict[str, Any], steps: int, controller: str | None = None) -> np.ndarray:
    """The log of an independent headless run of the session's preset and reading."""
    preset, reading = info["preset"], info["reading"]
    cfg = {**load_preset(preset).overrides, **reading_overrides(reading, preset)}
    if controller:
        cfg["controller.name"] = controller
    sim = Simulation(cfg, preset=preset, reading=reading)
    sim.step(steps)
    return np.asarray(sim.log)


def row(log: np.ndarray, t: float) -> int:
    """The log's row at time ``t`` (s): the one logged nearest to it."""
    return int(np.argmin(np.abs(log[:, Lo.L["t"]] - t)))


def step(lab: LabServer, sid: str, steps: int) -> None:
    with lab.client() as client:
        r = client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": steps})
        assert r.status_code == 200, r.text


def over_box(page: Any, plot: str) -> dict[str, float]:
    box = page.get_by_test_id(f"plot-{plot}").locator(".u-over").bounding_box()
    assert box is not None
    return dict(box)


def plot_state(page: Any, plot: str) -> dict[str, Any]:
    return dict(
        page.evaluate(
            """(id) => { const p = window.iwipLab.plots.byId[id], u = p.u;
              return { x: [u.scales.x.min, u.scales.x.max], y: [u.scales.y.min, u.scales.y.max],
                       idx: u.cursor.idx, left: u.cursor.left, t: u.cursor.idx == null ? null : u.data[0][u.cursor.idx],
                       legend: [...u.root.querySelectorAll('.u-legend .u-series')].map((r) => r.querySelector('.u-value').textContent),
                       scales: Object.keys(u.scales), axes: u.axes.length, series: u.series.map((s) => s.label),
                       zoomed: p.box.classList.contains('zoomed') }; }""",
            plot,
        )
    )


def legend_value(state: dict[str, Any], i: int) -> float:
    """The number in the legend's row ``i`` (0: t) of a plot's state."""
    return float(state["legend"][i])


def test_readout_follows_the_pointer_on_every_plot_and_drag_zooms_time(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1")
    page, console = open_page(url(lab, sid))
    page.wait_for_function("window.iwipLab.stream && window.iwipLab.stream.columns.length > 0")
    page.get_by_test_id("plot-window").select_option("10")
    step(lab, sid, 3000)
    page.wait_for_function("window.iwipLab.ring.length >= 3000", timeout=15_000)
    info = session_info(lab, sid)
    log = twin(info, 3000)
    dt = float(info["config"]["sim.dt"])

    # the readout: values at the pointer are the samples of the run at that time
    box = over_box(page, "theta1")
    page.mouse.move(box["x"] + 0.12 * box["width"], box["y"] + box["height"] / 2)
    page.wait_for_function("window.iwipLab.plots.byId.theta1.u.cursor.idx != null")
    st = plot_state(page, "theta1")
    t = st["t"]
    assert 0.0 < t < 3.0
    assert abs(legend_value(st, 0) - t) < 1e-3  # the x readout
    want = log[row(log, t), Lo.L["theta1"]]
    theta1_row = st["series"].index("θ1")  # θ1 is drawn last, over its reference
    assert math.isclose(legend_value(st, theta1_row), want, rel_tol=2e-3, abs_tol=1e-6), (st["legend"], want)
    # uPlot's cursor sync: the tau plot reads out the same time, with the torque there
    tau = plot_state(page, "tau")
    assert tau["left"] is not None and abs(tau["t"] - t) < 2 * dt
    tau_label = next(i for i, s in enumerate(tau["series"]) if s and s.startswith("τ"))
    assert math.isclose(legend_value(tau, tau_label), log[row(log, tau["t"]), Lo.L["tau"]], rel_tol=2e-3, abs_tol=1e-6)

    # drag across a fifth of the theta1 plot: every plot shows that span of time
    x0, x1 = st["x"]
    assert [x0, x1] == [0, 10]
    fa, fb = 0.05, 0.25
    want_range = (x0 + fa * (x1 - x0), x0 + fb * (x1 - x0))
    y = box["y"] + box["height"] / 2
    page.mouse.move(box["x"] + fa * box["width"], y)
    page.mouse.down()
    page.mouse.move(box["x"] + 0.15 * box["width"], y + 2, steps=4)
    page.mouse.move(box["x"] + fb * box["width"], y + 2, steps=4)
    page.mouse.up()
    page.wait_for_function(  # drawn at the next animation frame
        "window.iwipLab.plots.zoom !== null && window.iwipLab.plots.list.every((p) => p.u.scales.x.min > 0)"
    )
    tol = 2 * (x1 - x0) / box["width"]  # two pixels
    for pid in ("theta1", "tau", "gains"):
        s = plot_state(page, pid)
        assert abs(s["x"][0] - want_range[0]) < tol and abs(s["x"][1] - want_range[1]) < tol, (pid, s["x"], want_range)
        assert s["zoomed"]
    assert page.get_by_test_id("scope-live").is_visible()
    # zoomed in, the plot is drawn from the span's samples at the plot's resolution, peaks kept
    lo, hi = plot_state(page, "theta1")["x"]
    span = (log[:, 0] >= lo) & (log[:, 0] <= hi)
    d = page.evaluate(
        "(() => { const p = window.iwipLab.plots.byId.theta1, i = p.u.series.findIndex((s) => s.label === 'θ1');"
        " return [Array.from(p.data[0]), Array.from(p.data[i])]; })()"
    )
    dx, dy = np.asarray(d[0]), np.asarray(d[1])
    assert dx[0] <= lo + dt and dx[-1] >= hi - dt
    th = log[:, Lo.L["theta1"]]
    # a bucket's min and max are drawn at its first and last sample's time (web/js/ring.js), so the
    # buckets at the span's edges reach a little beyond it, on both sides: 5 % of the span
    margin = 0.05 * (hi - lo)
    wide = (log[:, 0] >= lo - margin) & (log[:, 0] <= hi + margin)
    drawn = dy[(dx >= lo - margin) & (dx <= hi + margin)]
    assert th[wide].min() <= drawn.min() <= th[span].min() and th[span].max() <= drawn.max() <= th[wide].max()

    # the measurement cursors: click at two times, the readout gives their difference
    page.get_by_test_id("scope-measure-toggle-theta1").click()
    zx0, zx1 = plot_state(page, "theta1")["x"]
    box = over_box(page, "theta1")  # the zoomed ticks have other widths: the plot area moved
    y = box["y"] + box["height"] / 2
    for f in (0.2, 0.8):
        page.mouse.click(box["x"] + f * box["width"], y)
    m = page.evaluate("window.iwipLab.plots.byId.theta1.measurement()")
    assert abs(m["a"] - (zx0 + 0.2 * (zx1 - zx0))) < tol and abs(m["b"] - (zx0 + 0.8 * (zx1 - zx0))) < tol
    d_theta1 = log[row(log, m["b"]), Lo.L["theta1"]] - log[row(log, m["a"]), Lo.L["theta1"]]
    own = next(s for s in m["series"] if s["col"] == "theta1")
    assert math.isclose(own["dy"], d_theta1, rel_tol=1e-9, abs_tol=1e-12)
    text = page.get_by_test_id("scope-measure-theta1").inner_text()
    assert "Δt" in text and "Δθ1" in text
    # the cursors are every plot's: the torque plot shows the same A and B with its own Δ
    other = page.evaluate("window.iwipLab.plots.byId.tau.measurement()")
    assert (other["a"], other["b"]) == (m["a"], m["b"])
    d_tau = log[row(log, m["b"]), Lo.L["tau"]] - log[row(log, m["a"]), Lo.L["tau"]]
    assert math.isclose(other["series"][0]["dy"], d_tau, rel_tol=1e-9, abs_tol=1e-12)
    assert "Δt" in page.get_by_test_id("scope-measure-tau").inner_text()
    assert page.get_by_test_id("scope-measure-toggle-tau").get_attribute("aria-pressed") == "true"

    # double click: autoscale, back to the live window
    page.mouse.dblclick(box["x"] + 0.5 * box["width"], y)
    page.wait_for_function(
        "window.iwipLab.plots.zoom === null && window.iwipLab.plots.byId.theta1.u.scales.x.min === 0"
    )
    s = plot_state(page, "theta1")
    assert s["x"] == [0, 10] and not s["zoomed"]

    # Ctrl + wheel zooms time about the pointer; Shift + drag pans
    cx = box["x"] + 0.5 * box["width"]
    page.mouse.move(cx, y)
    page.keyboard.down("Control")
    page.mouse.wheel(0, -100)
    page.keyboard.up("Control")
    page.wait_for_function("window.iwipLab.plots.byId.theta1.u.scales.x.min > 0")
    tc = 0.5 * 10
    z0, z1 = plot_state(page, "theta1")["x"]
    assert abs(z0 - 0.2 * tc) < 0.05 and abs(z1 - (tc + 0.8 * (10 - tc))) < 0.05, (z0, z1)
    page.keyboard.down("Shift")
    page.mouse.move(cx, y)
    page.mouse.down()
    page.mouse.move(cx - 0.2 * box["width"], y, steps=5)
    page.mouse.up()
    page.keyboard.up("Shift")
    page.wait_for_function(f"window.iwipLab.plots.byId.theta1.u.scales.x.min > {z0 + 0.1}")
    p0, p1 = plot_state(page, "theta1")["x"]
    shift = 0.2 * (z1 - z0)
    assert abs(p0 - (z0 + shift)) < 0.05 and abs(p1 - (z1 + shift)) < 0.05, (p0, p1, z0, z1)
    assert console.errors == []


def test_event_markers_show_their_text_on_hover(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1")
    page, console = open_page(url(lab, sid))
    page.wait_for_function("window.iwipLab.stream && window.iwipLab.stream.columns.length > 0")
    with lab.client() as client:
        step(lab, sid, 1000)
        page.wait_for_function("window.iwipLab.plots.byId['theta1-dot'].points >= 500", timeout=15_000)
        # every row of the step arrived and is drawn: the y range read next no longer moves
        page.wait_for_function("window.iwipLab.ring.length >= 1000", timeout=15_000)
        page.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
        # a vertical drag locks y to the dragged span; the lock holds as data come
        for _ in range(3):
            y0, y1 = plot_state(page, "theta1-dot")["y"]
            rb = over_box(page, "theta1-dot")
            page.mouse.move(rb["x"] + 0.5 * rb["width"], rb["y"] + 0.3 * rb["height"])
            page.mouse.down()
            page.mouse.move(rb["x"] + 0.5 * rb["width"] + 1, rb["y"] + 0.45 * rb["height"], steps=3)
            page.mouse.move(rb["x"] + 0.5 * rb["width"] + 2, rb["y"] + 0.6 * rb["height"], steps=3)
            # uPlot takes the pointer's moves at later frames: release once its selection reaches the
            # last one. In the full suite it sometimes never did (the plot resized under the pointer:
            # plots.js now waits for the mouseup, test_a_drag_survives_...): autoscale and drag again.
            try:
                page.wait_for_function(
                    "(h) => { const s = window.iwipLab.plots.byId['theta1-dot'].u.select;"
                    " return Math.abs(s.top + s.height - h) < 2; }",
                    arg=0.6 * rb["height"],
                    timeout=20_000,
                )
            except PlaywrightTimeout:
                page.mouse.up()
                page.get_by_test_id("scope-autoscale-theta1-dot").click()
                page.wait_for_function("window.iwipLab.plots.byId['theta1-dot'].yLock === null")
                continue
            page.mouse.up()
            break
        else:
            raise AssertionError("uPlot never saw the drag's last pointer move, in 3 drags")
        page.wait_for_function("window.iwipLab.plots.byId['theta1-dot'].yLock !== null")
        page.wait_for_function(f"window.iwipLab.plots.byId['theta1-dot'].u.scales.y.max < {y1}")
        locked = plot_state(page, "theta1-dot")["y"]
        tol = 2 * (y1 - y0) / rb["height"]
        assert abs(locked[1] - (y1 - 0.3 * (y1 - y0))) < tol and abs(locked[0] - (y1 - 0.6 * (y1 - y0))) < tol
        assert page.evaluate("window.iwipLab.plots.zoom") is None  # a vertical drag leaves time alone
        assert client.post(f"/api/sessions/{sid}/disturbance", json={"force": 8}).status_code == 200
        step(lab, sid, 1000)
        assert client.patch(f"/api/sessions/{sid}/params", json={"push.force": 9.5}).status_code == 200
        step(lab, sid, 1000)
    page.wait_for_function("window.iwipLab.ring.length >= 3000", timeout=15_000)
    page.wait_for_function("window.iwipLab.plots.markers.length >= 2")
    assert plot_state(page, "theta1-dot")["y"] == locked
    page.get_by_test_id("scope-autoscale-theta1-dot").click()
    page.wait_for_function(f"window.iwipLab.plots.byId['theta1-dot'].u.scales.y.max !== {locked[1]}")
    auto = plot_state(page, "theta1-dot")["y"]
    rate = page.evaluate("Array.from(window.iwipLab.plots.byId['theta1-dot'].data[1]).filter(Number.isFinite)")
    assert auto[0] <= min(rate) and max(rate) <= auto[1]
    markers = page.evaluate("window.iwipLab.plots.markers")
    push = next(m for m in markers if m["kind"] == "push")
    sets = next(m for m in markers if m["kind"] == "set")
    assert abs(push["t"] - 1.0) < 0.01 and abs(sets["t"] - 2.0) < 0.01
    box = over_box(page, "sigma")
    tip = page.get_by_test_id("scope-marker-tip-sigma")
    for m, words in ((push, ("push", "8 N")), (sets, ("set", "force = 9.5"))):
        for _attempt in range(3):  # the marker's place is read again if the plots' layout moved meanwhile
            box = over_box(page, "sigma")
            x = page.evaluate("(t) => window.iwipLab.plots.byId.sigma.u.valToPos(t, 'x')", m["t"])
            page.mouse.move(box["x"] + x + 1, box["y"] + box["height"] / 2)
            with contextlib.suppress(PlaywrightTimeout):
                tip.wait_for(state="visible", timeout=20_000)
                break
        assert tip.is_visible(), f"no tooltip over the {m['kind']} marker at t = {m['t']} s"
        text = tip.inner_text()
        assert all(w in text for w in words), text
        assert f"t = {m['t']:.3f} s" in text
    page.mouse.move(box["x"] + 0.9 * box["width"], box["y"] + box["height"] / 2)  # no marker there
    tip.wait_for(state="hidden")
    # a page that joins later (here: reconnects, markers forgotten) gets the run's past markers,
    # every kind, from the session's past events (GET .../events)
    marks = "window.iwipLab.plots.markers.map((m) => `${m.kind}@${m.t.toFixed(3)}`).sort().join()"
    before = page.evaluate(marks)
    page.evaluate("window.iwipLab.plots.setEvents([]); window.iwipLab.stream.ws.close()")
    page.wait_for_function(f"{marks} === {before!r}")
    assert console.errors == []


TICKS_JS = """() => {
  const lab = window.iwipLab, n = 400, cols = {};
  for (const c of lab.ring.names) cols[c] = new Float64Array(n).fill(NaN);  // theta1d & co: all NaN
  for (let i = 0; i < n; i++) {
    const f = i / (n - 1);
    cols.t[i] = 0.001 * (i + 1);
    cols.theta1[i] = -0.0015 + 0.001 * f;        // small negative angles: the sign must show
    cols.theta2_dot[i] = 1.05e5 + 0.05e5 * f;    // ticks 1.05e+5, 1.1e+5, ...: all distinct
    cols.theta1_dot[i] = 1.0e4 + 1.0e4 * f;      // 1.5e+4: the first digit must show
    cols.tau[i] = 0.2 * Math.sin(20 * f);
  }
  lab.ring.pushColumns(cols, n);
}"""

AXIS_JS = """(id) => {
  const u = window.iwipLab.plots.byId[id].u;
  return u.axes.slice(1).map((a) => {
    u.ctx.font = a.font[0];
    const px = window.devicePixelRatio || 1;
    return { scale: a.scale, values: a._values, splits: a._splits, size: a._size, tick: a.ticks.size, gap: a.gap,
             widths: (a._values || []).map((v) => u.ctx.measureText(v).width / px),
             min: u.scales[a.scale].min, max: u.scales[a.scale].max };
  });
}"""


def test_tick_labels_keep_sign_and_first_digit_and_ranges_are_nan_safe(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1")  # paused at t = 0: nothing streams over the test data
    page, console = open_page(url(lab, sid))
    page.wait_for_function("window.iwipLab.stream && window.iwipLab.stream.columns.length > 0")
    page.evaluate(TICKS_JS)
    page.wait_for_function("window.iwipLab.plots.byId.theta1.points >= 400")
    for pid, lo, hi in (("theta1", -0.0015, -0.0005), ("wheel", 1.05e5, 1.1e5), ("theta1-dot", 1.0e4, 2.0e4)):
        (axis,) = page.evaluate(AXIS_JS, pid)[:1]
        values, splits = axis["values"], axis["splits"]
        assert len(values) >= 2 and len(set(values)) == len(values), values  # no duplicated ticks
        incr = splits[1] - splits[0]
        for v, s in zip(values, splits, strict=True):
            assert abs(float(v) - s) < 0.01 * abs(incr), (pid, v, s)  # the text says its value
            if s < -1e-12:
                assert v.startswith("-"), (pid, v)  # the sign is in the text ...
        # ... and on the canvas: the widest label, its tick and gap fit the axis
        assert max(axis["widths"]) + axis["tick"] + axis["gap"] <= axis["size"], axis
        # the NaN-safe range: finite, around the data (theta1d is all NaN)
        assert math.isfinite(axis["min"]) and math.isfinite(axis["max"])
        assert axis["min"] <= lo and hi <= axis["max"] and axis["max"] - axis["min"] < 2 * (hi - lo), (pid, axis)
    theta1 = page.evaluate(AXIS_JS, "theta1")[0]
    assert any(v.startswith("-0.00") for v in theta1["values"]), theta1["values"]
    assert page.evaluate("window.iwipLab.plots.byId.theta1.u.axes[0].label") == "t (s)"
    # motor-less preset: no voltage axis; k2 has data here (astw): its axis is there
    tau = plot_state(page, "tau")
    assert tau["axes"] == 2 and "V" not in tau["scales"]
    assert console.errors == []


def test_controller_none_and_secondary_axes_follow_the_data(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1", controller="none")
    page, console = open_page(url(lab, sid))
    page.wait_for_function("window.iwipLab.stream && window.iwipLab.stream.columns.length > 0")
    step(lab, sid, 500)
    page.wait_for_function("window.iwipLab.plots.byId.theta1.points >= 500", timeout=15_000)
    info = session_info(lab, sid)
    log = twin(info, 500, controller="none")
    assert np.isnan(log[:, Lo.L["theta1d"]]).all()  # the case of the issue: all-NaN theta1d
    th = log[:, Lo.L["theta1"]]
    st = plot_state(page, "theta1")
    assert math.isfinite(st["y"][0]) and st["y"][0] <= th.min() and th.max() <= st["y"][1]
    assert st["y"][1] - st["y"][0] < 2 * (th.max() - th.min()) + 1e-3  # the trace fills the plot
    gains = plot_state(page, "gains")  # no k1, k2 with `none`: no right axis
    assert gains["axes"] == 2 and "k2" not in gains["scales"]
    # the testbed runs the motor model: the voltage axis, with the torque drawn after (over) it
    with lab.client() as client:
        r = client.post(f"/api/sessions/{sid}/control", json={"action": "step", "preset": "exp1-stw", "steps": 300})
        assert r.status_code == 200, r.text
    page.wait_for_function(
        "window.iwipLab.plots.byId.tau.isShown('voltage') && window.iwipLab.plots.byId.tau.points >= 300"
    )
    switch = page.evaluate("window.iwipLab.plots.markers.map((m) => m.text)")
    assert any(t.startswith("switch to preset exp1-stw") for t in switch), switch  # the switch's marker
    tau = plot_state(page, "tau")
    assert tau["axes"] == 3 and "V" in tau["scales"]
    iv = next(i for i, s in enumerate(tau["series"]) if s and s.startswith("V"))
    it = next(i for i, s in enumerate(tau["series"]) if s and s.startswith("τ"))
    assert iv < it  # uPlot draws in series order: the torque on top
    gains = plot_state(page, "gains")
    assert gains["axes"] == 3 and "k2" in gains["scales"]
    assert console.errors == []


def test_png_export_is_an_image_of_the_plot(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1")
    page, console = open_page(url(lab, sid))
    page.wait_for_function("window.iwipLab.stream && window.iwipLab.stream.columns.length > 0")
    step(lab, sid, 2000)
    page.wait_for_function("window.iwipLab.plots.byId.theta1.points >= 500", timeout=15_000)
    with page.expect_download() as dl:
        page.get_by_test_id("scope-png-theta1").click()
    download = dl.value
    # the signal picker: any log column, here the measured angle, streamed and drawn from now on
    page.get_by_test_id("scope-pick-theta1").select_option("theta1_meas")
    page.wait_for_function(
        "window.iwipLab.plots.byId.theta1.isShown('theta1_meas') && window.iwipLab.stream.columns.includes('theta1_meas')"
        " && window.iwipLab.ring.names.includes('theta1_meas') && window.iwipLab.ring.length > 100",
        timeout=15_000,
    )
    got = page.evaluate(
        "(() => { const r = window.iwipLab.ring; return Array.from({length: r.length}, (_, i) => [r.at('t', i), r.at('theta1_meas', i)]); })()"
    )
    log = twin(session_info(lab, sid), 2000)
    for t, v in got:
        assert v == log[row(log, t), Lo.L["theta1_meas"]], (t, v)
    assert download.suggested_filename.startswith("iwip-theta1-") and download.suggested_filename.endswith(".png")
    data = open(download.path(), "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    img = np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(int)
    canvas = page.evaluate(
        "(() => { const c = window.iwipLab.plots.byId.theta1.u.ctx.canvas; return [c.width, c.height]; })()"
    )
    assert img.shape[1] == canvas[0] and img.shape[0] > canvas[1]  # the plot, a title and a legend
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    blue = (abs(r - 0x1F) < 40) & (abs(g - 0x6F) < 40) & (b > 200)  # theta1's trace (#1f6feb)
    assert blue.sum() > 100
    assert (img == 255).all(axis=2).mean() > 0.5  # on white
    assert console.errors == []


def test_runs_drawer_keeps_a_stored_run_as_reference_at_the_live_time(lab: LabServer, open_page: Any) -> None:
    """A reset stores the run; the drawer lists it, overlays it on the live plots at the same t,
    renames, tags, downloads, compares its metrics and deletes it."""
    sid = new_session(lab, preset="sim-s1-case1")
    step(lab, sid, 1500)
    with lab.client() as client:
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "reset"}).status_code == 200
        assert client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.05}).status_code == 200
    step(lab, sid, 1000)
    info = session_info(lab, sid)
    stored = twin(info, 1500)  # the run the reset stored: the preset's gains
    with lab.client() as client:  # the library's writer thread stores it soon after the reset
        for _ in range(100):
            runs = [r for r in client.get("/api/runs").json() if r["session"] == sid and r["reason"] == "reset"]
            if runs and runs[0]["state"] == "stored":
                break
            time.sleep(0.05)
    assert len(runs) == 1 and runs[0]["steps"] == 1500, runs
    rid = runs[0]["id"]
    page, console = open_page(url(lab, sid))
    page.wait_for_function("window.iwipLab.ring.length >= 1000", timeout=15_000)
    page.get_by_test_id("tool-runs").click()
    # the whole run comes decimated (here to 200 rows, every 8th step); the window shown comes
    # again at full rate
    page.evaluate("window.iwipLab.runs.maxPoints = 200")
    page.get_by_test_id(f"runs-keep-{rid}").click()
    page.wait_for_function(f"window.iwipLab.reference && window.iwipLab.reference.id === {rid!r}")
    assert "reference:" in page.get_by_test_id("reference-chip").inner_text()
    with lab.client() as client:  # and the 3D view's ghost of it, this page's
        for _ in range(100):
            ghosts = client.get(f"/api/sessions/{sid}/ghosts").json()["ghosts"]
            if ghosts:
                break
            time.sleep(0.05)
    assert [(g["kind"], g["source"], g["page"]) for g in ghosts] == [
        ("reference", rid, page.evaluate("window.iwipLab.pageId"))
    ]
    # zoomed to 0.3 s every sample is drawn: the reference's theta1 at t is the stored run's at t
    page.evaluate("window.iwipLab.plots.zoomX([0.6, 0.9])")
    page.wait_for_function("window.iwipLab.plots.byId.theta1.u.scales.x.min === 0.6")
    page.wait_for_function(
        "(() => { const d = window.iwipLab.plots.reference.detail; return d && d.t0 <= 0.6 && d.t1 >= 0.9; })()"
    )
    assert page.evaluate("window.iwipLab.plots.reference.ring.length") <= 200
    page.wait_for_function(  # drawn from the detail: every step of the window
        """(() => { const u = window.iwipLab.plots.byId.theta1.u, i = u.series.findIndex((s) => s.label === 'θ1 (ref)');
          let n = 0; for (let k = 0; k < u.data[0].length; k++) if (u.data[i][k] != null && u.data[0][k] >= 0.6 && u.data[0][k] <= 0.9) n++;
          return n >= 290; })()"""
    )
    got = page.evaluate(
        """() => { const u = window.iwipLab.plots.byId.theta1.u, i = u.series.findIndex((s) => s.label === 'θ1 (ref)');
          const own = u.series.findIndex((s) => s.label === 'θ1');
          return { i, x: Array.from(u.data[0]), live: Array.from(u.data[own], (v) => v ?? null),
                   ref: Array.from(u.data[i], (v) => v ?? null) }; }"""
    )
    assert got["i"] > 0
    pairs = [(x, y) for x, y in zip(got["x"], got["ref"], strict=True) if y is not None and 0.6 <= x <= 0.9]
    assert len(pairs) >= 290
    for x, y in pairs:
        assert y == stored[row(stored, x), Lo.L["theta1"]], (x, y)
    live = [(x, y) for x, y in zip(got["x"], got["live"], strict=True) if y is not None and 0.6 <= x <= 0.9]
    assert live and max(abs(y - stored[row(stored, x), Lo.L["theta1"]]) for x, y in live) > 0  # another run
    # rename, tag: stored by the library
    page.get_by_test_id(f"runs-name-{rid}").fill("baseline")
    page.get_by_test_id(f"runs-name-{rid}").press("Enter")
    page.get_by_test_id(f"runs-tags-{rid}").fill("paper, mu-0.01")
    page.get_by_test_id(f"runs-tags-{rid}").press("Enter")
    page.wait_for_function("window.iwipLab.reference.name === 'baseline'")
    with lab.client() as client:
        for _ in range(50):
            r = client.get(f"/api/runs/{rid}").json()
            if r["tags"]:
                break
            page.wait_for_timeout(100)
    assert r["name"] == "baseline" and r["tags"] == ["paper", "mu-0.01"]
    # the replay download repeats the stored run exactly (the CSV and .mat links sit beside it;
    # their bytes are the run library's tests')
    with page.expect_download() as dl:
        page.get_by_test_id(f"runs-replay-{rid}").click()
    again = replay(json.loads(open(dl.value.path(), encoding="utf-8").read())).log
    assert np.array_equal(np.asarray(again), stored, equal_nan=True)
    for what in ("csv", "mat"):
        assert page.get_by_test_id(f"runs-{what}-{rid}").get_attribute("href") == f"/api/runs/{rid}/export.{what}"
    # metrics side by side: the stored run's, as computed from its log
    page.get_by_test_id(f"runs-select-{rid}").check()
    page.get_by_test_id("runs-compare").click()
    want = metrics.compute(stored, float(info["config"]["sim.dt"]))
    for key in ("ise", "iae", "peak_tau"):
        cell = page.get_by_test_id(f"runs-metric-{key}").locator("td").first
        assert math.isclose(float(cell.get_attribute("data-value") or "nan"), want[key], rel_tol=1e-9), key
    # delete (two clicks): gone from the library, and the reference with it
    page.get_by_test_id(f"runs-delete-{rid}").click()
    page.get_by_test_id(f"runs-delete-{rid}").click()
    page.wait_for_function("window.iwipLab.reference === null")
    with lab.client() as client:
        assert client.get(f"/api/runs/{rid}").status_code == 404
        for _ in range(100):
            ghosts = client.get(f"/api/sessions/{sid}/ghosts").json()["ghosts"]
            if not ghosts:
                break
            time.sleep(0.05)
        assert ghosts == []
    page.get_by_test_id(f"runs-row-{rid}").wait_for(state="detached")
    assert console.errors == []


def test_a_drag_survives_the_plot_resizing_under_the_held_button(lab: LabServer, open_page: Any) -> None:
    # The page's layout may move while a drag is held (a legend's row wrapping, a panel opening):
    # the plot takes its new size after the mouseup, so the lock is the span dragged on screen.
    sid = new_session(lab, preset="sim-s1-case1")
    page, _ = open_page(url(lab, sid))
    page.wait_for_function("window.iwipLab.stream && window.iwipLab.stream.columns.length > 0")
    step(lab, sid, 1000)
    page.wait_for_function("window.iwipLab.ring.length >= 1000", timeout=15_000)
    page.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
    y0, y1 = plot_state(page, "theta1-dot")["y"]
    rb = over_box(page, "theta1-dot")
    h0 = page.evaluate("window.iwipLab.plots.byId['theta1-dot'].u.height")
    x = rb["x"] + 0.5 * rb["width"]
    page.mouse.move(x, rb["y"] + 0.3 * rb["height"])
    page.mouse.down()
    page.mouse.move(x + 1, rb["y"] + 0.45 * rb["height"], steps=3)
    page.evaluate(
        "() => { const b = document.querySelector('[data-testid=plot-theta1-dot] .plot-body');"
        " b.style.flex = 'none'; b.style.height = `${b.clientHeight + 80}px`;"
        " return new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))); }"
    )
    page.mouse.move(x + 2, rb["y"] + 0.6 * rb["height"], steps=3)
    page.wait_for_function(
        "(h) => { const s = window.iwipLab.plots.byId['theta1-dot'].u.select; return Math.abs(s.top + s.height - h) < 2; }",
        arg=0.6 * rb["height"],
    )
    page.mouse.up()
    page.wait_for_function("window.iwipLab.plots.byId['theta1-dot'].yLock !== null")
    locked = page.evaluate("window.iwipLab.plots.byId['theta1-dot'].yLock.y")
    tol = 2 * (y1 - y0) / rb["height"]
    assert abs(locked[1] - (y1 - 0.3 * (y1 - y0))) < tol and abs(locked[0] - (y1 - 0.6 * (y1 - y0))) < tol
    # and the plot took its new size after the mouseup
    page.wait_for_function(f"window.iwipLab.plots.byId['theta1-dot'].u.height === {h0 + 80}")
