"""The smaller items of issue 30, point 10, that are behaviour: the keyboard (skip links, a
tool takes the focus and closes on Escape), a disabled "Resume from here" that looks
disabled, units on the A|B deltas, a log slider's Home key and step, one marker per drag
(push by mouse), no markers of a discarded future after a fork, exp2's scheduled push marked,
a pending "at reset" change marked, "not yet" settling without a unit."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from typing import Any

import pytest

from .conftest import LabServer, session_info, stubbed_3d_context, stubbed_3d_page

ACCENT = "rgb(194, 65, 12)"  # --warn of web/css/lab.css: an enabled accent button's background


@pytest.fixture(scope="module")
def sid(lab: LabServer) -> Iterator[str]:
    """A running sim-s1-case1 session (the ASTW: its mu is a live log-scale gain, k1(0) applies at reset)."""
    with lab.client() as client:
        r = client.post("/api/sessions", json={"preset": "sim-s1-case1", "start": True})
        assert r.status_code == 201, r.text
        session = str(r.json()["id"])
    yield session
    with lab.client() as client:
        client.delete(f"/api/sessions/{session}")


@pytest.fixture(scope="module")
def page(browser: Any, lab: LabServer, sid: str) -> Iterator[Any]:
    with stubbed_3d_page(browser, lab, sid, 1440, 900) as pg:
        yield pg


def test_the_first_tab_stops_are_skip_links_and_a_tool_takes_the_focus_and_closes_on_escape(page: Any) -> None:
    page.evaluate("() => { document.activeElement?.blur(); window.scrollTo(0, 0); }")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.textContent") == "Skip to the run controls"
    assert page.evaluate("document.activeElement.getBoundingClientRect().top") >= 0  # shown when focused
    page.keyboard.press("Enter")
    page.wait_for_function("document.activeElement.id === 'status'")
    page.keyboard.press("Tab")  # from the run card on: its first control, the Start or Pause button
    assert page.evaluate("!!document.activeElement.closest('#status')")
    page.get_by_test_id("tool-compare").click()
    page.wait_for_function("document.getElementById('drawer').contains(document.activeElement)")
    page.keyboard.press("Escape")
    page.wait_for_selector("#drawer", state="hidden")
    assert page.evaluate("document.activeElement.dataset.testid") == "tool-compare"


def test_a_disabled_resume_from_here_does_not_look_like_an_accent_button(page: Any, lab: LabServer, sid: str) -> None:
    page.wait_for_function("window.iwipLab.status && window.iwipLab.status.state === 'running'")
    resume = page.get_by_test_id("timeline-resume")
    assert resume.is_disabled()
    look = resume.evaluate("(e) => getComputedStyle(e).backgroundColor")
    push = page.get_by_test_id("disturbance-button").evaluate("(e) => getComputedStyle(e).backgroundColor")
    assert push == ACCENT and look != ACCENT, (push, look)


def test_the_a_b_deltas_carry_their_units(page: Any) -> None:
    page.get_by_test_id("scope-measure-toggle-theta1").click()
    try:
        text = page.get_by_test_id("scope-measure-theta1").inner_text()
        assert re.search(r"Δθ1 \S+ rad\b", text) and re.search(r"Δt \S+ s\b", text), text
        tau = page.get_by_test_id("scope-measure-tau").inner_text()
        assert re.search(r"Δτ \S+ N m\b", tau), tau
    finally:
        page.get_by_test_id("scope-measure-toggle-theta1").click()


def test_home_does_not_jump_a_live_log_gain_and_a_step_is_a_few_percent(page: Any, lab: LabServer, sid: str) -> None:
    key = "controller.astw.mu"
    before = float(session_info(lab, sid)["config"][key])
    slider = page.get_by_test_id("param-mu")
    slider.focus()
    slider.press("Home")  # would set mu to the slider's minimum at once
    slider.press("ArrowRight")  # one step: the value the server gets next
    page.wait_for_function("([k, b]) => window.iwipLab.config[k] !== b", arg=[key, before], timeout=30_000)
    after = float(session_info(lab, sid)["config"][key])
    assert 1.0 < after / before < 1.01, (before, after)  # one step up from where it was, not from the bottom
    # the slider's track: about 3 % per pixel (a log range of two decades, was six)
    width = slider.bounding_box()["width"]
    lo, hi = page.evaluate("() => { const r = window.iwipLab.gainRange('controller.astw.mu'); return [r.lo, r.hi]; }")
    assert (hi / lo) ** (1 / width) < 1.05, (lo, hi, width)


def test_a_drag_is_one_marker(page: Any) -> None:
    """The events a push by mouse makes (one per drag update, then the release) as the stream
    carries them: one marker, at the drag's start, its peak force in the text."""
    n0 = page.evaluate("window.iwipLab.plots.markers.length")
    page.evaluate(
        """() => { const p = window.iwipLab.plots;
          for (const [t, f] of [[1.0, 3.5], [1.05, 5.25], [1.1, 4.0], [1.2, 0.0]])
            p.addEvent({ kind: 'push', t, step: Math.round(t * 1000), changes: { 'perturb.force': f, 'perturb.height': 0.15 } }); }"""
    )
    drags = page.evaluate("window.iwipLab.plots.markers.filter((m) => m.kind === 'drag').map((m) => [m.t, m.text])")
    assert page.evaluate("window.iwipLab.plots.markers.length") == n0 + 1
    assert drags[-1][0] == 1.0 and "5.25 N" in drags[-1][1], drags


