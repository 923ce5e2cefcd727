"""The page at phone, tablet, laptop and desktop sizes; accessibility (axe-core); offline docs.

Issue 11, items 1 and 7. One page (3D shown) goes through five viewports in three states
(no tool open, the wizard walking, a comparison shown). At each, every control that carries a
``data-testid`` (collected from the DOM, so controls added later are covered) is scrolled into
view and passes Playwright's actionability checks (visible, stable, not covered, enabled for a
click), lies within the viewport's width, and the page has no horizontal scroll. Screenshots go
to ``artifacts/screenshots/layout-*.png`` (git-ignored). axe-core (``web/node_modules``) finds
no serious or critical violation in any state.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest

from sim_core.config.values import REGISTRY

from .conftest import ROOT, LabServer, open_tool, shot, stubbed_3d_context, wait_rows

VIEWPORTS = ((390, 844), (768, 1024), (1100, 800), (1280, 720), (1920, 1080))
AXE = ROOT / "web" / "node_modules" / "axe-core" / "axe.min.js"
CONTROL_TAGS = "button, a[href], input, select, textarea, iframe, summary, [tabindex]"

# Controls with a data-testid, in the page: [testid, visible, why-not-rendered]. A control that
# is not rendered must be hidden on purpose (the `hidden` attribute on it or an ancestor, or a
# closed <details>); anything else (e.g. a media query hiding it) is a layout bug.
CONTROLS_JS = """([within, tags]) => [...document.querySelectorAll(within)].flatMap((c) => [...c.querySelectorAll('[data-testid]')])
  .filter((e) => e.matches(tags))
  .map((e) => {
    const rendered = e.checkVisibility({ visibilityProperty: true, opacityProperty: false });
    const hiddenBy = e.closest('[hidden]');
    const closed = e.closest('details:not([open])');
    const why = hiddenBy ? `hidden: ${hiddenBy.id || hiddenBy.dataset.testid || hiddenBy.tagName}`
      : closed && !e.matches('summary') ? 'closed details' : '';
    return [e.dataset.testid, rendered, why, e.disabled === true];
  })"""

# each control scrolled into view in turn: where it lies, and any ancestor it scrolled sideways
BOXES_JS = """(ids) => ids.map((id) => {
  const e = document.querySelector(`[data-testid="${id}"]`);
  e.scrollIntoView({ block: 'nearest', inline: 'nearest' });
  const b = e.getBoundingClientRect();
  let sideways = null;
  for (let p = e.parentElement; p; p = p.parentElement) if (p.scrollLeft > 0) sideways = p.id || p.className;
  return [id, b.left, b.right, b.width, b.height, sideways];
})"""


# panels whose content is wider than they are (cut, or scrolled sideways inside)
WIDE_JS = """() => [...document.querySelectorAll('.card, .plots-area, #controls, #drawer, .topbar')]
  .filter((e) => e.checkVisibility() && e.scrollWidth > e.clientWidth + 1)
  .map((e) => `${e.id || e.dataset.testid || e.className}: ${e.scrollWidth} > ${e.clientWidth} px`)"""


def _url(lab: LabServer, sid: str) -> str:
    return f"{lab.base}/?session={sid}"


@pytest.fixture(scope="module")
def page(browser: Any, lab: LabServer) -> Iterator[Any]:
    """One page on its own running session, 3D shown, at the first viewport."""
    with lab.client() as client:  # not new_session: its sessions go after each test
        r = client.post("/api/sessions", json={"preset": "sim-s1-case1", "start": True})
        assert r.status_code == 201, r.text
        sid = str(r.json()["id"])
    ctx = stubbed_3d_context(browser, lab, *VIEWPORTS[0])
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(_url(lab, sid))
    pg.wait_for_selector("body[data-ready='1']", timeout=20_000)
    pg.wait_for_selector("#wizard[data-ready='1']", state="attached", timeout=20_000)
    wait_rows(pg, 30)
    with lab.client() as client:  # a paused run: the page idles between checks
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "pause"}).status_code == 200
    yield pg
    assert errors == []
    ctx.close()
    with lab.client() as client:
        client.delete(f"/api/sessions/{sid}")


def _controls(page: Any, within: str) -> list[tuple[str, bool]]:
    """(testid, enabled) of every rendered control in ``within``; fails on one not rendered
    without a reason."""
    found = page.evaluate(CONTROLS_JS, [within, CONTROL_TAGS])
    unexplained = [tid for tid, rendered, why, _ in found if not rendered and not why]
    assert not unexplained, f"controls not rendered, not hidden on purpose: {unexplained}"
    return [(tid, not disabled) for tid, rendered, _, disabled in found if rendered]


def _check_viewport(page: Any, width: int, height: int, state: str, within: str = "body") -> list[str]:
    """Every rendered data-testid control in ``within`` usable at this size; returns their ids."""
    page.set_viewport_size({"width": width, "height": height})
    page.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
    page.evaluate("() => window.scrollTo(0, 0)")
    shot(page, f"layout-{width}x{height}-{state}")
    over = page.evaluate("() => [document.documentElement.scrollWidth, document.documentElement.clientWidth]")
    assert over[0] <= over[1], f"{width}x{height} {state}: the page scrolls sideways ({over[0]} > {over[1]} px)"
    wide = page.evaluate(WIDE_JS)
    assert wide == [], f"{width}x{height} {state}: content wider than its panel: {wide}"
    controls = _controls(page, within)
    for tid, left, right, w, h, sideways in page.evaluate(BOXES_JS, [tid for tid, _ in controls]):
        where = f"{width}x{height} {state}: {tid}"
        assert w > 0 and h > 0, where
        assert left >= -0.5 and right <= width + 0.5, f"{where} outside the width: {left:.0f}-{right:.0f} px"
        assert sideways is None, f"{where} needs a sideways scroll of {sideways}"
    for tid, enabled in controls:
        item = page.locator(f"[data-testid='{tid}']").first
        # Playwright's actionability: attached, visible, stable, scrolled into view, receives
        # the pointer (nothing on top) and, for a click, enabled; trial=True checks, acts not
        if enabled:
            item.click(trial=True, timeout=20_000)
        else:
            item.hover(trial=True, timeout=20_000)
    return [tid for tid, _ in controls]


def _axe(page: Any) -> list[dict[str, Any]]:
    """axe-core's serious and critical violations on the page (the 3D frame's content excluded)."""
    if not page.evaluate("() => typeof window.axe === 'object'"):
        page.add_script_tag(path=str(AXE))
    result = page.evaluate(
        "async () => (await axe.run(document, { iframes: false, resultTypes: ['violations'] })).violations"
    )
    return [v for v in result if v.get("impact") in ("serious", "critical")]


def _summary(violations: list[dict[str, Any]]) -> str:
    return json.dumps(
        [{"id": v["id"], "help": v["help"], "nodes": [n["target"] for n in v["nodes"]][:8]} for v in violations],
        indent=1,
    )


def _wizard(page: Any) -> None:
    open_tool(page, "wizard")
    if page.get_by_test_id("wizard-start").is_visible():
        page.get_by_test_id("wizard-start").click()
    page.wait_for_selector("#params .param.wizard-unlocked", timeout=15_000)


def _compare(page: Any) -> None:
    open_tool(page, "compare")
    if page.get_by_test_id("compare-panel").get_attribute("data-state") != "done":
        for name in ("stw", "rise"):  # two runs are enough for the table and the plots
            page.get_by_test_id(f"compare-pick-{name}").set_checked(False)
        page.get_by_test_id("compare-duration").fill("3")
        page.get_by_test_id("compare-run").click()
        page.wait_for_selector("[data-testid=compare-panel][data-state=done]", timeout=30_000)


def _open_state(page: Any, state: str) -> None:
    """``main``: no tool open; ``wizard``: the wizard walking; ``compare``: a comparison shown."""
    if state == "main":
        page.evaluate("() => window.iwipLab.closeTool()")
    elif state == "wizard":
        _wizard(page)
    else:
        _compare(page)


@pytest.mark.parametrize("state", ["main", "wizard", "compare"])
def test_every_control_is_usable_at_every_viewport_without_sideways_scroll(page: Any, state: str) -> None:
    """No tool open (every control), then the wizard walking, then a comparison shown. With a
    tool open the controls column keeps its place and width, and below 1200 px (one column of
    areas beside or under the controls) only the drawer is new, so those passes check the top
    bar and the drawer, and from 1200 px also the 3D, the status and the plots, which move
    aside for the drawer (the comparison: the drawer, the rest is as with the wizard)."""
    _open_state(page, state)
    seen: set[str] = set()
    for width, height in VIEWPORTS:
        within = "body"
        if state == "wizard":
            within = ".topbar, #drawer" + (", #stage, #status, #plots-area" if width >= 1200 else "")
        elif state == "compare":
            within = "#drawer"
        seen.update(_check_viewport(page, width, height, state, within))
    if state == "main":
        assert {"controller-select", "run-start", "disturbance-button", "toggle-3d", "viewer-3d"} <= seen
    assert ("wizard-next" in seen) == (state == "wizard") and ("compare-run" in seen) == (state == "compare")


@pytest.mark.parametrize("state", ["main", "wizard", "compare"])
def test_axe_finds_no_serious_or_critical_violation(page: Any, state: str) -> None:
    page.set_viewport_size({"width": 1280, "height": 720})
    _open_state(page, state)
    bad = _axe(page)
    assert bad == [], f"axe-core, {state}:\n{_summary(bad)}"


def test_hidden_3d_gives_its_room_to_the_plots_and_the_gains_are_near_the_top(page: Any) -> None:
    page.evaluate("() => window.iwipLab.closeTool()")
    page.set_viewport_size({"width": 1280, "height": 720})
    page.evaluate("() => window.scrollTo(0, 0)")
    area = page.locator("#plots-area")
    shown = area.bounding_box()
    page.get_by_test_id("toggle-3d").click()
    try:
        page.wait_for_function("document.body.classList.contains('no-3d')")
        page.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
        hidden = area.bounding_box()
        stage = page.locator("#stage").bounding_box()
        shot(page, "layout-1280x720-no-3d")
        # the plots take the 3D's column: about twice as wide, the 3D card a header only
        assert hidden["width"] > 1.8 * shown["width"], (shown, hidden)
        assert stage["height"] < 60, stage
    finally:
        page.get_by_test_id("toggle-3d").click()
        page.wait_for_function("!document.body.classList.contains('no-3d')")
    # the first gain's slider is on the first screen, above the disturbance and export cards
    first = page.locator("#params input[type=range]").first.bounding_box()
    assert first["y"] + first["height"] < 720 * 0.75, first
    assert first["y"] < page.get_by_test_id("disturbance-button").bounding_box()["y"]


def test_the_wizard_shows_the_step_s_sliders_next_to_its_readout(page: Any) -> None:
    """At desktop sizes the readout and the step's unlocked sliders are on screen together."""
    _wizard(page)
    for width, height in ((1280, 720), (1920, 1080)):
        page.set_viewport_size({"width": width, "height": height})
        page.evaluate("() => window.scrollTo(0, 0)")
        page.get_by_test_id("wizard-readout").scroll_into_view_if_needed()
        page.locator("#params .param.wizard-unlocked input[type=range]").first.scroll_into_view_if_needed()
        readout = page.get_by_test_id("wizard-readout").bounding_box()
        slider = page.locator("#params .param.wizard-unlocked input[type=range]").first.bounding_box()
        for box in (readout, slider):
            assert 0 <= box["y"] and box["y"] + 20 <= height, (width, height, readout, slider)
        assert readout["x"] > slider["x"] + slider["width"], "the readout sits beside the sliders"
    # on a phone the tool comes above the controls, and the gains card follows it at once (the
    # Scenario card below them, not between the readout and its sliders)
    page.set_viewport_size({"width": 390, "height": 844})
    drawer = page.locator("#drawer").bounding_box()
    gains = page.locator("#gains").bounding_box()
    scenario = page.locator("#controls > section.card").first.bounding_box()
    assert 0 <= gains["y"] - (drawer["y"] + drawer["height"]) < 40, (drawer, gains)
    assert scenario["y"] > gains["y"] + gains["height"], (gains, scenario)


