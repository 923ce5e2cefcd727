"""End-to-end tests of the browser lab in Debian's Chromium (issue 4, section 4).

Each test opens its own session, so the tests do not disturb one another; pages that do not
need the 3D view open with ``?view3d=0`` (the view is unloaded), which keeps the suite fast
on a machine that renders WebGL in software.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import time
import tomllib
from typing import Any

import pytest
from playwright.sync_api import expect as playwright_expect

from sim_core.config.presets import presets_dir
from sim_core.engine.layout import COLUMNS
from sim_core.io.logcsv import Q_ALIASES, column_names

from .conftest import (
    CREATED,
    LabServer,
    body_angle,
    body_pixels,
    new_session,
    session_info,
    shot,
    start_server,
    wait_rows,
)

TEST_IDS = (
    "controller-select",
    "preset-select",
    "disturbance-button",
    "export-csv",
    "run-start",
    "run-pause",
    "run-reset",
    "viewer-3d",
    "plot-theta1",
    "status-time",
    "metrics-ise",
)


def url(lab: LabServer, session: str | None = None, view3d: bool = False) -> str:
    q = []
    if session:
        q.append(f"session={session}")
    if not view3d:
        q.append("view3d=0")
    return lab.base + "/" + ("?" + "&".join(q) if q else "")


def wait_body(page: Any, name: str, timeout: float = 60.0, min_pixels: int = 200) -> Any:
    """Wait until the 3D view shows the pendulum's body; returns the screenshot's path."""
    # viser's canvas is there (its panel, with the connection status, is hidden: test_view3d.py)
    page.frame_locator("[data-testid=viewer-3d]").locator("canvas[data-engine]").wait_for(timeout=timeout * 1000)
    deadline = time.monotonic() + timeout
    while True:
        path = shot(page, name, "viewer-3d")
        if body_pixels(path).shape[0] >= min_pixels:
            return path
        assert time.monotonic() < deadline, f"the 3D view never drew the pendulum (see {path})"
        page.wait_for_timeout(300)


def wait_server(lab: LabServer, session: str, cond: Any, timeout: float = 30.0) -> dict[str, Any]:
    """Poll GET /api/sessions/{id} until ``cond(info)``; returns the info."""
    deadline = time.monotonic() + timeout
    with lab.client() as client:
        while True:
            info = client.get(f"/api/sessions/{session}").json()
            if cond(info):
                return dict(info)
            assert time.monotonic() < deadline, f"condition never held; last info: {json.dumps(info)[:400]}"
            time.sleep(0.02)


def theta1_peak(page: Any, t_from: float = 0.0) -> float:
    """max |theta1| (rad) in the theta1 plot's drawn data from time ``t_from`` on."""
    return float(
        page.evaluate(
            """(t0) => {
              const d = window.iwipLab.plots.byId.theta1.data;
              let m = 0;
              for (let i = 0; i < d[0].length; i++) if (d[0][i] >= t0 && Math.abs(d[1][i]) > m) m = Math.abs(d[1][i]);
              return m;
            }""",
            t_from,
        )
    )


# ------------------------------------------------------------------------------ tests
def test_page_loads_without_console_errors(lab: LabServer, open_page: Any) -> None:
    """The default session's page: every hook there, live data, the 3D view, no console errors."""
    with lab.client() as client:  # the body's blue is what the 3D checks find: the default reading's
        body = {"action": "start", "reading": "lab-choices"}  # compact wheel hides it, these presets do not
        assert client.post("/api/sessions/default/control", json=body).status_code == 200
    page, console = open_page(url(lab, view3d=True))
    wait_rows(page, 100)
    for tid in TEST_IDS:
        assert page.get_by_test_id(tid).count() == 1, tid
    info = session_info(lab, "default")
    controllers = {c["name"]: c for c in lab.client().get("/api/controllers").json()}
    for spec in controllers[info["controller"]]["params"]:
        name = spec["key"].split(".")[-1]
        assert page.get_by_test_id(f"param-{name}").count() == 1, name
    t0 = float(page.get_by_test_id("status-time").inner_text())
    page.wait_for_function(f"Number(document.querySelector('[data-testid=status-time]').textContent) > {t0 + 0.2}")
    assert page.get_by_test_id("metrics-ise").inner_text() not in ("", "–")
    wait_body(page, "viewer-default")
    shot(page, "lab-default")
    # viser's panel is hidden (test_view3d.py); its share button (an external tunnel) is not even there
    viewer = page.frame_locator("[data-testid=viewer-3d]")
    assert viewer.locator("svg.tabler-icon-share").count() == 0
    assert console.errors == []


