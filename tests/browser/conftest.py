"""Fixtures of the browser tests: a real lab server and Debian's Chromium under Playwright.

The server is what ``iwip-lab serve --port 0`` runs (``server.main.serve``), in a subprocess (uvicorn on 127.0.0.1, a free
port read from the URL it prints). The browser is the system's Chromium (``IWIP_CHROMIUM``
or ``/usr/bin/chromium``; ``./lab test`` installs it), never a downloaded one. Screenshots
go to ``artifacts/screenshots/``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from PIL import Image
from playwright import sync_api as playwright_sync

ROOT = Path(__file__).resolve().parents[2]
SHOTS = ROOT / "artifacts" / "screenshots"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-background-networking"]
URL_LINE = re.compile(r"(http://127\.0\.0\.1:(\d+)/\S*)")


def chromium_path() -> str:
    """Debian's Chromium binary (``IWIP_CHROMIUM`` overrides)."""
    env = os.environ.get("IWIP_CHROMIUM")
    if env:
        return env
    found = shutil.which("chromium") or "/usr/bin/chromium"
    return found


@dataclass
class LabServer:
    """A running ``iwip-lab serve`` subprocess."""

    proc: subprocess.Popen[str]
    base: str  # http://127.0.0.1:PORT
    token: str | None = None
    output: list[str] = field(default_factory=list)

    def api(self) -> httpx.Client:
        """An HTTP client on the server's API (with the token when there is one)."""
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        return httpx.Client(base_url=self.base, headers=headers, timeout=10.0)

    def stop(self) -> None:
        """Stop the server and wait for it."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


def start_server(token: str | None = None, timeout: float = 180.0) -> LabServer:
    """Start the lab server on 127.0.0.1 and a free port; wait until it answers."""
    # what `iwip-lab serve --port 0 [--token T]` runs
    code = f"import sys; from server.main import serve; sys.exit(serve(host='127.0.0.1', port=0, token={token!r}))"
    cmd = [sys.executable, "-c", code]
    env = {k: v for k, v in os.environ.items() if not k.startswith("IWIP_") or k == "IWIP_CHROMIUM"}
    env["PYTHONUNBUFFERED"] = "1"
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    found: dict[str, str] = {}
    ready = threading.Event()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.rstrip())
            m = URL_LINE.search(line)
            if m and "base" not in found:
                found["base"] = f"http://127.0.0.1:{m.group(2)}"
                ready.set()
        ready.set()

    threading.Thread(target=pump, daemon=True).start()
    if not ready.wait(timeout) or "base" not in found:
        proc.kill()
        raise RuntimeError("the lab server did not start:\n" + "\n".join(lines[-40:]))
    server = LabServer(proc, found["base"], token, lines)
    deadline = time.monotonic() + timeout
    with server.api() as client:
        while True:
            try:
                if client.get("/api/health").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or proc.poll() is not None:
                server.stop()
                raise RuntimeError("the lab server did not answer:\n" + "\n".join(lines[-40:]))
            time.sleep(0.1)
    return server


@pytest.fixture(scope="session")
def lab() -> Iterator[LabServer]:
    """One lab server (no token) for the whole browser session."""
    server = start_server()
    yield server
    server.stop()


@pytest.fixture(scope="session")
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
def open_page(browser: Any) -> Iterator[Callable[..., tuple[Any, Console]]]:
    """``open_page(url)``: a fresh browser context and page at ``url``, ready (data loaded)."""
    contexts: list[Any] = []

    def open_(url: str, wait_ready: bool = True, viewport: tuple[int, int] = (1600, 1000)) -> tuple[Any, Console]:
        ctx = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]}, accept_downloads=True)
        contexts.append(ctx)
        page = ctx.new_page()
        console = Console()
        page.on("console", lambda m: console.errors.append(f"{m.type}: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: console.errors.append(f"pageerror: {e}"))
        page.goto(url)
        if wait_ready:
            page.wait_for_selector("body[data-ready='1']", timeout=20_000)
        return page, console

    yield open_
    for ctx in contexts:
        ctx.close()


def new_session(lab: LabServer, **body: Any) -> str:
    """Create a session through the API; returns its id."""
    with lab.api() as client:
        r = client.post("/api/sessions", json=body)
        assert r.status_code == 201, r.text
        return str(r.json()["id"])


def session_info(lab: LabServer, session: str) -> dict[str, Any]:
    """GET /api/sessions/{id}."""
    with lab.api() as client:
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


def wait_rows(page: Any, n: int = 30, timeout: float = 15_000) -> None:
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