def test_slider_labels_are_the_schema_s_greek_symbols(page: Any, lab: LabServer) -> None:
    """Each slider's label is its ParamSpec's symbol (Greek as in the plots: α1, Θ, μ, ...)."""
    page.get_by_test_id("controller-select").select_option("astw")
    page.wait_for_selector("#params .param[data-key='controller.astw.omega1']")
    rows = page.evaluate(
        "() => [...document.querySelectorAll('#params .param')].map((r) => [r.dataset.key, r.querySelector('.param-symbol').textContent])"
    )
    assert rows and all(label == (REGISTRY.specs[key].symbol or key.split(".")[-1]) for key, label in rows), rows
    labels = dict(rows)
    expected = {"alpha1": "α1", "Theta": "Θ", "Upsilon": "Υ", "omega1": "ω1", "gamma1": "γ1", "mu": "μ"}
    for name, symbol in expected.items():
        assert labels[f"controller.astw.{name}"] == symbol
    # the plots write the same letters: theta1's θ and the sigma plot's ±μ band
    titles = page.locator(".plot-title").all_inner_texts()
    assert any("μ" in t for t in titles) and any("θ1" in t for t in titles), titles


def test_docs_and_redoc_load_offline(browser: Any, lab: LabServer) -> None:
    """/docs (Swagger UI) and /redoc render with every request answered by the lab itself."""
    ctx = browser.new_context()
    ctx.add_cookies([lab.browser_cookie()])
    outside: list[str] = []

    def only_local(route: Any) -> None:
        if route.request.url.startswith(lab.base):
            route.continue_()
        else:
            outside.append(route.request.url)
            route.abort()

    ctx.route("**/*", only_local)
    try:
        pg = ctx.new_page()
        pg.goto(lab.base + "/docs")
        pg.wait_for_selector(".swagger-ui .info .title:has-text('IWIP Lab')", timeout=20_000)
        pg.wait_for_selector(".swagger-ui .opblock", timeout=20_000)  # the operations, from /openapi.json
        shot(pg, "docs-offline")
        pg.goto(lab.base + "/redoc")
        pg.wait_for_selector("h1:has-text('IWIP Lab')", timeout=20_000)
        pg.get_by_text("/api/sessions/{session_id}/params").first.wait_for(timeout=20_000)
        shot(pg, "redoc-offline")
        assert outside == [], f"the docs asked outside the lab: {outside}"
    finally:
        ctx.close()


