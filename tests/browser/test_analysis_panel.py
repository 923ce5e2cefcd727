"""The stability panel in Debian's Chromium: poles drawn, margin equal to the API's, live on a slider move."""

from __future__ import annotations

from typing import Any

import pytest

from .conftest import LabServer, new_session, shot
from .test_lab import url


def _api_margin(lab: LabServer, sid: str) -> dict[str, Any]:
    with lab.client() as client:
        r = client.get(f"/api/sessions/{sid}/analysis")
        assert r.status_code == 200, r.text
        return dict(r.json()["margin"])


def _shown(page: Any) -> tuple[float, float]:
    abs_ = page.get_by_test_id("analysis-margin-abs").get_attribute("data-value")
    pct = page.get_by_test_id("analysis-margin-pct").get_attribute("data-value")
    return float(str(abs_)), float(str(pct))


def test_panel_margin_follows_alpha1_and_equals_the_api(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s2", reading="lab-choices")  # the preset as it is: 200 % > margin
    page, console = open_page(url(lab, sid))
    page.wait_for_selector("[data-testid=analysis-panel][data-version]", timeout=15_000)
    before = _api_margin(lab, sid)
    assert _shown(page) == pytest.approx((before["dI_max"], before["percent_of_I_model"]))
    assert page.get_by_test_id("analysis-now").inner_text().endswith("unstable")
    assert "wrong sign" in page.get_by_test_id("analysis-sigma-gain").inner_text()
    # the planes are drawn: some non-white pixels on each canvas
    inked = page.evaluate(
        """() => ['analysis-s-plane', 'analysis-z-plane'].map((id) => {
          const c = document.querySelector(`[data-testid=${id}]`);
          const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
          let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++;
          return n; })"""
    )
    assert all(n > 200 for n in inked), inked
    # move alpha1 with the numeric entry (the slider's twin): the panel shows the API's new margin
    version = int(page.get_by_test_id("analysis-panel").get_attribute("data-version") or 0)
    entry = page.get_by_test_id("param-alpha1-value")
    entry.fill("0.4")
    entry.press("Enter")
    page.wait_for_function(
        f"Number(document.querySelector('[data-testid=analysis-panel]').dataset.version) > {version}"
        " && Number(document.querySelector('[data-testid=analysis-margin-abs]').dataset.value) > 0.3",
        timeout=10_000,
    )
    after = _api_margin(lab, sid)
    assert after["dI_max"] == pytest.approx(0.4)
    assert _shown(page) == pytest.approx((after["dI_max"], after["percent_of_I_model"]))
    assert page.get_by_test_id("analysis-now").inner_text().endswith(": stable")
    assert "wrong sign" not in page.get_by_test_id("analysis-sigma-gain").inner_text()
    # and with the slider itself: a keyboard step moves alpha1 and the panel follows the API again
    slider = page.get_by_test_id("param-alpha1")
    slider.focus()
    slider.press("PageDown")
    page.wait_for_function(
        "Math.abs(Number(document.querySelector('[data-testid=analysis-margin-abs]').dataset.value) - 0.4) > 1e-6",
        timeout=10_000,
    )
    page.wait_for_timeout(500)  # let the debounced refresh settle
    final = _api_margin(lab, sid)
    assert final["dI_max"] != pytest.approx(0.4)
    assert _shown(page) == pytest.approx((final["dI_max"], final["percent_of_I_model"]))
    # the reading selector restarts the session under paper-alpha1: the panel shows alpha1 = 0.4 again
    page.get_by_test_id("reading-select").select_option("paper-alpha1")
    page.wait_for_function(
        "Math.abs(Number(document.querySelector('[data-testid=analysis-margin-abs]').dataset.value) - 0.4) < 1e-9",
        timeout=10_000,
    )
    assert _shown(page) == pytest.approx((0.4, _api_margin(lab, sid)["percent_of_I_model"]))
    page.get_by_test_id("analysis-panel").scroll_into_view_if_needed()
    shot(page, "analysis-panel", "analysis-panel")
    assert console.errors == []


def test_panel_turns_red_for_theta_1e_6_and_labels_what_each_figure_assumes(lab: LabServer, open_page: Any) -> None:
    """sim-s1-case1 converges: verified (green); Theta = 1e-6 from another client: the verdict the API gives, red."""
    sid = new_session(lab, preset="sim-s1-case1", reading="remark7-plant")
    page, console = open_page(url(lab, sid))
    page.wait_for_selector("[data-testid=analysis-panel][data-version]", timeout=15_000)
    verdict = page.get_by_test_id("analysis-verdict")
    assert verdict.get_attribute("data-verdict") == "verified"
    assert page.get_by_test_id("analysis-panel").get_attribute("data-state") == "stable"
    label = page.get_by_test_id("analysis-linear-label").inner_text()
    assert "linearised at the upright: cannot see the switching gains" in label
    assert "sampled at dt = 0.001 s" in page.get_by_test_id("analysis-panel").inner_text()
    assert "verified by a 5 s run" in page.get_by_test_id("analysis-panel").inner_text()
    with lab.client() as client:
        r = client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.Theta": 1e-6})
        assert r.status_code == 200, r.text
        page.wait_for_function(
            "document.querySelector('[data-testid=analysis-verdict]').dataset.verdict !== 'verified'", timeout=10_000
        )
        api = client.get(f"/api/sessions/{sid}/analysis").json()
    assert api["verdict"] in ("not verified", "unstable")
    assert verdict.get_attribute("data-verdict") == api["verdict"]
    assert page.get_by_test_id("analysis-panel").get_attribute("data-state") in ("unstable", "not-verified")
    colour = verdict.evaluate("(e) => getComputedStyle(e).color")
    assert colour == "rgb(201, 42, 42)", colour
    reasons = page.get_by_test_id("analysis-verdict-reasons").inner_text()
    assert "reaching at the initial condition" in reasons and "fell" in reasons
    assert page.get_by_test_id("analysis-reaching").get_attribute("class") == "bad"
    page.get_by_test_id("analysis-panel").scroll_into_view_if_needed()
    shot(page, "analysis-panel-theta-1e-6", "analysis-panel")
    assert console.errors == []


def test_the_panel_says_what_it_shows_and_cannot_see_ticks_its_planes_and_does_not_apply_once_fallen(
    lab: LabServer, open_page: Any
) -> None:
    """In a student's words: a summary, what it cannot see (local, linearised, equivalent
    control), ticked planes; after a 40 N push the pendulum falls: "does not apply"."""
    sid = new_session(lab, preset="exp2-stw", reading="lab-choices", start=True, speed=2.0, params={"push.t": "inf"})
    page, console = open_page(url(lab, sid))
    page.wait_for_selector("[data-testid=analysis-panel][data-version]", timeout=15_000)
    panel = page.get_by_test_id("analysis-panel")
    summary = page.get_by_test_id("analysis-summary")
    assert summary.get_attribute("data-applies") == "true" and "upright" in summary.inner_text()
    assert "Jacobian" not in summary.inner_text()  # the author's words are under the expert's details
    limits = page.get_by_test_id("analysis-limits").text_content() or ""
    assert all(word in limits for word in ("Local", "Linearised", "Equivalent control", "chattering")), limits
    s_ticks = [float(v) for v in (page.get_by_test_id("analysis-s-plane").get_attribute("data-ticks") or "").split(",")]
    z_ticks = [float(v) for v in (page.get_by_test_id("analysis-z-plane").get_attribute("data-ticks") or "").split(",")]
    assert z_ticks == [-1.0, 0.0, 1.0] and {-1.0, 1.0} <= set(s_ticks)
    with lab.client() as client:
        eig = client.get(f"/api/sessions/{sid}/analysis").json()["eigenvalues"]
    biggest = max(max(abs(z["re"]), abs(z["im"])) for z in eig)
    assert max(s_ticks) * 10 > biggest  # the ticks reach the decade of the largest pole
    page.get_by_test_id("param-k2-value").fill("0.002")
    page.get_by_test_id("param-k2-value").press("Enter")
    page.wait_for_function("window.iwipLab.config['controller.stw.k2'] === 0.002", timeout=15_000)
    page.get_by_test_id("disturbance-force").fill("40")
    page.get_by_test_id("disturbance-button").click()
    page.wait_for_function("window.iwipLab.status && window.iwipLab.status.fallen", timeout=60_000)
    page.wait_for_function(
        "document.querySelector('[data-testid=analysis-panel]').dataset.state === 'not-applicable'", timeout=15_000
    )
    assert summary.inner_text().startswith("Does not apply: the pendulum has fallen")
    assert "does not apply" in page.get_by_test_id("analysis-verdict").inner_text()
    page.get_by_test_id("run-reset").click()  # back at the upright: it applies again
    page.wait_for_function(
        "document.querySelector('[data-testid=analysis-panel]').dataset.state !== 'not-applicable'", timeout=15_000
    )
    assert panel.get_attribute("data-state") in ("stable", "unstable", "not-verified")
    assert console.errors == []
