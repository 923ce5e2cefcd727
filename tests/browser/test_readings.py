"""The lab's reading selector: it shows the session's reading, and choosing one reloads the
preset under it (the server's session and the page's sliders agree)."""

from __future__ import annotations

from typing import Any

from sim_core.config.readings import DEFAULT_READING, reading_names

from .conftest import LabServer, new_session, session_info, shot, wait_rows
from .test_lab import url, wait_server


def test_reading_selector_reloads_the_preset_under_the_reading(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    page, console = open_page(url(lab, sid))
    select = page.get_by_test_id("reading-select")
    assert select.input_value() == DEFAULT_READING
    options = select.locator("option").evaluate_all("els => els.map(e => e.value)")
    assert options == reading_names()
    wait_rows(page, 30)
    select.select_option("paper-alpha1")
    info = wait_server(lab, sid, lambda i: i["reading"] == "paper-alpha1")
    assert info["preset"] == "sim-s1-case1" and info["config"]["controller.astw.alpha1"] == 0.4
    page.wait_for_function(
        "document.querySelector('[data-testid=param-alpha1-value]')?.value === '0.4'", timeout=10_000
    )
    assert "alpha1 = 0.4" in page.get_by_test_id("reading-description").inner_text()
    # a new preset keeps the chosen reading; the page still shows it
    page.get_by_test_id("preset-select").select_option("sim-s2")
    info = wait_server(lab, sid, lambda i: i["preset"] == "sim-s2")
    assert info["reading"] == "paper-alpha1" and select.input_value() == "paper-alpha1"
    shot(page, "lab-reading-selector")
    assert session_info(lab, sid)["config"]["controller.astw.alpha1"] == 0.4
    assert console.errors == []
