"""The page through ``serve --workers 2`` (./lab start's default on this machine): a session on the
second worker streams its plots and draws its 3D view in Chromium, and the front holds none of
its WebSockets: they were handed to the worker (server/front/handoff.py).

The front's sockets are counted in ``/proc/<pid>/fd``: a piped WebSocket would hold two there
(the browser's and the worker's) for as long as it is open.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from bench.served import free_port
from server.auth.privacy import OWNER_COOKIE, new_secret

from .conftest import shot, wait_rows
from .lab_process import served

ROOT = Path(__file__).resolve().parents[2]


def _red_pixels(png: Path) -> int:
    """Pixels of the pendulum's red bob in a 3D-view screenshot (the scene the server sends:
    viser's empty view has none)."""
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(np.int32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return int(((r > 150) & (g < 0.4 * r) & (b < 0.4 * r)).sum())


def _sockets(pid: int) -> int:
    """The sockets process ``pid`` holds open."""
    n = 0
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            n += os.readlink(f"/proc/{pid}/fd/{fd}").startswith("socket:")
        except OSError:  # (closed meanwhile)
            continue
    return n


def _fewest_sockets(pid: int, looks: int = 10) -> int:
    """The fewest sockets ``pid`` held over ``looks`` looks 0.1 s apart (a request's are short-lived)."""
    fewest = None
    for _ in range(looks):
        n = _sockets(pid)
        fewest = n if fewest is None else min(fewest, n)
        time.sleep(0.1)
    assert fewest is not None
    return fewest


@pytest.mark.timeout(240)
def test_a_second_worker_s_session_streams_and_draws_with_the_front_holding_none_of_it(
    browser: Any, tmp_path: Path
) -> None:
    port, owner = free_port(), new_secret()
    base = f"http://127.0.0.1:{port}"
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    try:
        with served(port, tmp_path, owner, workers=2, start=180.0) as (front, http):
            made = [http.post("/api/sessions", json={"start": True}).json()["id"] for _ in range(2)]
            sid = next(s for s in made if s.startswith("w1-"))  # (new sessions go to the workers in turn)
            idle = _fewest_sockets(front.pid)
            ctx.add_cookies(
                [{"name": OWNER_COOKIE, "value": owner, "url": base, "httpOnly": True, "sameSite": "Strict"}]
            )
            page = ctx.new_page()
            page.goto(f"{base}/?session={sid}")
            page.wait_for_selector("body[data-ready='1']", timeout=60_000)
            wait_rows(page, 300, timeout=30_000)  # the stream, through the front
            page.frame_locator("[data-testid=viewer-3d]").locator("canvas[data-engine]").wait_for(timeout=60_000)
            end = time.monotonic() + 30
            while _red_pixels(path := shot(page, "two-workers-3d", "viewer-3d")) < 50:
                assert time.monotonic() < end, f"the 3D view never drew the pendulum (see {path})"
                page.wait_for_timeout(300)
            assert page.evaluate("window.iwipLab.session") == sid
            t0 = page.evaluate("window.iwipLab.status.t")
            streaming = _fewest_sockets(front.pid)
            page.wait_for_function(f"() => window.iwipLab.status.t > {t0 + 0.5}", timeout=15_000)  # still streaming
            assert streaming == idle, (idle, streaming)  # the stream's and the 3D view's sockets are the worker's alone
    finally:
        ctx.close()
