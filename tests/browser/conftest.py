"""Fixtures of the browser tests: a real lab server and Debian's Chromium under Playwright.

The server is what ``iwip-lab serve --port 0`` runs (``server.main.serve``), in a subprocess (uvicorn on 127.0.0.1, a free
port read from the URL it prints). The browser is the system's Chromium (``IWIP_CHROMIUM``
or ``/usr/bin/chromium``; ``./lab test`` installs it), never a downloaded one. Screenshots
go to ``artifacts/screenshots/``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from playwright import sync_api as playwright_sync

from bench.web import CHROMIUM_ARGS, RETURNING_VISITOR, chromium_path, start_server
from bench.web import LabProcess as LabServer

ROOT = Path(__file__).resolve().parents[2]
SHOTS = ROOT / "artifacts" / "screenshots"
EVENT_TIMEOUT_MS = 60_000  # Playwright's waits and expect()s (its defaults: 30 s and 5 s)
playwright_sync.expect.set_options(timeout=EVENT_TIMEOUT_MS)
__all__ = ["RETURNING_VISITOR", "LabServer", "start_server"]


@pytest.fixture(scope="package")
def lab() -> Iterator[LabServer]:
    """One lab server (no token) for the browser tests."""
    server = start_server()
    yield server
    server.stop()


@pytest.fixture(scope="package")
def browser() -> Iterator[Any]:
    """Debian's Chromium, headless, software WebGL."""
    path = chromium_path()
    if not Path(path).exists():
        pytest.fail(f"no Chromium at {path}: ./lab test installs Debian's chromium (or set IWIP_CHROMIUM)")
    with playwright_sync.sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
        yield b
        b.close()


@dataclass
class Console:
    """What a page wrote to its console (errors and uncaught exceptions)."""

    errors: list[str] = field(default_factory=list)