def test_3d_view_draws_the_pendulum_and_follows_it(lab: LabServer, open_page: Any) -> None:
    """Paused at theta1 = pi/2 the body lies across the view; balanced it stands up."""
    sid = new_session(lab, preset="sim-s1-case1", reading="lab-choices")  # paused at t = 0, theta1(0) = pi/2
    page, console = open_page(url(lab, sid, view3d=True))
    lying = body_angle(wait_body(page, "viewer-lying"))
    page.get_by_test_id("run-start").click()
    wait_server(lab, sid, lambda i: i["t"] > 3.0, timeout=20)
    standing = body_angle(wait_body(page, "viewer-standing"))
    assert min(lying, 180 - lying) < 35, f"body at pi/2 drawn at {lying:.0f} deg from horizontal"
    assert abs(standing - 90) < 25, f"balanced body drawn at {standing:.0f} deg"
    assert console.errors == []


def test_slider_entry_and_reset_change_the_gain_the_server_reports(lab: LabServer, open_page: Any) -> None:
    """A log-scale slider, the numeric entry and reset-to-the-preset all reach the running session.
    (How fast: ``./lab bench web``, slider -> new gain in the stream.)"""
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    page, console = open_page(url(lab, sid))
    wait_rows(page, 50)
    key = "controller.astw.mu"
    slider = page.get_by_test_id("param-mu")
    decades = float(page.evaluate("import('/js/params.js').then((m) => m.LOG_DECADES)"))  # either side of the value
    slider.focus()
    for _ in range(3):  # three presses, each until the server reports the new value
        before = session_info(lab, sid)["config"][key]
        slider.press("PageUp")  # a tenth of the log range: x 10^0.2 on two decades (re-centred after each)
        info = wait_server(lab, sid, lambda i, b=before: i["config"][key] != b, timeout=30.0)
        page.wait_for_function(
            "([k, v]) => Number(document.querySelector('[data-testid=param-mu-value]').value) === v",
            arg=[key, info["config"][key]],
            timeout=30_000,
        )
        shown = float(page.get_by_test_id("param-mu-value").input_value())
        assert info["config"][key] == pytest.approx(shown, rel=1e-9)
        assert shown == pytest.approx(before * 10 ** (2 * decades / 10), rel=0.02)
    # numeric entry, then reset to the schema's default
    entry = page.get_by_test_id("param-mu-value")
    entry.fill("0.002")
    entry.press("Enter")
    wait_server(lab, sid, lambda i: i["config"][key] == pytest.approx(0.002), timeout=30.0)
    page.get_by_test_id("param-mu-reset").click()  # back to the preset's value (Fig. 3's mu = 1e-4)
    preset_mu = session_info(lab, sid)["preset_config"][key]
    assert preset_mu == tomllib.loads((presets_dir() / "_sim-astw.toml").read_text())["set"][key]
    wait_server(lab, sid, lambda i: i["config"][key] == pytest.approx(preset_mu), timeout=30.0)
    assert console.errors == []


def test_push_button_makes_a_theta1_excursion_in_the_plot(lab: LabServer, open_page: Any) -> None:
    """Balanced at rest, theta1 stays 0; the push button makes it leave 0 in the plotted data."""
    sid = new_session(lab, preset="sim-s1-case1", start=True, params={"init.theta1": 0.0})
    page, console = open_page(url(lab, sid))
    wait_rows(page, 300)
    before = theta1_peak(page)
    t_push = float(page.evaluate("window.iwipLab.ring.last('t')"))
    page.get_by_test_id("disturbance-force").fill("8")
    page.get_by_test_id("disturbance-button").click()
    page.wait_for_function("window.iwipLab.events.some((e) => e.kind === 'push')", timeout=20_000)
    page.wait_for_function(
        """([t0, floor]) => {
          const d = window.iwipLab.plots.byId.theta1.data;
          for (let i = 0; i < d[0].length; i++) if (d[0][i] >= t0 && Math.abs(d[1][i]) > floor) return true;
          return false;
        }""",
        arg=[t_push, max(10 * before, 1e-3)],
        timeout=20_000,
    )
    after = theta1_peak(page, t_push)
    assert after > max(10 * before, 1e-3), (before, after)
    push = next(e for e in page.evaluate("window.iwipLab.events") if e["kind"] == "push")
    assert push["changes"]["push.force"] == 8.0
    shot(page, "lab-after-push")
    assert console.errors == []


