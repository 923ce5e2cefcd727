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