def test_the_open_tool_survives_a_reload_and_the_close_button_closes_it(page: Any) -> None:
    page.set_viewport_size({"width": 1280, "height": 720})
    open_tool(page, "compare")
    page.reload()
    page.wait_for_selector("body[data-ready='1']", timeout=20_000)
    page.wait_for_selector("#drawer[data-tool='compare']:not([hidden])", timeout=20_000)
    assert page.get_by_test_id("tool-compare").get_attribute("aria-expanded") == "true"
    assert page.evaluate("document.body.classList.contains('drawer-open')")
    page.get_by_test_id("drawer-close").click()
    page.wait_for_selector("#drawer", state="hidden")
    assert page.get_by_test_id("tool-compare").get_attribute("aria-expanded") == "false"
    assert not page.evaluate("document.body.classList.contains('drawer-open')")


def test_on_a_phone_opening_a_tool_brings_it_into_view(page: Any) -> None:
    page.set_viewport_size({"width": 390, "height": 844})
    page.evaluate("() => { window.iwipLab.closeTool(); window.scrollTo(0, 0); }")
    page.get_by_test_id("tool-compare").click()
    page.wait_for_selector("#drawer[data-tool='compare']:not([hidden])")
    top = page.locator("#drawer").bounding_box()["y"]
    assert page.evaluate("window.scrollY") > 0 and 0 <= top < 844 / 2, top