def test_export_csv_has_the_run_s_columns_and_rows(lab: LabServer, open_page: Any) -> None:
    """Paused, the CSV holds every control step of the run with the core's columns; the
    configuration export is the replay document of the same run."""
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    page, console = open_page(url(lab, sid))
    wait_rows(page, 300)
    page.get_by_test_id("run-pause").click()
    info = wait_server(lab, sid, lambda i: i["state"] == "paused")
    with page.expect_download() as dl:
        page.get_by_test_id("export-csv").click()
    text = dl.value.path().read_text()
    rows = list(csv.reader(io.StringIO(text)))
    assert column_names(",".join(rows[0])) == [*COLUMNS, *Q_ALIASES] and rows[0][1] == "theta1 [rad]"  # units
    assert re.fullmatch(r"iwip-sim-s1-case1-astw-[\d-]+_\d{6}\.csv", dl.value.suggested_filename)
    body = rows[1:]
    assert len(body) == info["step"] > 0
    dt = info["dt"]
    ts = [float(r[0]) for r in body]
    assert all(math.isclose(t, k * dt, abs_tol=1e-9) for k, t in enumerate(ts))
    with page.expect_download() as dl2:
        page.get_by_test_id("export-config").click()
    doc = json.loads(dl2.value.path().read_text())
    assert doc["steps"] == info["step"]
    assert doc["config"]["controller.name"] == "astw"
    assert console.errors == []


def test_two_pages_on_two_sessions_do_not_affect_each_other(lab: LabServer, open_page: Any) -> None:
    """Each page's 3D view shows its own session; a push and a gain change stay in their session."""
    a = new_session(lab, preset="sim-s1-case1", reading="lab-choices", params={"init.theta1": 0.6})
    b = new_session(lab, preset="sim-s1-case1", reading="lab-choices", params={"init.theta1": -0.6})
    page_a, console_a = open_page(url(lab, a, view3d=True))
    page_b, console_b = open_page(url(lab, b, view3d=True))
    tilt_a = body_angle(wait_body(page_a, "viewer-session-a"))
    tilt_b = body_angle(wait_body(page_b, "viewer-session-b"))
    # +0.6 rad leans right on screen, -0.6 rad leans left: opposite sides of vertical
    assert tilt_a < 85 and tilt_b > 95, (tilt_a, tilt_b)
    for page in (page_a, page_b):
        page.get_by_test_id("run-start").click()
    wait_server(lab, a, lambda i: i["state"] == "running")
    wait_server(lab, b, lambda i: i["state"] == "running")
    wait_rows(page_a, 200)
    wait_rows(page_b, 200)
    page_b.get_by_test_id("disturbance-button").click()
    page_b.wait_for_function("window.iwipLab.events.some((e) => e.kind === 'push')", timeout=20_000)
    key = "controller.astw.mu"
    mu_b = session_info(lab, b)["config"][key]
    page_a.get_by_test_id("param-mu").focus()
    page_a.get_by_test_id("param-mu").press("PageUp")
    wait_server(lab, a, lambda i: i["config"][key] != mu_b)
    page_a.wait_for_timeout(300)  # a change leaking into the other session would show by now
    info_a, info_b = session_info(lab, a), session_info(lab, b)
    assert info_a["config"]["push.t"] in ("inf", None)  # no push in A
    assert math.isfinite(float(info_b["config"]["push.t"]))
    assert info_b["config"][key] == mu_b  # A's gain change did not reach B
    assert not any(e["kind"] == "push" for e in page_a.evaluate("window.iwipLab.events"))
    assert page_a.get_by_test_id("session-id").inner_text() == a
    assert page_b.get_by_test_id("session-id").inner_text() == b
    assert console_a.errors == [] and console_b.errors == []


def test_keyboard_shortcuts_pause_push_and_reset(lab: LabServer, open_page: Any) -> None:
    """space pauses and resumes, d pushes, r resets."""
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    page, console = open_page(url(lab, sid))
    wait_rows(page, 100)
    page.locator(".plots-head h2").click()  # focus nothing that takes keys
    state = page.get_by_test_id("status-state")
    page.keyboard.press(" ")
    wait_server(lab, sid, lambda i: i["state"] == "paused")
    playwright_expect(state).to_have_text("paused")
    page.keyboard.press(" ")
    wait_server(lab, sid, lambda i: i["state"] == "running")
    playwright_expect(state).to_have_text("running")
    page.keyboard.press("d")
    wait_server(lab, sid, lambda i: i["config"]["push.t"] not in ("inf", None))
    step = session_info(lab, sid)["step"]
    page.keyboard.press("r")
    wait_server(lab, sid, lambda i: i["step"] < step)
    assert console.errors == []


