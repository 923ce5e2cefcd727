"""Plots that are the main thing (issue 30, point 4 and 6): big enough at every size, above
the fold on a tablet, beside a gain on a phone (the Plots / 3D / Gains switcher), no text
under 12 px, and theta1 drawn over its noisy reference on a testbed preset."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from .conftest import LabServer, shot, stubbed_3d_page

# each plot's data area (uPlot's overlay: the area inside the axes), viewport px
DATA_AREAS_JS = """() => [...document.querySelectorAll('#plots .plot')].map((p) => {
  const b = p.querySelector('.u-over').getBoundingClientRect();
  const hit = document.elementFromPoint(b.left + b.width / 2, b.top + b.height / 2);
  return [p.dataset.testid, b.top, b.bottom, b.height, !!hit && p.contains(hit)];
})"""

# every rendered text node's font size (px) under 12: [text, px]
SMALL_TEXT_JS = """() => {
  const out = [];
  const walk = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  while (walk.nextNode()) {
    const node = walk.currentNode, e = node.parentElement;
    if (!node.textContent.trim() || !e.checkVisibility()) continue;
    const px = parseFloat(getComputedStyle(e).fontSize);
    if (px < 12) out.push([node.textContent.trim().slice(0, 30), px]);
  }
  return out;
}"""

FRAMES_JS = "() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))"


@pytest.fixture(scope="module")
def page(browser: Any, lab: LabServer) -> Iterator[Any]:
    """One page on a running exp1-stw session (the testbed: noisy sensors), the 3D stubbed."""
    with lab.client() as client:
        r = client.post("/api/sessions", json={"preset": "exp1-stw", "start": True})
        assert r.status_code == 201, r.text
        sid = str(r.json()["id"])
    with stubbed_3d_page(browser, lab, sid, 1280, 720) as pg:
        yield pg
    with lab.client() as client:
        client.delete(f"/api/sessions/{sid}")


def _at(page: Any, width: int, height: int) -> list[list[Any]]:
    page.set_viewport_size({"width": width, "height": height})
    page.evaluate(FRAMES_JS)
    page.evaluate("() => window.scrollTo(0, 0)")
    page.evaluate(FRAMES_JS)
    return list(page.evaluate(DATA_AREAS_JS))


def test_at_1280x720_every_plot_s_data_area_is_at_least_160_px_and_theta1_and_tau_are_on_screen(page: Any) -> None:
    areas = _at(page, 1280, 720)
    shot(page, "plots-first-1280x720")
    assert len(areas) == 6, areas
    small = [(tid, round(h)) for tid, _, _, h, _ in areas if h < 160]
    assert small == [], f"data areas under 160 px: {small}"
    for tid, top, bottom, _, shown in areas:
        if tid in ("plot-theta1", "plot-tau"):
            assert 0 <= top and bottom <= 720 and shown, (tid, top, bottom, shown)
    assert page.evaluate("window.scrollY") == 0


@pytest.mark.parametrize("size", [(1100, 800), (768, 1024)])
def test_on_a_tablet_a_plot_is_above_the_fold(page: Any, size: tuple[int, int]) -> None:
    width, height = size
    areas = _at(page, width, height)
    shot(page, f"plots-first-{width}x{height}")
    theta1 = next(a for a in areas if a[0] == "plot-theta1")
    _, top, bottom, h, shown = theta1
    assert 0 <= top and bottom <= height and shown, theta1
    assert h >= 120, theta1


def test_on_a_phone_the_gains_view_puts_a_gain_slider_and_the_theta1_plot_on_one_screen(page: Any) -> None:
    _at(page, 390, 844)
    switcher = page.get_by_test_id("phone-views")
    assert switcher.is_visible()
    page.get_by_test_id("phone-view-gains").click()
    page.wait_for_selector("[data-testid=phone-view-gains][aria-pressed=true]")
    page.evaluate(FRAMES_JS)
    shot(page, "plots-first-390x844-gains")
    for scroll in (0, 400):  # the plots stay pinned while the sliders scroll under them
        page.evaluate(f"() => window.scrollTo(0, {scroll})")
        page.evaluate(FRAMES_JS)
        theta1 = next(a for a in page.evaluate(DATA_AREAS_JS) if a[0] == "plot-theta1")
        _, top, bottom, h, shown = theta1
        assert 0 <= top and bottom <= 844 and shown and h >= 120, (scroll, theta1)
        sliders = page.evaluate(
            """() => [...document.querySelectorAll('#params input[type=range]')].map((e) => {
                 const b = e.getBoundingClientRect();
                 const hit = document.elementFromPoint(b.left + b.width / 2, b.top + b.height / 2);
                 return [b.top, b.bottom, hit === e];
               })"""
        )
        on_screen = [s for s in sliders if s[0] >= 0 and s[1] <= 844 and s[2]]
        assert on_screen, f"scrolled {scroll} px: no gain slider on screen with the plot: {sliders}"
    # Plots: the plots first, the 3D hidden on purpose; 3D: the 3D back, first
    page.get_by_test_id("phone-view-plots").click()
    page.evaluate(FRAMES_JS)
    assert page.locator("#stage").get_attribute("hidden") is not None
    theta1 = next(a for a in _at(page, 390, 844) if a[0] == "plot-theta1")
    assert 0 <= theta1[1] and theta1[2] <= 844 and theta1[3] >= 120, theta1
    page.get_by_test_id("phone-view-3d").click()
    page.wait_for_selector("#stage:not([hidden])")
    # not a phone: no switcher, everything shown
    page.set_viewport_size({"width": 1280, "height": 720})
    page.wait_for_selector("[data-testid=phone-views]", state="hidden")


@pytest.mark.parametrize("size", [(1280, 720), (1100, 800), (390, 844), (1920, 1080)])
def test_no_text_is_under_12_px(page: Any, size: tuple[int, int]) -> None:
    _at(page, *size)
    small = page.evaluate(SMALL_TEXT_JS)
    assert small == [], f"{size}: {len(small)} text nodes under 12 px, e.g. {small[:10]}"


def test_theta1_is_drawn_over_its_lighter_reference(page: Any) -> None:
    """uPlot draws series in order: θ1 after θ1d, θ1d's stroke translucent and thinner."""
    series = page.evaluate(
        """() => window.iwipLab.plots.byId.theta1.u.series.slice(1).map((s) => [s.label, s._stroke ?? s.stroke, s.width])"""
    )
    labels = [label for label, _, _ in series]
    assert labels.index("θ1") > labels.index("θ1d"), labels
    ref = series[labels.index("θ1d")]
    main = series[labels.index("θ1")]
    assert str(ref[1]).startswith("rgba(") and float(str(ref[1]).rstrip(")").split(",")[-1]) < 0.6, ref
    assert ref[2] < main[2], (ref, main)