# laptop screens: the wizard's user sees the plots react while moving the sliders it unlocks
SHORT_SCREENS = ((1280, 720), (1366, 768), (1440, 900))
# tall desktop screens (>= 1000 px): the same, the 3D staying in view
TALL_SCREENS = ((1600, 1000), (1920, 1080), (2560, 1440))
PLOTS_SEEN = ("theta1", "tau")  # the angle and the control (torque) plot
MIN_PLOT_PX = 120


def _min_plot_px(height: int) -> int:
    """A canvas's least height (px) on a screen ``height`` px tall: 120 on a short one; on a
    tall one 160, or 18 % of the screen where that is more (the plots grow with the screen)."""
    return MIN_PLOT_PX if height < 1000 else max(160, round(0.18 * height))


# a box (viewport px) of each plot's canvas and each unlocked slider, and whether the page shows
# it (or, for a canvas, uPlot's overlay beside it) at its centre, not covered by anything nor
# cut by the controls column's scroll box
SEEN_JS = """(plots) => {
  const items = [
    ...plots.map((id) => [`plot ${id}`, document.querySelector(`[data-testid="plot-${id}"] canvas`)]),
    ...[...document.querySelectorAll('#params .param.wizard-unlocked input[type=range], #plant-params .param.wizard-unlocked input[type=range]')]
      .map((e) => [`slider ${e.closest('.param').dataset.key}`, e]),
  ];
  return items.map(([name, e]) => {
    const b = e.getBoundingClientRect();
    const hit = document.elementFromPoint(b.left + b.width / 2, b.top + b.height / 2);
    // a slider must also lie inside the controls column's visible box (it scrolls inside)
    const c = document.getElementById('controls').getBoundingClientRect();
    const inColumn = name.startsWith('plot') || (b.top >= c.top && b.bottom <= c.bottom);
    return [name, b.left, b.top, b.right, b.bottom, !!hit && e.parentElement.contains(hit) && inColumn];
  });
}"""