@pytest.fixture
def open_page(browser: Any, lab: LabServer) -> Iterator[Callable[..., tuple[Any, Console]]]:
    """``open_page(url)``: a fresh browser context and page at ``url``, ready (data loaded).

    The context is the same browser as ``lab.client()`` (its ``iwip_owner`` cookie), so that
    it reaches the private sessions the tests create; ``as_owner=False``: a stranger. A
    browser that has been to the lab before (the Help tool does not open by itself), but with
    ``first_visit=True``."""
    contexts: list[Any] = []

    def open_(
        url: str,
        wait_ready: bool = True,
        viewport: tuple[int, int] = (1600, 1000),
        as_owner: bool = True,
        first_visit: bool = False,
    ) -> tuple[Any, Console]:
        ctx = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]}, accept_downloads=True)
        ctx.set_default_timeout(EVENT_TIMEOUT_MS)  # waits for events: generous on a loaded machine
        if as_owner:
            ctx.add_cookies([lab.browser_cookie()])
        if not first_visit:
            ctx.add_init_script(RETURNING_VISITOR)
        contexts.append(ctx)
        page = ctx.new_page()
        console = Console()
        page.on("console", lambda m: console.errors.append(f"{m.type}: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: console.errors.append(f"pageerror: {e}"))
        page.goto(url)
        if wait_ready:
            page.wait_for_selector("body[data-ready='1']", timeout=60_000)
        return page, console

    yield open_
    for ctx in contexts:
        ctx.close()


CREATED: list[tuple[LabServer, str]] = []


def new_session(lab: LabServer, **body: Any) -> str:
    """Create a session through the API (deleted after the test); returns its id."""
    with lab.client() as client:
        r = client.post("/api/sessions", json=body)
        assert r.status_code == 201, r.text
        sid = str(r.json()["id"])
    CREATED.append((lab, sid))
    return sid


@pytest.fixture(autouse=True)
def _delete_sessions() -> Iterator[None]:
    """Each test's sessions go when it ends, so that they do not load the server for the next."""
    yield
    while CREATED:
        lab, sid = CREATED.pop()
        if lab.proc.poll() is None:
            with lab.client() as client:
                client.delete(f"/api/sessions/{sid}")


def session_info(lab: LabServer, session: str) -> dict[str, Any]:
    """GET /api/sessions/{id}."""
    with lab.client() as client:
        r = client.get(f"/api/sessions/{session}")
        assert r.status_code == 200, r.text
        return dict(r.json())


def shot(page: Any, name: str, testid: str | None = None) -> Path:
    """Save a screenshot of the page (or of the element ``testid``, clipped from a page
    screenshot: much faster than an element screenshot of an iframe drawing WebGL) under
    artifacts/screenshots/ and return its path."""
    SHOTS.mkdir(parents=True, exist_ok=True)
    path = SHOTS / f"{name}.png"
    clip = page.get_by_test_id(testid).bounding_box() if testid else None
    page.screenshot(path=str(path), clip=clip)
    return path


STUB_3D = "<!doctype html><html lang='en'><title>3D</title><body>3D view</body></html>"


def stubbed_3d_context(browser: Any, lab: LabServer, width: int, height: int) -> Any:
    """A returning visitor's browser context (this client's cookie) at ``width`` x ``height``
    whose 3D frame keeps its place in the layout but draws nothing: software WebGL on a busy
    2-core machine would slow every check (the 3D's own tests are test_lab's and test_view3d's)."""
    ctx = browser.new_context(viewport={"width": width, "height": height})
    ctx.add_cookies([lab.browser_cookie()])
    ctx.add_init_script(RETURNING_VISITOR)
    ctx.route("**/viser/**", lambda route: route.fulfill(body=STUB_3D, content_type="text/html"))
    return ctx


@contextmanager
def stubbed_3d_page(browser: Any, lab: LabServer, session: str, width: int, height: int) -> Iterator[Any]:
    """A page of :func:`stubbed_3d_context` on ``session``, its plots holding rows; fails at
    the end on an uncaught error in the page."""
    ctx = stubbed_3d_context(browser, lab, width, height)
    page = ctx.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(f"{lab.base}/?session={session}")
        page.wait_for_selector("body[data-ready='1']", timeout=60_000)
        wait_rows(page, 30)
        yield page
        assert errors == []
    finally:
        ctx.close()


def open_tool(page: Any, name: str) -> None:
    """Open the drawer's tool ``name`` (the wizard, the comparison, ...) from its top-bar button."""
    button = page.get_by_test_id(f"tool-{name}")
    if button.get_attribute("aria-expanded") != "true":
        button.click()
    page.wait_for_selector(f"#drawer[data-tool='{name}']:not([hidden])")


def wait_rows(page: Any, n: int = 30, timeout: float = 60_000) -> None:
    """Wait until the page's plots hold at least ``n`` samples."""
    page.wait_for_function(f"window.iwipLab && window.iwipLab.ring.length >= {n}", timeout=timeout)


def body_pixels(png: Path) -> np.ndarray:
    """(x, y) image coordinates (px) of the pendulum body's blue in a 3D-view screenshot."""
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(np.int32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    # the body's blue (31, 111, 235) under any shading: green about half of blue, little red
    # (viser's own axes are pure blue, its buttons are not on screen once connected)
    mask = (b > 80) & (g > 0.3 * b) & (g < 0.7 * b) & (r < 0.6 * g)
    ys, xs = np.nonzero(mask)
    return np.stack([xs, ys], axis=1)


def body_angle(png: Path) -> float:
    """Angle (degrees, 0 = image horizontal, 90 = vertical) of the body's long axis on screen."""
    pts = body_pixels(png).astype(float)
    assert pts.shape[0] > 50, f"no pendulum body in {png.name} ({pts.shape[0]} blue pixels)"
    cov = np.cov((pts - pts.mean(axis=0)).T)
    w, v = np.linalg.eigh(cov)
    major = v[:, int(np.argmax(w))]
    return float(np.degrees(np.arctan2(-major[1], major[0])) % 180.0)
