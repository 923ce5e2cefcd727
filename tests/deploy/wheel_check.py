"""The wheel check's work, started in the background as soon as the run has collected its tests.

Building the wheel, installing it into a fresh virtualenv outside the repository and compiling
the kernel in the installed lab take minutes of one core; the rest of the suite leaves the other
core mostly idle, so the check runs beside it (``tests/deploy/conftest.py`` starts it) and
``tests/deploy/test_wheel.py`` waits for its answers.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]
PAGE_PATHS = ("/", "/js/main.js", "/css/lab.css", "/vendor/uplot/uPlot.iife.min.js", "/docs")


@dataclass
class Found:
    """What the installed lab answered (filled by :func:`check`)."""

    presets_listed: list[str] = field(default_factory=list)
    code_from: str = ""
    statuses: dict[str, int] = field(default_factory=dict)
    title_seen: bool = False
    presets_served: list[str] = field(default_factory=list)
    error: str | None = None


def copy_of_the_clone(dest: Path) -> Path:
    """The clone's files (tracked or not ignored) and the page's npm bundles, copied to ``dest``
    (a build writes build/ and *.egg-info into its source folder: never into the clone)."""
    names = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for name in filter(None, names):
        path = ROOT / os.fsdecode(name)
        if path.is_file():
            (dest / path.relative_to(ROOT)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, dest / path.relative_to(ROOT))
    for package in ("uplot", "swagger-ui-dist", "redoc"):
        shutil.copytree(ROOT / "web" / "node_modules" / package, dest / "web" / "node_modules" / package)
    return dest


def user_env(home: Path) -> dict[str, str]:
    """The environment of a user outside the clone: nothing points back into it."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("IWIP_", "PYTHON", "NUMBA_", "VIRTUAL_ENV"))}
    env["IWIP_DATA_DIR"] = str(home / "data")
    env["XDG_CACHE_HOME"] = str(home / "cache")
    return env


def install(work: Path) -> Path:
    """Build the wheel from a copy of the clone and install it with its ``server`` extra into a new venv."""
    source = copy_of_the_clone(work / "source")
    # not this run's PYTHONPATH (the tree, tests/conftest.py): pip would take the tree's metadata for an installed lab
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    wheel_cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(work), str(source)]
    subprocess.run(wheel_cmd, check=True, env=env)
    (wheel,) = work.glob("iwip_lab-*.whl")
    venv = work / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, env=env)
    subprocess.run([str(venv / "bin" / "pip"), "install", "-q", f"{wheel}[server]"], check=True, cwd=work, env=env)
    return venv


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def serve_and_read(venv: Path, home: Path, found: Found) -> None:
    """Start ``iwip-lab serve`` from the venv and read the page, its assets and the presets."""
    port = _free_port()
    log = home / "serve.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [str(venv / "bin" / "iwip-lab"), "serve", "--port", str(port)],
            cwd=home,
            env=user_env(home),
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 600  # the first start compiles the kernel into a fresh cache
        while True:
            try:
                if httpx.get(f"{base}/api/health", timeout=5).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                said = log.read_text()[-2000:]
                raise RuntimeError(f"the installed lab did not answer (exit {proc.poll()}); it said: {said}")
            time.sleep(0.5)
        for path in PAGE_PATHS:
            answer = httpx.get(f"{base}{path}", timeout=30)
            found.statuses[path] = answer.status_code
            found.title_seen |= path == "/" and "<title>IWIP Lab</title>" in answer.text
        found.presets_served = sorted(p["name"] for p in httpx.get(f"{base}/api/presets", timeout=30).json())
    finally:
        proc.terminate()
        proc.wait(timeout=60)


def check(work: Path) -> Found:
    """The whole check in ``work`` (outside the clone); errors are kept in ``Found.error``."""
    found = Found()
    try:
        venv = install(work)
        home = work / "home"
        home.mkdir()

        def output(*argv: str) -> str:
            return subprocess.run(
                argv, cwd=home, env=user_env(home), capture_output=True, text=True, check=True, timeout=300
            ).stdout

        listed = output(str(venv / "bin" / "iwip-lab"), "presets")
        found.presets_listed = [line.split()[0] for line in listed.splitlines() if line.strip()]
        found.code_from = output(
            str(venv / "bin" / "python"), "-c", "import sim_core, server; print(sim_core.__file__, server.__file__)"
        )
        serve_and_read(venv, home, found)
    except Exception as exc:  # reported by the test that waits for it
        found.error = f"{type(exc).__name__}: {exc}"
    return found


class Background(threading.Thread):
    """:func:`check` on a thread of its own; :meth:`result` waits for it."""

    def __init__(self, work: Path) -> None:
        super().__init__(name="wheel-check", daemon=True)
        self.work = work
        self.found: Found | None = None

    def run(self) -> None:
        self.found = check(self.work)

    def result(self, timeout: float) -> Found:
        self.join(timeout)
        if self.found is None:
            raise TimeoutError(f"the wheel check did not finish within {timeout:g} s")
        return self.found
