"""The page through nginx over two lab processes (the shipped deploy/nginx/iwip-lab.conf, Debian's
nginx: tests/deploy/labs.py): a session on the second process streams its plots and draws its
3D view in Chromium, its stream and viser's WebSocket routed by the session id's worker tag."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from PIL import Image

from server.auth.privacy import OWNER_COOKIE, new_secret
from tests.deploy.labs import deployed, session_on

from .conftest import RETURNING_VISITOR, shot, wait_rows


def _red_pixels(png: Path) -> int:
    """Pixels of the pendulum's red bob in a 3D-view screenshot (the scene the server sends:
    viser's empty view has none)."""
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(np.int32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return int(((r > 150) & (g < 0.4 * r) & (b < 0.4 * r)).sum())


@pytest.mark.timeout(400)
def test_a_second_process_s_session_streams_and_draws_through_nginx(browser: Any, tmp_path: Path) -> None:
    owner = new_secret()
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    ctx.add_init_script(RETURNING_VISITOR)
    try:
        with deployed(tmp_path, token=None, env={"IWIP_DEFAULT_AUTOSTART": "false"}) as lab:
            base = f"http://{lab.host}"
            http = httpx.Client(base_url=base, cookies={OWNER_COOKIE: owner}, timeout=30)
            sid = session_on(http, "w1")
            assert http.post(f"/api/sessions/{sid}/control", json={"action": "start"}).status_code == 200
            ctx.add_cookies(
                [{"name": OWNER_COOKIE, "value": owner, "url": base, "httpOnly": True, "sameSite": "Strict"}]
            )
            page = ctx.new_page()
            page.goto(f"{base}/?session={sid}")  # the page from w0, the home worker
            page.wait_for_selector("body[data-ready='1']", timeout=60_000)
            wait_rows(page, 300, timeout=30_000)  # the stream, from w1 through nginx
            page.frame_locator("[data-testid=viewer-3d]").locator("canvas[data-engine]").wait_for(timeout=60_000)
            end = time.monotonic() + 30
            while _red_pixels(path := shot(page, "two-workers-3d", "viewer-3d")) < 50:
                assert time.monotonic() < end, f"the 3D view never drew the pendulum (see {path})"
                page.wait_for_timeout(300)
            assert page.evaluate("window.iwipLab.session") == sid
            t0 = page.evaluate("window.iwipLab.status.t")
            page.wait_for_function(f"() => window.iwipLab.status.t > {t0 + 0.5}", timeout=15_000)  # still streaming
            http.close()
    finally:
        ctx.close()
