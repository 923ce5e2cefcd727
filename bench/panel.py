"""The stability panel's delay after an edit, in headless Chromium: from the Enter typed in alpha1's
field to the panel redrawn with the new analysis (web/js/analysis.js), median over samples.

    ./lab bench panel [--samples N]

Per preset (``sim-s1-case1``: clean sensors; ``exp1-astw``: the testbed's noisy ones, whose
plots keep the page's main thread busy), 3D view hidden; both times are the page's own
``performance.now()`` (the keydown, and the panel's ``data-version`` changing), ms.
"""

from __future__ import annotations

import statistics
from typing import Any

from bench.web import CHROMIUM_ARGS, chromium_path, open_lab, start_server

PRESETS = ("sim-s1-case1", "exp1-astw")
TARGET_MS = 300.0  # issue 30: the panel within 300 ms of an edit

WATCH_JS = """() => {
  window.__edits = []; window.__panel = [];
  const entry = document.querySelector('[data-testid=param-alpha1-value]');
  entry.addEventListener('keydown', (e) => { if (e.key === 'Enter') window.__edits.push(performance.now()); }, true);
  const root = document.querySelector('[data-testid=analysis-panel]');
  new MutationObserver(() => window.__panel.push(performance.now()))
    .observe(root, {attributes: true, attributeFilter: ['data-version']});
}"""


def edit_to_panel(page: Any, samples: int) -> list[float]:
    """ms from each typed alpha1 (Enter) to the panel's next redraw."""
    page.evaluate(WATCH_JS)
    out = []
    for i in range(samples):
        version = int(page.get_by_test_id("analysis-panel").get_attribute("data-version") or 0)
        entry = page.get_by_test_id("param-alpha1-value")
        entry.fill(f"{0.3 + 0.02 * (i % 10):.2f}")
        entry.press("Enter")
        page.wait_for_function(
            f"Number(document.querySelector('[data-testid=analysis-panel]').dataset.version) > {version}",
            timeout=30_000,
        )
        t_edit = page.evaluate("() => window.__edits[window.__edits.length - 1]")
        t_panel = page.evaluate(f"() => window.__panel.find((t) => t > {t_edit})")
        out.append(float(t_panel) - float(t_edit))
        page.wait_for_timeout(400)  # let the page settle between edits
    return out


def main(samples: int = 10) -> int:
    """Run the measurement and print one line per preset (medians, ms); 0."""
    from playwright.sync_api import sync_playwright

    lab = start_server()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
            for preset in PRESETS:
                with lab.client() as client:
                    sid = client.post("/api/sessions", json={"preset": preset, "start": True}).json()["id"]
                page = open_lab(browser, lab, sid, view3d=False)
                page.wait_for_selector("[data-testid=analysis-panel][data-version]", timeout=30_000)
                times = edit_to_panel(page, samples)
                page.context.close()
                print(
                    f"{preset}: typed alpha1 -> stability panel redrawn, median {statistics.median(times):.0f} ms "
                    f"(min {min(times):.0f}, max {max(times):.0f}, {samples} edits; target <= {TARGET_MS:.0f} ms)"
                )
            browser.close()
    finally:
        lab.stop()
    return 0
