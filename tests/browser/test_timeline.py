"""The timeline in Debian's Chromium (issue 10 item 1): scrub back and see the 3D and the plots at
that moment; resume from there and continue with a new gain."""

from __future__ import annotations

import csv
import io
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from iwip_lab.cli import main as cli
from server.sessions.manager import build_simulation
from sim_core.engine.layout import COLUMNS, L
from sim_core.io.logcsv import Q_ALIASES, column_names

from .conftest import LabServer, body_angle, new_session, session_info, shot
from .test_lab import url, wait_body, wait_server


def _csv_rows(lab: LabServer, sid: str) -> np.ndarray:
    with lab.client() as client:
        text = client.get(f"/api/sessions/{sid}/export.csv").text
    rows = list(csv.reader(io.StringIO(text)))
    assert column_names(",".join(rows[0])) == [*COLUMNS, *Q_ALIASES]
    return np.array([[float(x) for x in r[: len(COLUMNS)]] for r in rows[1:]])  # the log's columns


def _twin(preset: str, reading: str | None, steps: int) -> np.ndarray:
    """The exact log of the same run headless (the CSV rounds to 10 digits)."""
    sim = build_simulation(preset, reading=reading)
    sim.step(steps)
    return sim.log.copy()


def _step(lab: LabServer, sid: str, steps: int) -> None:
    with lab.client() as client:
        r = client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": steps})
        assert r.status_code == 200, r.text
    wait_server(lab, sid, lambda i: i["step"] >= steps and i["state"] == "paused", timeout=30)


def _drawn(page: Any, plot: str = "theta1") -> dict[str, Any]:
    """What a plot draws: its x range, and its main series' points (x, y): the theta1 plot's
    θ1 (drawn over its reference), another plot's first series."""
    return dict(
        page.evaluate(
            """(id) => {
              const p = window.iwipLab.plots.byId[id], i = Math.max(1, p.u.series.findIndex((s) => s.label === 'θ1'));
              return {range: p.xRange, x: Array.from(p.data[0]), y: Array.from(p.data[i])};
            }""",
            plot,
        )
    )