def _assert_seen(page: Any, width: int, height: int, what: str, sliders: bool = True) -> None:
    """The theta1 and torque canvases (>= ``_min_plot_px`` tall) and the unlocked sliders (with
    ``sliders``): inside the viewport, uncovered, the page not scrolled."""
    page.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
    assert page.evaluate("window.scrollY") == 0, f"{width}x{height} {what}: the page scrolled"
    seen = page.evaluate(SEEN_JS, list(PLOTS_SEEN))
    if sliders:
        assert len(seen) > len(PLOTS_SEEN), f"{width}x{height} {what}: no unlocked slider"
    else:
        seen = [item for item in seen if item[0].startswith("plot")]
    least = _min_plot_px(height)
    for name, left, top, right, bottom, shown in seen:
        where = f"{width}x{height} {what}: {name} at {left:.0f},{top:.0f}-{right:.0f},{bottom:.0f}"
        assert 0 <= left and right <= width and 0 <= top and bottom <= height, f"{where} is off screen"
        assert shown, f"{where} is covered or cut"
        if name.startswith("plot"):
            assert bottom - top >= least, f"{where} is under {least} px tall"


def _reopen(page: Any, tool: str) -> None:
    """The user opens ``tool`` (the wizard walking) with the page at the top."""
    page.evaluate("() => { window.iwipLab.closeTool(); window.scrollTo(0, 0); }")
    _wizard(page)
    if tool == "compare":
        _compare(page)


