"""The metrics panel shows the controller output's chattering in the command's unit."""

from __future__ import annotations

import time
from typing import Any

import pytest
from playwright.sync_api import expect

from .conftest import LabServer, new_session, session_info, wait_rows


def _number(text: str) -> float:
    return float(text.replace("−", "-"))


def test_panel_shows_the_output_chattering_in_volts_under_voltage_command(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="exp1-smc", params={"actuator.command": "voltage"}, start=True)
    page, console = open_page(f"{lab.base}/?session={sid}&view3d=0")
    wait_rows(page, 300)
    expect(page.get_by_test_id("metrics-chattering-cmd-unit")).to_have_text("V/s", timeout=10_000)
    cell = page.get_by_test_id("metrics-chattering-cmd")
    expect(cell).not_to_have_text("–", timeout=10_000)
    page.get_by_test_id("run-pause").click()
    deadline = time.monotonic() + 60.0
    while session_info(lab, sid)["state"] != "paused":
        assert time.monotonic() < deadline
        time.sleep(0.05)
    served = session_info(lab, sid)["metrics"]["chattering_cmd"]  # V/s; the run is paused, so it holds
    assert served > 0
    page.wait_for_timeout(500)  # the last status reaches the page
    assert _number(cell.inner_text()) == pytest.approx(served, rel=1e-3)  # shown to 4 digits
    torque = new_session(lab, preset="exp1-smc", start=True)
    page2, _ = open_page(f"{lab.base}/?session={torque}&view3d=0")
    wait_rows(page2, 300)
    expect(page2.get_by_test_id("metrics-chattering-cmd-unit")).to_have_text("N m/s", timeout=10_000)
    assert not console.errors
