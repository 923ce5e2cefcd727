"""``iwip-lab serve`` in a process of its own for the browser tests that start, kill or restart it."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

import httpx

from server.auth.privacy import OWNER_COOKIE

ROOT = Path(__file__).resolve().parents[2]


@contextmanager
def served(
    port: int,
    data_dir: Path,
    owner: str,
    *,
    env: Mapping[str, str] | None = None,
    start: float = 90.0,
) -> Iterator[tuple[subprocess.Popen[bytes], httpx.Client]]:
    """``iwip-lab serve`` on ``port`` with its data in ``data_dir`` (and ``env``),
    no default autostart; yields it and a client with the ``owner`` cookie once it answers
    (within ``start`` s); stopped on exit (SIGTERM, then SIGKILL after 30 s)."""
    keep = ("IWIP_CHROMIUM",)
    full = {k: v for k, v in os.environ.items() if not k.startswith("IWIP_") or k in keep}
    full.update(IWIP_DATA_DIR=str(data_dir), IWIP_DEFAULT_AUTOSTART="false", **(env or {}))
    cmd = [sys.executable, "-m", "iwip_lab.cli.main", "serve", "--host", "127.0.0.1"]
    proc = subprocess.Popen(
        [*cmd, "--port", str(port)], cwd=ROOT, env=full, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    http = httpx.Client(base_url=f"http://127.0.0.1:{port}", cookies={OWNER_COOKIE: owner}, timeout=30)
    try:
        deadline = time.monotonic() + start
        while True:
            try:
                if http.get("/api/health").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert proc.poll() is None and time.monotonic() < deadline, "the lab did not start"
            time.sleep(0.1)
        yield proc, http
    finally:
        http.close()
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
        proc.wait(timeout=30)
