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


def test_download_c_on_a_tora_session_is_the_toras_verified_module(lab: LabServer, open_page: Any) -> None:
    """Issue 27: the button is there for the TORA and saves its controller (sigma_of, q1..q2_dot)."""
    sid = new_session(lab, preset="tora-rtac")
    page, console = open_page(url(lab, sid))
    page.wait_for_selector("body[data-ready='1']")
    button = page.get_by_test_id("export-c")
    assert button.is_visible() and button.is_enabled()
    with page.expect_download(timeout=60_000) as dl:
        button.click()
    assert dl.value.suggested_filename == "iwip-tora-astw-double.zip"
    with zipfile.ZipFile(dl.value.path()) as zf:
        source = zf.read("iwip_controller/iwip_controller.c").decode()
        columns = zf.read("iwip_controller/test_vectors.csv").decode().splitlines()[0]
    assert "iwip_tora_sigma_of" in source and columns == "t,q1,q1_dot,q2,q2_dot,command"
    assert "verified" in page.get_by_test_id("export-c-status").inner_text()
    assert console.errors == []