def test_a_pending_at_reset_change_is_marked_until_the_reset(page: Any, lab: LabServer, sid: str) -> None:
    row = page.locator("#params .param[data-key='controller.astw.k1_0']")
    badge = row.locator(".badge.at-reset")
    assert badge.text_content() == "at reset"
    field = page.get_by_test_id("param-k1_0-value")
    now = float(field.input_value())
    field.fill(str(now * 1.5))
    field.press("Enter")
    pending = "(want) => document.querySelector('#params .param[data-key=\"controller.astw.k1_0\"]').classList.contains('pending') === want"
    page.wait_for_function(pending, arg=True)
    assert "pending" in badge.text_content()
    page.get_by_test_id("run-reset").click()
    page.wait_for_function(pending, arg=False)
    assert badge.text_content() == "at reset"
    assert session_info(lab, sid)["config"]["controller.astw.k1_0"] == pytest.approx(now * 1.5)


def test_settling_not_yet_has_no_unit(page: Any) -> None:
    page.wait_for_function("window.iwipLab.status && window.iwipLab.status.metrics")
    shown = page.evaluate(
        "() => [document.getElementById('metrics-settling').textContent, document.getElementById('metrics-settling').nextElementSibling.hidden]"
    )
    assert shown[1] == (shown[0] == "not yet"), shown


def test_after_a_fork_the_discarded_future_s_markers_go(page: Any, lab: LabServer, sid: str) -> None:
    with lab.client() as client:
        r = client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.00012})
        assert r.status_code == 200, r.text
        t_set = float(r.json()["t"])
    page.wait_for_function(
        "(t) => window.iwipLab.plots.markers.some((m) => m.kind === 'set' && Math.abs(m.t - t) < 0.05)", arg=t_set
    )
    with lab.client() as client:
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "pause"}).status_code == 200
        r = client.post(f"/api/sessions/{sid}/fork", json={"t": t_set / 2, "start": False})
        assert r.status_code == 200, r.text
    page.wait_for_function("(t) => window.iwipLab.plots.markers.every((m) => m.t <= t + 1e-6)", arg=t_set / 2)