def test_divergence_shows_a_banner_and_reset_recovers(lab: LabServer, open_page: Any) -> None:
    """No controller and a tight angle limit: the run diverges, the banner says so, reset recovers."""
    sid = new_session(
        lab, preset="sim-s1-case1", controller="none", start=True, params={"init.theta1": 0.2, "sim.theta1_limit": 0.3}
    )
    page, console = open_page(url(lab, sid))
    banner = page.get_by_test_id("diverged-banner")
    banner.wait_for(state="visible", timeout=10_000)
    assert "theta1" in banner.inner_text()
    info = session_info(lab, sid)
    assert info["state"] == "diverged"
    # the page joined after the run ended: the plots show it all the same (the window's past
    # comes from the CSV export)
    page.wait_for_function("window.iwipLab.ring.length > 100")
    ring = page.evaluate("[window.iwipLab.ring.at('t', 0), window.iwipLab.ring.last('t'), window.iwipLab.ring.length]")
    assert ring[0] == 0.0 and ring[2] == info["step"]
    assert ring[1] == pytest.approx((info["step"] - 1) * info["dt"])
    shot(page, "lab-diverged")
    page.get_by_test_id("banner-reset").click()
    banner.wait_for(state="hidden", timeout=20_000)
    info = session_info(lab, sid)
    assert info["state"] != "diverged" and info["t"] < 0.3
    assert console.errors == []


def test_controller_and_preset_selectors_rebuild_the_sliders(lab: LabServer, open_page: Any) -> None:
    """Switching controller or preset restarts the session with it and shows its gains."""
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    page, console = open_page(url(lab, sid))
    wait_rows(page, 50)
    page.get_by_test_id("controller-select").select_option("stw")
    wait_server(lab, sid, lambda i: i["controller"] == "stw")
    page.get_by_test_id("param-k2").wait_for(state="visible")
    assert page.get_by_test_id("param-omega1").count() == 0
    page.get_by_test_id("preset-select").select_option("exp1-lqr")
    info = wait_server(lab, sid, lambda i: i["preset"] == "exp1-lqr")
    assert info["controller"] == "lqr"
    page.get_by_test_id("param-q_theta1").wait_for(state="visible")
    assert page.get_by_test_id("controller-select").input_value() == "lqr"
    # the testbed runs the motor model: the voltage and its limits are plotted
    page.wait_for_function("window.iwipLab.plots.byId.tau.isShown('voltage')")
    assert console.errors == []


def test_private_session_button_opens_a_new_running_session(lab: LabServer, open_page: Any) -> None:
    """The button creates a session and puts it in the URL."""
    page, console = open_page(url(lab))
    page.get_by_test_id("new-session").click()
    page.wait_for_url("**session=*")
    page.wait_for_selector("body[data-ready='1']")
    sid = page.get_by_test_id("session-id").inner_text()
    CREATED.append((lab, sid))
    assert sid != "default" and f"session={sid}" in page.url
    wait_server(lab, sid, lambda i: i["state"] == "running" and i["t"] > 0)
    wait_rows(page, 50)
    assert console.errors == []


def test_a_private_session_opens_elsewhere_only_by_its_share_link(lab: LabServer, open_page: Any) -> None:
    """Another browser without the link finds no such session; with the link it watches and
    drives it; the key leaves the address bar."""
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    stranger, stranger_console = open_page(url(lab, sid), wait_ready=False, as_owner=False)
    banner = stranger.get_by_test_id("diverged-banner")
    banner.wait_for(state="visible", timeout=10_000)
    assert "no session" in banner.inner_text()
    page, console = open_page(url(lab, sid))
    assert page.get_by_test_id("share-session").is_visible()
    page.get_by_test_id("share-session").click()
    field = page.get_by_test_id("share-link")
    field.wait_for(state="visible")
    link = field.input_value()
    assert link.startswith(lab.base + f"/?session={sid}#share=")
    friend, friend_console = open_page(link.replace("#", "&view3d=0#"), as_owner=False)
    assert "share=" not in friend.url
    wait_rows(friend, 50)
    friend.get_by_test_id("run-pause").click()
    wait_server(lab, sid, lambda i: i["state"] == "paused")
    assert friend.get_by_test_id("session-id").inner_text() == sid
    assert console.errors == [] and friend_console.errors == []
    assert all("404" in e for e in stranger_console.errors)  # only the refused requests