def test_scrub_back_shows_the_3d_and_every_plot_at_that_moment(lab: LabServer, open_page: Any) -> None:
    """sim-s1-case1 starts lying (theta1 = pi/2) and stands by t = 3 s. Paused at t = 4 s, the
    slider dragged back near t = 0.2 s: the 3D body lies across the view again, every plot's
    window ends there with the logged extremes, the server's view is that row; the keys step
    by a control step, 0.1 s and 1 s; Live brings the standing pendulum back."""
    sid = new_session(lab, preset="sim-s1-case1", reading="lab-choices")
    _step(lab, sid, 4000)
    log = _twin("sim-s1-case1", "lab-choices", 4000)
    assert np.allclose(log, _csv_rows(lab, sid), rtol=1e-9, atol=1e-12, equal_nan=True)
    page, console = open_page(url(lab, sid, view3d=True))
    standing = body_angle(wait_body(page, "timeline-standing"))
    assert abs(standing - 90) < 25, f"balanced body drawn at {standing:.0f} deg"

    slider = page.get_by_test_id("timeline-slider")
    box = slider.bounding_box()
    assert box is not None
    y = box["y"] + box["height"] / 2
    page.mouse.move(box["x"] + box["width"] - 4, y)  # the thumb: at the present
    page.mouse.down()
    page.mouse.move(box["x"] + 0.5 * box["width"], y, steps=5)
    page.mouse.move(box["x"] + 0.05 * box["width"], y, steps=5)
    page.mouse.up()
    page.wait_for_function("window.iwipLab.viewT !== null && window.iwipLab.viewT < 0.4")
    t_view = float(page.evaluate("window.iwipLab.viewT"))
    k = round(t_view / 1e-3)
    assert abs(log[k, L["theta1"]]) > 1.3, "the chosen moment should have the pendulum lying"
    assert "past" in page.get_by_test_id("timeline-mode").inner_text().lower()
    with lab.client() as client:  # the 3D scene's moment, once the page sent it
        view = None
        for _ in range(100):
            view = client.get(f"/api/sessions/{sid}/view").json()["view"]
            if view and view["step"] == k:
                break
            page.wait_for_timeout(50)
    assert view is not None and view["step"] == k
    assert view["theta1"] == log[k, L["theta1"]]
    deadline = time.monotonic() + 30
    while True:  # the viewer gets the new pose over its own WebSocket: a frame or two later
        lying = body_angle(wait_body(page, "timeline-scrubbed"))
        if min(lying, 180 - lying) < 35 or time.monotonic() > deadline:
            break
        page.wait_for_timeout(200)
    assert min(lying, 180 - lying) < 35, (
        f"the body at t = {t_view:.3f} s (theta1 = {log[k, 1]:.2f}) drawn at {lying:.0f} deg"
    )

    window = float(page.get_by_test_id("plot-window").input_value())  # s; the window ends at the moment
    page.wait_for_function(  # the page's past is the server's decimated rows: the last one within a stride
        f"(() => {{ const x = window.iwipLab.plots.byId.theta1.data[0];"
        f" return x.length > 10 && x.at(-1) <= {t_view + 1e-9} && x.at(-1) > {t_view - 0.01}; }})()"
    )
    for plot, col in (("theta1", "theta1"), ("theta1-dot", "theta1_dot"), ("wheel", "theta2_dot"), ("tau", "tau")):
        d = _drawn(page, plot)
        x = np.array(d["x"])
        yv = np.array(d["y"], dtype=float)
        assert d["range"] == [max(0.0, t_view - window), max(window, t_view)] and x.size > 10, plot
        assert t_view - 0.01 < x[-1] <= t_view + 1e-9, f"{plot} does not end at the view time"
        past = log[: k + 1, L[col]]  # the run up to the moment (exact: the rows come as float64)
        lo, hi = past.min(), past.max()
        assert lo <= np.nanmin(yv) and np.nanmax(yv) <= hi, f"{plot} draws values from after the moment"
        assert np.nanmax(yv) >= hi - 0.05 * (hi - lo) and np.nanmin(yv) <= lo + 0.05 * (hi - lo), plot

    step_of = "window.iwipLab.viewT"
    page.keyboard.press("Period")
    page.wait_for_function(f"Math.abs({step_of} - {(k + 1) * 1e-3}) < 1e-9")
    page.keyboard.press("ArrowRight")
    page.wait_for_function(f"Math.abs({step_of} - {(k + 101) * 1e-3}) < 1e-9")
    page.keyboard.press("Shift+ArrowRight")
    page.wait_for_function(f"Math.abs({step_of} - {(k + 1101) * 1e-3}) < 1e-9")
    page.keyboard.press("Comma")
    page.wait_for_function(f"Math.abs({step_of} - {(k + 1100) * 1e-3}) < 1e-9")
    assert session_info(lab, sid)["step"] == 4000  # looking changes nothing of the run
    shot(page, "timeline-scrubbed-page")

    page.get_by_test_id("timeline-live").click()
    page.wait_for_function("window.iwipLab.viewT === null")
    with lab.client() as client:
        assert client.get(f"/api/sessions/{sid}/view").json()["live"] is True
    page.wait_for_function("Math.abs(window.iwipLab.plots.byId.theta1.data[0].at(-1) - 3.999) < 1e-9")
    assert console.errors == []


