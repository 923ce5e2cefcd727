"""``iwip-lab serve --workers 2``: two lab processes behind one port behave as one lab.

The real command in a subprocess, with a token: sessions land on both workers (their ids
say which), each reached by its id for the API, the binary stream and the 3D view through
the routing front; ``default`` shared, private sessions private, the list spanning both
workers, and SIGTERM closing every stream with ``closed`` and 1001 (docs/api.md).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import websockets.exceptions
import websockets.sync.client

from iwip_lab.served import free_port
from server.workers import route, tag_of

from .drive import drive, wait_health

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "a-token-for-the-front"


def test_route_follows_the_id_tag_else_the_home_worker() -> None:
    tags = {"w0", "w1", "w2"}
    assert route("w2-abcdef", tags, "w0") == "w2"
    assert route("default", tags, "w0") == "w0"
    assert route("w7-abcdef", tags, "w0") == "w0"  # a tag no worker has: the home
    assert route("mine", tags, "w0") == "w0" and tag_of("W1-x") is None and tag_of("w1x") is None


@pytest.mark.timeout(180)
def test_two_workers_behind_one_port_behave_as_one_lab() -> None:
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("IWIP_")}
    env.update(IWIP_DEFAULT_AUTOSTART="true", IWIP_DATA_DIR=os.environ.get("IWIP_DATA_DIR", ""))
    cmd = [sys.executable, "-m", "iwip_lab.cli", "serve", "--workers", "2", "--port", str(port), "--token", TOKEN]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_health(f"http://127.0.0.1:{port}", token=TOKEN)
        found = drive(f"127.0.0.1:{port}", token=TOKEN)
        tags = [tag_of(sid) for sid in found["made"]]
        assert set(tags) == {"w0", "w1"}, tags  # both workers hold sessions
        assert found["refused_3d"] and all(n > 0 for n in found["views"].values())
        ws = websockets.sync.client.connect(
            f"ws://127.0.0.1:{port}/api/sessions/default/stream",
            additional_headers={"Authorization": f"Bearer {TOKEN}"},
            max_size=None,
        )
        assert json.loads(ws.recv(timeout=20))["type"] == "hello"
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        last = None
        try:
            while True:
                msg = ws.recv(timeout=10)
                if isinstance(msg, str):
                    last = json.loads(msg)
        except websockets.exceptions.ConnectionClosed as closed:
            code = closed.rcvd.code if closed.rcvd else None
        assert last is not None and last["type"] == "closed" and code == 1001, (last, code)
        assert proc.wait(timeout=15) == 0
        assert time.monotonic() - t0 < 15
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.returncode not in (0, None):
            print(proc.stderr.read() if proc.stderr else "")