def test_token_in_the_printed_url_is_enough(open_page: Any, browser: Any) -> None:
    """With a token, the URL the server prints opens the lab; the page, its API calls, its
    stream and its 3D view keep working without the token in the address bar."""
    token = "t0ken-for-the-browser-test"
    server = start_server(token=token)
    try:
        printed = next(line.strip() for line in server.output if "?token=" in line)
        with server.client() as client:  # a body the 3D check can see (see the first test)
            body = {"action": "start", "reading": "lab-choices"}
            assert client.post("/api/sessions/default/control", json=body).status_code == 200
        page, console = open_page(printed)
        assert "token=" not in page.url  # the page removed it from the address bar
        wait_rows(page, 50)
        wait_body(page, "viewer-token")
        page.goto(server.base + "/")  # no token: the cookie carries it
        page.wait_for_selector("body[data-ready='1']")
        wait_rows(page, 50)
        page.get_by_test_id("disturbance-button").click()  # an API call that changes state
        page.wait_for_function("window.iwipLab.events.some((e) => e.kind === 'push')", timeout=20_000)
        assert console.errors == []
        other = browser.new_context()
        try:
            assert other.new_page().goto(server.base + "/").status == 401  # no cookie, no token
        finally:
            other.close()
    finally:
        server.stop()


def test_speed_and_single_step(lab: LabServer, open_page: Any) -> None:
    """The speed selector sets the session's speed factor; paused, Step advances one control step."""
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    page, console = open_page(url(lab, sid))
    wait_rows(page, 50)
    page.get_by_test_id("run-speed").select_option("2")
    info = wait_server(lab, sid, lambda i: i["speed"] == 2.0)
    assert info["state"] == "running"
    page.get_by_test_id("run-pause").click()
    step = wait_server(lab, sid, lambda i: i["state"] == "paused")["step"]
    page.get_by_test_id("run-step").click()
    wait_server(lab, sid, lambda i: i["step"] == step + 1)
    page.get_by_test_id("run-step").click()
    wait_server(lab, sid, lambda i: i["step"] == step + 2)
    assert console.errors == []


def test_a_deleted_session_says_so(lab: LabServer, open_page: Any) -> None:
    """When its session is deleted, the page says so and stops reconnecting."""
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    page, console = open_page(url(lab, sid))
    wait_rows(page, 50)
    with lab.client() as client:
        assert client.delete(f"/api/sessions/{sid}").status_code == 204
    CREATED.remove((lab, sid))
    banner = page.get_by_test_id("diverged-banner")
    banner.wait_for(state="visible", timeout=20_000)
    assert "gone" in banner.inner_text()
    assert not page.get_by_test_id("banner-reset").is_visible()
    assert console.errors == []


def test_csv_options_export_a_range_one_row_in_n_and_the_columns_ticked(lab: LabServer, open_page: Any) -> None:
    """The page offers the API's options: the plots' window or a range, one row in n, columns."""
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    page, console = open_page(url(lab, sid))
    wait_rows(page, 600)
    page.get_by_test_id("run-pause").click()
    info = wait_server(lab, sid, lambda i: i["state"] == "paused")
    page.locator("[data-testid=csv-options] summary").click()
    page.get_by_test_id("csv-range-range").check()
    page.get_by_test_id("csv-t0").fill("0.1")
    page.get_by_test_id("csv-t1").fill("0.5")
    page.get_by_test_id("csv-every").fill("10")
    for name in COLUMNS:
        if name not in ("t", "theta1"):
            page.get_by_test_id(f"csv-col-{name}").uncheck()
    with page.expect_download() as dl:
        page.get_by_test_id("csv-download").click()
    assert re.fullmatch(r"iwip-sim-s1-case1-astw-[\d-]+_\d{6}\.csv", dl.value.suggested_filename)
    rows = list(csv.reader(io.StringIO(dl.value.path().read_text())))
    assert rows[0] == ["t [s]", "theta1 [rad]"]
    dt = info["dt"]
    assert [round(float(r[0]) / dt) for r in rows[1:]] == list(range(round(0.1 / dt), round(0.5 / dt) + 1, 10))
    page.get_by_test_id("csv-range-window").check()  # the plots' window: its last row is the run's last
    with page.expect_download() as dl2:
        page.get_by_test_id("csv-download").click()
    last = list(csv.reader(io.StringIO(dl2.value.path().read_text())))[-1]
    assert abs(float(last[0]) - (info["step"] - 1) * dt) < 10 * dt
    assert console.errors == []