@pytest.mark.parametrize("tool", ["wizard", "compare"])
def test_on_a_desktop_screen_with_a_tool_open_the_plots_and_the_unlocked_sliders_are_on_screen(
    page: Any, tool: str
) -> None:
    """At 1280x720, 1366x768 and 1440x900, with the wizard walking (then with the comparison
    open, the walk going on), the theta1 and torque plots (each canvas >= 120 px tall) and the
    sliders the wizard's step unlocks are inside the viewport and uncovered, the page not
    scrolled (scrollY = 0), nothing scrolled by hand. With the wizard: at each of its 8 steps
    at 1280x720 too. With the comparison: the 3D shown again by the user comes as a small view
    and the plots stay. Then the tall screens (``_assert_tall_screens``). Closing the tool gives
    the 3D back."""
    for width, height in SHORT_SCREENS:
        page.set_viewport_size({"width": width, "height": height})
        _reopen(page, tool)
        shot(page, f"layout-{width}x{height}-{tool}-short")
        _assert_seen(page, width, height, tool)
    if tool == "wizard":
        page.set_viewport_size({"width": 1280, "height": 720})
        _reopen(page, tool)
        page.get_by_test_id("wizard-start").click()  # "Restart the wizard": step 1
        for step in range(1, 9):
            page.wait_for_selector(f"[data-testid=wizard-step]:text('Step {step} of 8')", timeout=10_000)
            _assert_seen(page, 1280, 720, f"wizard step {step}")
            if step < 8:
                page.get_by_test_id("wizard-next").click()
                confirm = page.get_by_test_id("wizard-confirm-next")
                page.wait_for_function(
                    f"document.querySelector('[data-testid=wizard-step]').textContent.includes('Step {step + 1} of 8')"
                    " || !document.querySelector('[data-testid=wizard-confirm]').hidden"
                )
                if confirm.is_visible():
                    confirm.click()
        page.get_by_test_id("wizard-start").click()  # back to step 1 for the module's other tests
    else:  # the user asks for the 3D beside the tool: a small view under the run card
        page.set_viewport_size({"width": 1280, "height": 720})
        page.get_by_test_id("toggle-3d").click()
        page.wait_for_function("!document.body.classList.contains('no-3d')")
        _assert_seen(page, 1280, 720, "compare, 3D shown")
        shot(page, "layout-1280x720-compare-short-3d")
        frame = page.get_by_test_id("viewer-3d").bounding_box()
        assert frame["height"] >= 100 and frame["y"] + frame["height"] <= 720, frame
    _assert_tall_screens(page, tool)
    page.evaluate("() => window.iwipLab.closeTool()")
    page.wait_for_function("!document.body.classList.contains('no-3d')")


# the tool's own button that carries the user on: the wizard's Next, the comparison's Run
TOOL_BUTTON = {"wizard": "wizard-next", "compare": "compare-run"}


def _assert_tall_screens(page: Any, tool: str) -> None:
    """At 1600x1000, 1920x1080 and 2560x1440 with ``tool`` open: what ``_assert_seen`` checks,
    each canvas >= 160 px (or 18 % of the screen), the tool's button inside the drawer's
    visible box and the screen without scrolling anything, and the 3D staying shown."""
    for width, height in TALL_SCREENS:
        page.set_viewport_size({"width": width, "height": height})
        _reopen(page, tool)
        shot(page, f"layout-{width}x{height}-{tool}-tall")
        _assert_seen(page, width, height, f"{tool}, tall")
        drawer = page.locator("#drawer").bounding_box()
        button = page.get_by_test_id(TOOL_BUTTON[tool]).bounding_box()
        where = f"{width}x{height} {tool}: {TOOL_BUTTON[tool]} {button}, drawer {drawer}"
        assert drawer["y"] >= 0 and drawer["y"] + drawer["height"] <= height, where
        assert drawer["y"] <= button["y"] and button["y"] + button["height"] <= drawer["y"] + drawer["height"], where
        assert not page.evaluate("document.body.classList.contains('no-3d')"), f"{width}x{height} {tool}: 3D hidden"
        frame = page.get_by_test_id("viewer-3d").bounding_box()
        assert frame["height"] >= 150 and frame["y"] + frame["height"] <= height, (width, height, frame)


def test_with_no_tool_open_at_1280x720_the_plots_keep_a_readable_height(page: Any) -> None:
    """No tool open at 1280x720 (the 3D shown): the theta1 and torque canvases >= 120 px tall,
    on screen and uncovered, the page not scrolled (the plots' head on one line, the legends
    on at most two)."""
    page.set_viewport_size({"width": 1280, "height": 720})
    page.evaluate("() => { window.iwipLab.closeTool(); window.scrollTo(0, 0); }")
    assert not page.evaluate("document.body.classList.contains('no-3d')")
    shot(page, "layout-1280x720-main-plots")
    _assert_seen(page, 1280, 720, "no tool", sliders=False)
