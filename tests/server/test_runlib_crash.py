"""The run library survives ``kill -9`` of the server: a served lab runs, stores a run (reset),
runs on and is killed; restarted on the same data folder, the stored run is complete and the
live run is there up to its last checkpoint (at most one checkpoint interval lost), both equal
to headless twins; the live run's session is back (server/runs/restore.py), paused at its last
stored step, still private, its rows those of the run."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import numpy as np
import pytest

from bench.served import free_port
from server.runs.restore import NOTE
from sim_core import replay
from sim_core.io.logcsv import write_csv

from .helpers import headless

pytestmark = pytest.mark.integration  # a lab in a subprocess, killed

CHECKPOINT = 1.0  # s of wall clock between checkpoints
SPEED = 10.0
DT = 1e-3  # the default preset's control period, s


@contextmanager
def lab(data_dir: Path) -> Iterator[tuple[subprocess.Popen[bytes], httpx.Client]]:
    """``iwip-lab serve`` on a free port with its data in ``data_dir``; killed (-9) on exit if still alive."""
    port = free_port()
    env = {
        **os.environ,
        "IWIP_DATA_DIR": str(data_dir),
        "IWIP_RUNLIB_CHECKPOINT": str(CHECKPOINT),
        "IWIP_DEFAULT_AUTOSTART": "false",
    }
    env.pop("IWIP_TOKEN", None)
    cmd = [
        sys.executable,
        "-m",
        "iwip_lab.cli.main",
        "serve",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=5).raise_for_status()
                break
            except httpx.HTTPError:
                assert proc.poll() is None and time.monotonic() < deadline, "the lab did not start"
                time.sleep(0.2)
        yield proc, httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=30)


def _csv(log: np.ndarray) -> str:
    buf = io.StringIO()
    write_csv(log, buf)
    return buf.getvalue()


@pytest.mark.timeout(240)
def test_runs_survive_kill_9_losing_at_most_the_last_checkpoint_interval(tmp_path: Path) -> None:
    cookies: httpx.Cookies
    with lab(tmp_path) as (proc, http):
        assert http.post("/api/sessions", json={"id": "crash", "start": True, "speed": SPEED}).status_code == 201
        time.sleep(1.5)
        http.post("/api/sessions/crash/control", json={"action": "pause"})
        stored_steps = http.get("/api/sessions/crash").json()["step"]
        assert http.post("/api/sessions/crash/control", json={"action": "reset"}).status_code == 200
        http.post("/api/sessions/crash/control", json={"action": "start"})
        time.sleep(3.5)
        live_steps = http.get("/api/sessions/crash").json()["step"]
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        cookies = http.cookies  # the browser's identity outlives the server

    with lab(tmp_path) as (_proc, http):
        http.cookies = cookies
        runs = {r["reason"]: r for r in http.get("/api/runs").json() if r["session"] == "crash"}
        assert set(runs) == {"reset", None}, runs  # the interrupted run is recorded again (server/runs/restore.py)
        done, cut = runs["reset"], runs[None]
        assert done["steps"] == stored_steps and done["lost_rows"] == 0
        doc = http.get(f"/api/runs/{done['id']}/replay.json").json()
        assert http.get(f"/api/runs/{done['id']}/export.csv").text == _csv(replay(doc).log)

        per_interval = round(CHECKPOINT * SPEED / DT)  # steps run in one checkpoint interval
        # all but the last interval is there (half an interval more for the writer and the loop under load)
        assert live_steps - 1.5 * per_interval <= cut["steps"] <= live_steps + per_interval, (cut, live_steps)
        assert cut["steps"] > 0 and cut["state"] == "recording"
        twin = headless()
        twin.step(cut["steps"])
        assert http.get(f"/api/runs/{cut['id']}/export.csv").text == _csv(twin.log)
        assert httpx.get(f"{http.base_url}/api/runs/{cut['id']}").status_code == 404  # another browser: not there
        back = http.get("/api/sessions/crash").json()  # the session is back, paused where the run's rows end
        assert back["state"] == "paused" and back["step"] == cut["steps"], back
        assert back["reason"] == NOTE.format(t=cut["steps"] * DT)
        assert http.get("/api/sessions/crash/export.csv").text == _csv(twin.log)
        assert httpx.get(f"{http.base_url}/api/sessions/crash").status_code == 404  # still private
