"""The compare panel in Debian's Chromium: overlay plots, metrics side by side, ghosts in 3D."""

from __future__ import annotations

import time
from typing import Any

from .conftest import LabServer, new_session, open_tool, shot
from .test_lab import url, wait_body

PICK = ("smc", "astw")
METRIC_KEYS = ("ise", "iae", "settling_time", "peak_tau", "chattering")


def pick_controllers(page: Any, names: tuple[str, ...]) -> None:
    """Open the compare panel and tick exactly the controllers ``names``."""
    open_tool(page, "compare")
    boxes = page.locator("[data-testid^=compare-pick-]")
    for i in range(boxes.count()):
        box = boxes.nth(i)
        name = str(box.get_attribute("data-testid")).removeprefix("compare-pick-")
        box.set_checked(name in names)


def run_compare(page: Any) -> None:
    """Run a 6 s comparison and wait for its answer to be shown."""
    page.get_by_test_id("compare-duration").fill("6")
    page.get_by_test_id("compare-run").click()
    page.wait_for_selector("[data-testid=compare-panel][data-state=done]", timeout=60_000)  # a loaded machine


def test_compare_overlays_the_runs_and_shows_the_api_s_metrics(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1")
    page, console = open_page(url(lab, sid))
    pick_controllers(page, PICK)
    run_compare(page)
    # one series per controller, with data
    series = page.evaluate(
        """() => {
          const u = window.iwipLab.compare.theta1.u;
          return {labels: u.series.slice(1).map((s) => s.label),
                  lengths: u.data.slice(1).map((d) => d.filter((v) => Number.isFinite(v)).length),
                  t: u.data[0].length};
        }"""
    )
    assert sorted(series["labels"]) == sorted(PICK)
    assert series["t"] > 100 and all(n == series["t"] for n in series["lengths"])
    assert page.get_by_test_id("compare-plot-theta1").locator("canvas").count() >= 1
    # the IWIP's names and units (the TORA's: test_systems_page.py)
    assert page.get_by_test_id("compare-plot-theta1-title").inner_text() == "θ1 [rad]"
    assert page.get_by_test_id("compare-metrics").locator("th", has_text="ISE").get_attribute("title") == "ISE [rad² s]"
    # the table's numbers are the API's for the same request
    body = page.evaluate("() => window.iwipLab.compare.request()")
    assert body["session"] == sid and sorted(body["controllers"]) == sorted(PICK)
    with lab.client() as client:
        ref = client.post("/api/compare", json=body)
    assert ref.status_code == 200, ref.text
    for run in ref.json()["runs"]:
        row = page.get_by_test_id(f"compare-row-{run['controller']}")
        assert row.count() == 1
        for key in METRIC_KEYS:
            cell = row.locator(f"td[data-col={key}]")
            value, shown = cell.get_attribute("data-value"), cell.inner_text()
            if run["metrics"][key] is None:  # e.g. never settled: null in JSON
                assert (value, shown) == ("", "–"), (run["controller"], key)
            else:
                assert float(str(value)) == run["metrics"][key], (run["controller"], key)
                assert shown not in ("", "–")
        assert run["metrics"]["ise"] is not None
    shot(page, "compare-panel", "compare-panel")
    assert console.errors == []


def test_ghosts_toggle_is_accepted_and_the_3d_view_still_draws(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1", start=True, reading="lab-choices")  # a visible body (test_lab)
    page, console = open_page(url(lab, sid, view3d=True))
    wait_body(page, "compare-before-ghosts")
    pick_controllers(page, PICK)
    with page.expect_response(
        lambda r: r.url.endswith("/ghosts") and r.request.method == "POST", timeout=180_000
    ) as posted:
        run_compare(page)
        page.get_by_test_id("compare-ghosts").check()
    assert posted.value.status == 200
    with lab.client() as client:
        deadline = time.monotonic() + 60
        while True:
            g = client.get(f"/api/sessions/{sid}/ghosts").json()
            if g["frames"] > 10:
                break
            assert time.monotonic() < deadline, g
            time.sleep(0.1)
        assert sorted(g["controllers"]) == sorted(PICK)
    # the live pendulum is still drawn: looked at with the drawer closed (the 3D's full
    # height, as before the ghosts), which leaves the ghosts on
    page.evaluate("() => window.iwipLab.closeTool()")
    wait_body(page, "compare-with-ghosts")
    open_tool(page, "compare")
    with page.expect_response(lambda r: "/ghosts?page=" in r.url and r.request.method == "DELETE") as deleted:
        page.get_by_test_id("compare-ghosts").uncheck()
    assert deleted.value.status == 200
    with lab.client() as client:
        assert client.get(f"/api/sessions/{sid}/ghosts").json()["result"] is None
    assert console.errors == []
