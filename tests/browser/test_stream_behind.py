"""Plots never silently behind (issue 30, point 3): on a slow link (Chromium's network
emulation: 400 kbit/s, 400 ms) the page says the plots fell behind, jumps to the present
(a gap marker where rows were skipped) and its plots then hold the session's present."""

from __future__ import annotations

from typing import Any

from .conftest import STUB_3D, LabServer, new_session, session_info

KBIT = 1000 / 8  # bytes per second of one kbit/s


def _lag(lab: LabServer, sid: str, page: Any) -> float:
    """Simulated s between the session's time (asked of the server, outside the throttled
    browser) and the newest row the page's plots hold."""
    before = float(session_info(lab, sid)["t"])
    plots = float(page.evaluate("window.iwipLab.tLatest"))
    return before - plots


def test_on_a_slow_link_the_page_says_it_fell_behind_and_jumps_to_the_present(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    page, console = open_page(f"{lab.base}/?session={sid}", wait_ready=False, viewport=(1280, 720))
    page.context.route("**/viser/**", lambda route: route.fulfill(body=STUB_3D, content_type="text/html"))
    page.wait_for_selector("body[data-ready='1']")
    page.wait_for_function("window.iwipLab.ring.length > 100")
    cdp = page.context.new_cdp_session(page)
    cdp.send("Network.enable")
    cdp.send(
        "Network.emulateNetworkConditions",
        {"offline": False, "latency": 400, "downloadThroughput": 400 * KBIT, "uploadThroughput": 400 * KBIT},
    )
    # the stream's frames (1000 rows per simulated second) outgrow the link: the page notices
    note = page.get_by_test_id("stream-behind")
    note.wait_for(state="visible", timeout=90_000)
    assert "behind" in note.text_content()
    page.wait_for_function("window.iwipLab.plots.markers.some((m) => m.kind === 'gap')")
    # then the plots hold the present: within 2 s of the session's time (the stream thinned
    # until it fits the link), at three readings in a row (waited for: read once a second)
    lags: list[float] = []
    for _ in range(120):
        lags.append(_lag(lab, sid, page))
        if len(lags) >= 3 and max(lags[-3:]) < 2.0:
            break
        page.wait_for_timeout(1000)
    state = page.evaluate(
        "JSON.stringify([window.iwipLab.streamRate, window.iwipLab.stats.jumps, window.iwipLab.behind])"
    )
    assert max(lags[-3:]) < 2.0, f"the plots stay behind the session: {lags[-10:]} s; {state}"
    # the gap is marked on the plots after the new stream's hello too
    assert page.evaluate("window.iwipLab.plots.markers.some((m) => m.kind === 'gap')")
    assert session_info(lab, sid)["state"] == "running"
    assert not [e for e in console.errors if "pageerror" in e], console.errors
