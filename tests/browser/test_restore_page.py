"""A session's page outlives a lab process killed with ``kill -9`` or stopped by SIGTERM (server/runs/restore.py, web/js/stream.js).

A private session runs in a served lab with its page open; the lab is killed and started
again on the same port and data folder. Without a reload, the page says the server is
unreachable, reconnects by itself and shows the restored session: paused, the reason in the
state badge's title, its plots refilled up to the restored step, its 3D view loaded afresh
(viser's own client retries only while its frame has the focus); the same URL loads it
again, and Start runs it from the page. Stopped by SIGTERM (as Ctrl-C) instead, the lab hands
every row over: the page reconnects by itself to the session, which says in the banner that it
was restored with every row kept.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from bench.served import free_port
from server.auth.privacy import OWNER_COOKIE, new_secret
from server.runs.restore import HANDED_OVER_NOTE, NOTE

from .conftest import RETURNING_VISITOR
from .lab_process import served

STATE = "[data-testid=status-state]"
CHECKPOINTS = {"IWIP_RUNLIB_CHECKPOINT": "0.5"}  # (s: the rows the run library holds when the lab is killed)


def _page(browser: Any, base: str, owner: str) -> tuple[Any, Any, list[float]]:
    """A browser context with the ``owner`` cookie, its page and when its 3D frame was loaded."""
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    ctx.add_init_script(RETURNING_VISITOR)  # no first-visit help over the page
    ctx.add_cookies([{"name": OWNER_COOKIE, "value": owner, "url": base, "httpOnly": True, "sameSite": "Strict"}])
    page = ctx.new_page()
    views: list[float] = []  # when the 3D view's frame was loaded
    page.on("framenavigated", lambda frame: views.append(time.monotonic()) if "/viser/" in frame.url else None)
    return ctx, page, views


@pytest.mark.timeout(150)
def test_the_page_reconnects_by_itself_to_its_session_restored_after_kill_9(browser: Any, tmp_path: Path) -> None:
    port, owner = free_port(), new_secret()
    base = f"http://127.0.0.1:{port}"
    ctx, page, views = _page(browser, base, owner)
    try:
        with served(port, tmp_path, owner, env=CHECKPOINTS) as (proc, http):
            sid = http.post("/api/sessions", json={"start": True}).json()["id"]
            page.goto(f"{base}/?session={sid}")
            page.wait_for_selector("body[data-ready='1']", timeout=30_000)
            page.wait_for_function("() => (window.iwipLab.status?.t ?? 0) > 1.0", timeout=30_000)
            time.sleep(1.0)  # two checkpoints: the run library holds those rows
            proc.kill()
            proc.wait(timeout=30)
            killed = time.monotonic()
            page.wait_for_function(f"() => document.querySelector('{STATE}').textContent === 'server unreachable'")
        with served(port, tmp_path, owner, env=CHECKPOINTS) as (_proc, http):
            info = http.get(f"/api/sessions/{sid}").json()
            assert info["state"] == "paused" and info["reason"] == NOTE.format(t=info["t"]), info
            page.wait_for_function(  # no reload: the stream's own retries
                "() => window.iwipLab.status?.state === 'paused' && !window.iwipLab.backfilling", timeout=30_000
            )
            assert page.text_content(STATE) == "paused" and page.get_attribute(STATE, "title") == info["reason"]
            deadline = time.monotonic() + 60.0  # the frame is reloaded once the stream is back: wait for it
            while not (views and max(views) > killed) and time.monotonic() < deadline:
                page.wait_for_timeout(100)
            assert views and min(views) < killed < max(views)  # loaded afresh: viser retries only with the focus
            t_last = page.evaluate("window.iwipLab.ring.length ? window.iwipLab.ring.last('t') : -1")
            assert t_last == pytest.approx(info["t"] - info["dt"], abs=1e-9)  # refilled up to the restored step
            page.goto(f"{base}/?session={sid}")  # the same URL
            page.wait_for_selector("body[data-ready='1']", timeout=30_000)
            assert page.evaluate("window.iwipLab.session") == sid
            page.click("#start")
            page.wait_for_function(f"() => (window.iwipLab.status?.t ?? 0) > {info['t'] + 0.2}", timeout=30_000)
            assert http.get(f"/api/sessions/{sid}").json()["state"] == "running"
    finally:
        ctx.close()


@pytest.mark.timeout(150)
def test_the_page_reconnects_by_itself_after_a_sigterm_restart_and_says_why_in_the_banner(
    browser: Any, tmp_path: Path
) -> None:
    port, owner = free_port(), new_secret()
    base = f"http://127.0.0.1:{port}"
    ctx, page, views = _page(browser, base, owner)
    try:
        with served(port, tmp_path, owner) as (proc, http):  # checkpoints 2 s apart: the stop writes the rest
            sid = http.post("/api/sessions", json={"start": True}).json()["id"]
            page.goto(f"{base}/?session={sid}")
            page.wait_for_selector("body[data-ready='1']", timeout=30_000)
            page.wait_for_function("() => (window.iwipLab.status?.t ?? 0) > 1.0", timeout=30_000)
            proc.terminate()  # SIGTERM
            proc.wait(timeout=60)
            stopped = time.monotonic()
            page.wait_for_function(f"() => document.querySelector('{STATE}').textContent === 'server unreachable'")
        with served(port, tmp_path, owner) as (_proc, http):
            info = http.get(f"/api/sessions/{sid}").json()
            assert info["state"] == "paused" and info["reason"] == HANDED_OVER_NOTE.format(t=info["t"]), info
            page.wait_for_function(
                "() => window.iwipLab.status?.state === 'paused' && !window.iwipLab.backfilling", timeout=30_000
            )
            banner = page.locator("#banner")
            assert banner.is_visible() and info["reason"] in (banner.text_content() or "")
            assert "gone" not in (banner.text_content() or "")
            deadline = time.monotonic() + 60.0
            while not (views and max(views) > stopped) and time.monotonic() < deadline:
                page.wait_for_timeout(100)
            assert views and max(views) > stopped  # the 3D view loaded afresh
            frame = next(f for f in page.frames if "/viser/" in f.url)
            assert "unknown session" not in (frame.content() or "")
            t_last = page.evaluate("window.iwipLab.ring.length ? window.iwipLab.ring.last('t') : -1")
            assert t_last == pytest.approx(info["t"] - info["dt"], abs=1e-9)  # refilled up to the restored step
            page.click("#start")
            page.wait_for_function(f"() => (window.iwipLab.status?.t ?? 0) > {info['t'] + 0.2}", timeout=30_000)
            assert not banner.is_visible()
    finally:
        ctx.close()
