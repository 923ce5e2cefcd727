"""The page's banners for what the lab cannot go on doing (issue 28): recording stopped because the
run library's writes fail (the session's ``reason``, shown at once, gone once they work again),
and a member's page that lost its session when the share key was revoked.

The writes fail for real and without root: the served lab's file-size limit (``RLIMIT_FSIZE``,
set on the running process with ``prlimit``) is lowered to 0, so its next write to any file
fails as on a disk without room (CPython ignores ``SIGXFSZ``: the write returns ``EFBIG``); the
limit is raised again for the writes to come back.
"""

from __future__ import annotations

import resource
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import expect

from bench.served import free_port
from server.auth.privacy import OWNER_COOKIE, new_secret
from server.runs.recorder import RECORDING

from .conftest import RETURNING_VISITOR, LabServer, new_session
from .lab_process import served

BANNER = "diverged-banner"  # (the page's one banner: its data-kind says which)


@pytest.mark.timeout(240)
def test_the_page_says_recording_stopped_while_the_run_library_cannot_write(browser: Any, tmp_path: Path) -> None:
    port, owner = free_port(), new_secret()
    base = f"http://127.0.0.1:{port}"
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    ctx.add_init_script(RETURNING_VISITOR)  # no first-visit help over the page
    ctx.add_cookies([{"name": OWNER_COOKIE, "value": owner, "url": base, "httpOnly": True, "sameSite": "Strict"}])
    checkpoints = {"IWIP_RUNLIB_CHECKPOINT": "0.5", "IWIP_RUNLIB_RETRY": "0.2"}
    try:
        with served(port, tmp_path, owner, env=checkpoints) as (proc, http):
            sid = http.post("/api/sessions", json={"start": True}).json()["id"]
            page = ctx.new_page()
            page.goto(f"{base}/?session={sid}&view3d=0")
            page.wait_for_selector("body[data-ready='1']", timeout=60_000)
            page.wait_for_function("() => (window.iwipLab.status?.t ?? 0) > 1.0", timeout=60_000)
            banner = page.get_by_test_id(BANNER)
            expect(banner).to_be_hidden()
            hard = resource.prlimit(proc.pid, resource.RLIMIT_FSIZE)[1]
            resource.prlimit(proc.pid, resource.RLIMIT_FSIZE, (0, hard))  # no byte more to any file
            try:
                expect(banner).to_be_visible()
                expect(banner).to_have_attribute("data-kind", "recording")
                expect(banner).to_contain_text("Recording stopped.")
                reason = http.get(f"/api/sessions/{sid}").json()["reason"]
                assert reason is not None and reason.startswith(f"{RECORDING}stopped: "), reason
                expect(page.locator("#banner-reason")).to_have_text(reason)  # the session's reason, whole
                assert http.get("/api/health").json()["runlib"] == "degraded"
            finally:
                resource.prlimit(proc.pid, resource.RLIMIT_FSIZE, (hard, hard))
            expect(banner).to_be_hidden()  # the writes work again: the held rows written, no banner
            assert http.get(f"/api/sessions/{sid}").json()["reason"] is None
    finally:
        ctx.close()


def test_a_member_s_page_says_it_lost_the_session_when_its_share_key_is_revoked(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1", start=True)
    with lab.client() as owner:
        link = owner.post(f"/api/sessions/{sid}/share").json()["link"]
        member, console = open_page(f"{lab.base}{link.replace('#', '&view3d=0#')}", as_owner=False)
        member.wait_for_function("window.iwipLab && window.iwipLab.ring.length >= 30")
        banner = member.get_by_test_id(BANNER)
        expect(banner).to_be_hidden()
        assert owner.delete(f"/api/sessions/{sid}/share").status_code == 204
    expect(banner).to_be_visible()
    expect(banner).to_have_attribute("data-kind", "gone")
    expect(banner).to_contain_text(f"Session {sid} is no longer shared with you.")
    assert console.errors == []