def test_resume_from_here_continues_from_the_past_with_a_new_gain(lab: LabServer, open_page: Any) -> None:
    """Paused at t = 6 s, back 3 s by keys, mu typed in, Resume from here: the run goes on from
    t = 3 s with the new mu (a set event at that step), the old future leaves the plots, the
    rows before 3 s are the original's, and the replay document reproduces the CSV exactly."""
    sid = new_session(lab, preset="sim-s1-case1")
    _step(lab, sid, 6000)
    original = _csv_rows(lab, sid)
    page, console = open_page(url(lab, sid))
    page.wait_for_function("window.iwipLab.ring.length > 1000")
    page.get_by_test_id("timeline-slider").focus()
    for _ in range(3):
        page.keyboard.press("Shift+ArrowLeft")
    page.wait_for_function("Math.abs(window.iwipLab.viewT - 3.0) < 1e-9")
    entry = page.get_by_test_id("param-mu-value")
    entry.fill("0.02")
    entry.press("Enter")
    wait_server(lab, sid, lambda i: i["config"]["controller.astw.mu"] == 0.02)
    page.get_by_test_id("timeline-resume").click()
    info = wait_server(lab, sid, lambda i: i["state"] == "running" and 3.0 < i["t"] < 5.0, timeout=10)
    assert info["config"]["controller.astw.mu"] == 0.02
    page.wait_for_function("window.iwipLab.viewT === null && window.iwipLab.ring.last('t') > 3.05")
    ts = np.array(
        page.evaluate(
            "(() => { const r = window.iwipLab.ring; return Array.from({length: r.length}, (_, i) => r.at('t', i)); })()"
        )
    )
    assert np.all(np.diff(ts) > 0) and ts.max() < 5.5, "the discarded future is still plotted"
    page.get_by_test_id("run-pause").click()
    wait_server(lab, sid, lambda i: i["state"] == "paused")
    with lab.client() as client:
        doc = client.get(f"/api/sessions/{sid}/config").json()
        exported = client.get(f"/api/sessions/{sid}/export.csv").content
    assert [(e["step"], e["kind"], e["changes"]) for e in doc["events"]] == [
        (3000, "set", {"controller.astw.mu": 0.02})
    ]
    rows = np.array(
        [[float(x) for x in r[: len(COLUMNS)]] for r in list(csv.reader(io.StringIO(exported.decode())))[1:]]
    )
    assert np.array_equal(rows[:3000], original[:3000], equal_nan=True)
    assert not np.array_equal(rows[3000:3200], original[3000:3200], equal_nan=True)  # the new mu acts from the fork
    with tempfile.TemporaryDirectory() as tmp:
        run_json = Path(tmp) / "fork.json"
        run_json.write_text(json.dumps(doc))
        out = Path(tmp) / "replayed.csv"
        assert cli.main(["simulate", "--replay", str(run_json), "--out", str(out)]) == 0
        assert out.read_bytes() == exported
    assert console.errors == []


def test_scrub_further_back_than_the_page_holds_and_play_back(lab: LabServer, open_page: Any) -> None:
    """At t = 40 s the page holds the last 20 s; the view at t = 5 s draws rows fetched from
    the session's rows endpoint: the window up to 5 s, nothing later. Play back at 10x."""
    sid = new_session(lab, preset="sim-s1-case1", reading="lab-choices")
    _step(lab, sid, 40_000)
    log = _twin("sim-s1-case1", "lab-choices", 40_000)
    page, console = open_page(url(lab, sid))
    page.wait_for_function("!window.iwipLab.backfilling && window.iwipLab.ring.length > 100")
    assert float(page.evaluate("window.iwipLab.ring.at('t', 0)")) > 15.0
    page.get_by_test_id("timeline-slider").focus()
    page.keyboard.press("Home")
    for _ in range(5):
        page.keyboard.press("Shift+ArrowRight")
    page.wait_for_function("Math.abs(window.iwipLab.viewT - 5.0) < 1e-9 && window.iwipLab.timeline.segment !== null")
    page.wait_for_function(
        "(() => { const x = window.iwipLab.plots.byId.theta1.data[0];"
        " return x.length > 10 && x[0] < 0.1 && x.at(-1) > 4.95 && x.at(-1) <= 5.0 + 1e-9; })()"
    )
    d = _drawn(page, "theta1")
    past = log[:5001, L["theta1"]]
    y = np.array(d["y"], dtype=float)
    assert past.min() <= np.nanmin(y) and np.nanmax(y) <= past.max()
    assert np.nanmax(y) > 1.5  # theta1(0) = pi/2 is in the drawn window

    # play back at 10x from 36 s: the view time runs on to the present (40 s) and stops there
    page.get_by_test_id("timeline-rate").select_option("10")
    page.evaluate("window.iwipLab.timeline.setView(36.0)")
    page.get_by_test_id("timeline-play").click()
    page.wait_for_function("window.iwipLab.timeline.playing && window.iwipLab.viewT > 36.5")
    page.wait_for_function("window.iwipLab.viewT >= 39.999 && !window.iwipLab.timeline.playing", timeout=10_000)
    assert console.errors == []
