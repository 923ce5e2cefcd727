"""The wizard's page on the TORA and the Acrobot (issue 27, Remark 1): the step that does not apply
is shown with its reason, and Next passes from step 3 to step 5 (never a dead end)."""

from __future__ import annotations

from typing import Any

import pytest
from playwright.sync_api import expect

from .conftest import LabServer, new_session, open_tool
from .test_wizard import TIMEOUT, met, page_url, wait_step

PRESETS = {"tora": "tora-rtac", "acrobot": "acrobot-spong"}
TITLES = {"tora": "the TORA", "acrobot": "the Acrobot"}


@pytest.mark.parametrize("system", sorted(PRESETS))
def test_the_page_walks_past_the_step_that_does_not_apply(lab: LabServer, open_page: Any, system: str) -> None:
    sid = new_session(lab, preset=PRESETS[system], start=True)
    page, _console = open_page(page_url(lab, sid))
    open_tool(page, "wizard")
    page.wait_for_selector("#wizard[data-ready='1']", timeout=TIMEOUT)
    page.get_by_test_id("wizard-start").click()
    wait_step(page, 1)
    step4 = page.locator("[data-testid=wizard-step-list] li[data-step='4']")
    expect(step4).to_have_attribute("data-state", "skipped", timeout=TIMEOUT)
    expect(step4.get_by_test_id("wizard-skipped")).to_contain_text(f"does not apply on {TITLES[system]}: Theta(q)")
    expect(page.get_by_test_id("wizard-step")).to_contain_text("sets no key")
    met(page, True)  # step 1: the model's Theta(q), Upsilon(q), nothing to set
    for n in (2, 3):
        page.get_by_test_id("wizard-next").click()
        wait_step(page, n)
        page.get_by_test_id("wizard-prescribed").click()
        met(page, True)
    page.get_by_test_id("wizard-next").click()
    wait_step(page, 5)  # 3 -> 5
    expect(step4).to_have_attribute("data-state", "skipped")