def test_exp2_s_scheduled_push_is_marked(browser: Any, lab: LabServer) -> None:
    with lab.client() as client:
        r = client.post("/api/sessions", json={"preset": "exp2-astw"})
        assert r.status_code == 201, r.text
        session = str(r.json()["id"])
    ctx = stubbed_3d_context(browser, lab, 1440, 900)
    try:
        pg = ctx.new_page()
        pg.goto(f"{lab.base}/?session={session}")
        pg.wait_for_selector("body[data-ready='1']", timeout=60_000)
        pg.wait_for_function("window.iwipLab.plots.markers.some((m) => m.kind === 'scheduled')")
        marker = pg.evaluate("window.iwipLab.plots.markers.find((m) => m.kind === 'scheduled')")
        assert marker["t"] == 20.0 and "8 N" in marker["text"], marker
    finally:
        ctx.close()
        with lab.client() as client:
            client.delete(f"/api/sessions/{session}")


def test_a_preset_saved_since_the_page_loaded_is_in_the_menu_without_a_reload(page: Any, lab: LabServer) -> None:
    """Saved by this browser elsewhere (an import into its other session, as the wizard's save
    adds one to GET /api/presets): the menu lists it when it is opened."""
    text = 'title = "saved later"\nextends = "_sim-astw"\n[set]\n"controller.astw.omega1" = 91.0\n[source]\n"controller.astw.omega1" = "assumption: a try"\n'
    with lab.client() as client:
        other = client.post("/api/sessions", json={}).json()["id"]
        try:
            r = client.post(
                f"/api/sessions/{other}/import", json={"preset": {"name": "saved-later", "toml": text}, "start": False}
            )
            assert r.status_code == 200, r.text
            name = r.json()["imported"]["name"]
        finally:
            client.delete(f"/api/sessions/{other}")
    menu = page.get_by_test_id("preset-select")
    assert name not in menu.locator("option").evaluate_all("(os) => os.map((o) => o.value)")
    chosen = menu.input_value()
    menu.focus()
    page.wait_for_function(
        "(n) => [...document.querySelectorAll('[data-testid=preset-select] option')].some((o) => o.value === n)",
        arg=name,
    )
    assert menu.input_value() == chosen  # the session's preset still selected


def test_units_beside_the_greek_symbols_are_written_as_in_print(page: Any) -> None:
    units = page.evaluate(
        "() => Object.fromEntries([...document.querySelectorAll('#params .param')].map((r) => [r.dataset.key, r.querySelector('.param-unit').textContent]))"
    )
    assert units["controller.astw.Theta"] == "kg m²", units
    assert not any("^" in u or "sqrt" in u for u in units.values()), units


def stored_run(lab: LabServer, session: str) -> dict[str, Any]:
    """Step ``session`` a little and reset it: the run it stores (once the library's writer has it)."""
    with lab.client() as client:
        for body in ({"action": "pause"}, {"action": "step", "steps": 50}, {"action": "reset"}):
            assert client.post(f"/api/sessions/{session}/control", json=body).status_code == 200
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            runs = [r for r in client.get("/api/runs").json() if r["session"] == session and r["state"] == "stored"]
            if runs:
                return dict(runs[0])
            time.sleep(0.1)
    raise AssertionError(f"no stored run of {session}")


def test_runs_are_named_readably_and_the_shared_default_s_runs_are_marked(page: Any, lab: LabServer, sid: str) -> None:
    """Not "sim-s1-case1 astw": the preset, the controller's title, the start time; the default
    session's run, listed to every browser, says it is shared (this browser's own does not)."""
    mine, shared = stored_run(lab, sid), stored_run(lab, "default")
    page.get_by_test_id("tool-runs").click()
    page.get_by_test_id(f"runs-row-{shared['id']}").wait_for()
    name = page.get_by_test_id(f"runs-name-{mine['id']}").input_value()
    assert re.fullmatch(
        r"sim-s1-case1 · Adaptive super-twisting \(ASTW, the paper's\) · \d{4}-\d\d-\d\d \d\d:\d\d UTC", name
    )
    assert page.get_by_test_id(f"runs-shared-{mine['id']}").count() == 0
    badge = page.get_by_test_id(f"runs-shared-{shared['id']}")
    assert badge.inner_text() == "shared" and "shared default session" in (badge.get_attribute("title") or "")
    page.keyboard.press("Escape")
