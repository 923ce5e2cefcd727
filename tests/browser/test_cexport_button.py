"""The "Download C" button in Debian's Chromium: a verified zip of the session's controller."""

from __future__ import annotations

import zipfile
from typing import Any

from .conftest import LabServer, new_session
from .test_lab import url


def test_download_c_saves_the_verified_module_with_the_live_gains(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="exp1-stw")
    page, console = open_page(url(lab, sid))
    page.wait_for_selector("body[data-ready='1']")
    with page.expect_download(timeout=60_000) as dl:
        page.get_by_test_id("export-c").click()
    with zipfile.ZipFile(dl.value.path()) as zf:
        source = zf.read("iwip_controller/iwip_controller.c").decode()
    with lab.client() as client:
        k1 = client.get(f"/api/sessions/{sid}").json()["config"]["controller.stw.k1"]
    assert f"c->gains.k1 = {float(k1)!r};" in source  # the session's k1
    status = page.get_by_test_id("export-c-status")
    assert "verified" in status.inner_text()
    assert console.errors == []


def test_backend_selector_runs_the_c_module_after_a_reset(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="exp1-stw")
    page, console = open_page(url(lab, sid))
    page.wait_for_selector("body[data-ready='1']")
    page.get_by_test_id("controller-backend").select_option("c")
    page.wait_for_function(
        "() => document.querySelector('[data-testid=export-c-status]').textContent.includes('software in the loop')",
        timeout=30_000,
    )
    with lab.client() as client:
        cfg = client.get(f"/api/sessions/{sid}/config").json()["config"]
    assert cfg["controller.backend"] == "c"
    assert page.get_by_test_id("controller-backend").input_value() == "c"
    assert console.errors == []
