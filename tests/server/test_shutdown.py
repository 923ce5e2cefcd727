"""SIGTERM: every stream gets ``closed`` and 1001 (docs/api.md), and the server stops with a
long request in flight, cutting it short rather than waiting for it. The real ``iwip-lab serve``
in a subprocess."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

pytestmark = pytest.mark.integration  # the real iwip-lab serve in a subprocess

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(120)
def test_sigterm_sends_closed_and_1001_and_stops_during_a_million_step_request() -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("IWIP_") or k == "IWIP_DATA_DIR"}  # (the tests')
    env["IWIP_DEFAULT_AUTOSTART"] = "false"
    cmd = [sys.executable, "-m", "iwip_lab.cli.main", "serve", "--port", "0"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        url = None
        for line in proc.stdout:  # "IWIP Lab is running. Open:" then the URL
            m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
            if m:
                url = f"127.0.0.1:{m.group(1)}"
                break
        assert url is not None, proc.stderr.read() if proc.stderr else ""
        ws = connect(f"ws://{url}/api/sessions/default/stream", max_size=None, compression=None)
        assert json.loads(ws.recv(timeout=10))["type"] == "hello"
        answer: dict[str, Any] = {}

        def long_request() -> None:
            try:
                answer["r"] = httpx.post(
                    f"http://{url}/api/sessions/default/control",
                    json={"action": "step", "steps": 1_000_000},
                    timeout=60,
                )
            except httpx.HTTPError as exc:
                answer["error"] = exc

        worker = threading.Thread(target=long_request, daemon=True)
        worker.start()
        rows = 0
        while rows < 5000:  # the request is stepping: its rows arrive as it goes
            msg = json.loads(ws.recv(timeout=10))
            rows += len(msg.get("rows", []))
        proc.send_signal(signal.SIGTERM)
        closed: dict[str, Any] | None = None
        try:
            while True:
                msg = json.loads(ws.recv(timeout=30))
                if msg["type"] == "closed":
                    closed = msg
        except ConnectionClosed:
            pass
        code = ws.close_code
        proc.wait(timeout=60)  # (that it did not wait for the request: its answer, below)
        worker.join(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert closed is not None and "shutting down" in closed["reason"]
    assert code == 1001
    assert proc.returncode is not None
    # the long request was answered cut short or its connection closed: a server that waited
    # for it would have answered all 1,000,000 steps
    assert "r" in answer or "error" in answer
    if "r" in answer:
        assert answer["r"].status_code == 200 and answer["r"].json()["step"] < 1_000_000
