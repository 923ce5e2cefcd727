"""One lab process behind nginx that dies is restarted (as systemd's ``Restart=on-failure`` does) and
the lab keeps serving: the shipped nginx configuration over two lab processes (tests/deploy/labs.py).

A session on each process and a stream open on w0's, then ``kill -9`` of w1: w0's stream and
REST carry on, nginx answers w1's old id with 503 ``Retry-After: 1`` while w1 is down, the
session list leaves w1 out and says so; w1 started again gives the same session back
(server/runs/restore.py): paused, private, its rows byte for byte those w1 had stepped up to its
last checkpoint, its stream serving again; a new session lands on w1 again and steps. The home
worker w0 killed in turn: the page answers 503 while w1's sessions serve on, and w0 comes back
with ``default`` and its session.
"""

from __future__ import annotations

import io
import json
import struct
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse
from starlette.routing import Route
from starlette.testclient import TestClient

from bench.served import free_port
from server.ids import tag_of
from server.runs.restore import NOTE
from server.settings import Settings
from server.streaming.view import MAGIC
from server.workers import PeerLists
from sim_core import replay
from sim_core.io.logcsv import write_csv

from .drive import _ws, stream_two_batches
from .labs import RESTARTING, Deployment, deployed, session_on

CHECKPOINT = 0.5  # s of wall clock between the run library's checkpoints


def _csv(log: np.ndarray) -> str:
    buf = io.StringIO()
    write_csv(log, buf)
    return buf.getvalue()


class StreamWatch(threading.Thread):
    """Reads a session's binary stream, checking that its rows stay consecutive; times each batch."""

    def __init__(self, host: str, sid: str, cookies: httpx.Cookies) -> None:
        super().__init__(daemon=True)
        self.ws = _ws(f"ws://{host}/api/sessions/{sid}/stream?format=binary&columns=t,theta1", cookies, None)
        self.hello = json.loads(self.ws.recv(timeout=20))
        self.times: list[float] = []
        self.error: BaseException | None = None
        self.stop = threading.Event()

    def run(self) -> None:
        end = None
        try:
            while not self.stop.is_set():
                frame = self.ws.recv(timeout=20)
                if not isinstance(frame, bytes):
                    continue
                assert frame[:4] == MAGIC
                first_step, steps = struct.unpack_from("<QQ", frame, 16)
                assert end is None or first_step == end, (first_step, end)  # none lost
                end = first_step + steps
                self.times.append(time.monotonic())
        except BaseException as exc:  # reported by the test
            if not self.stop.is_set():
                self.error = exc


def _down(http: httpx.Client, path: str) -> None:
    """nginx's answer for a lab process that is down: 503, the JSON detail, ``Retry-After: 1``."""
    r = http.get(path)
    assert r.status_code == 503 and r.json() == RESTARTING and r.headers["retry-after"] == "1", (r, r.text)


def _back(http: httpx.Client, path: str, timeout: float = 120.0) -> httpx.Response:
    """Poll ``path`` until the restarted process answers anything but 503."""
    end = time.monotonic() + timeout
    while (r := http.get(path)).status_code == 503:
        assert time.monotonic() < end, f"{path}: still 503 after {timeout:g} s"
        time.sleep(0.05)
    return r


def _kill_w1_and_restart(lab: Deployment, alice: httpx.Client, made: dict[str, str], watch: StreamWatch) -> None:
    before = alice.get(f"/api/sessions/{made['w1']}/export.csv").text  # the rows w1 has stepped so far
    time.sleep(3 * CHECKPOINT)  # the run library holds them
    lab.labs["w1"].kill()
    killed = time.monotonic()
    _down(alice, f"/api/sessions/{made['w1']}")  # nginx: its process is down
    assert alice.get(f"/api/sessions/{made['w0']}").status_code == 200  # the other answers
    listed = alice.get("/api/sessions")
    assert listed.status_code == 200 and [s["id"] for s in listed.json()] == ["default", made["w0"]]
    assert listed.headers["x-iwip-missing-workers"] == "w1"
    away = alice.post("/api/sessions", json={"start": False})  # a new session: to the one that is up
    assert away.status_code == 201 and tag_of(away.json()["id"]) == "w0", away.text
    assert alice.delete(f"/api/sessions/{away.json()['id']}").status_code == 204
    lab.restart("w1")  # as systemd would, RestartSec later
    restored = _back(alice, f"/api/sessions/{made['w1']}").json()
    assert restored["state"] == "paused" and restored["reason"] == NOTE.format(t=restored["t"]), restored
    after = alice.get(f"/api/sessions/{made['w1']}/export.csv").text
    assert after.startswith(before) and len(after) > len(before)  # byte for byte, up to the last checkpoint
    doc = alice.get(f"/api/sessions/{made['w1']}/config").json()
    assert doc["steps"] == restored["step"] and _csv(replay(doc).log) == after
    assert httpx.get(f"http://{lab.host}/api/sessions/{made['w1']}").status_code == 404  # still private
    assert {s["id"] for s in alice.get("/api/sessions").json()} == {"default", made["w0"], made["w1"]}
    assert alice.post(f"/api/sessions/{made['w1']}/control", json={"action": "start"}).status_code == 200
    hello, end_step = stream_two_batches(lab.host, made["w1"], alice.cookies, None)  # the page's stream URL
    assert hello["first_step"] >= restored["step"] and end_step > restored["step"]
    back = time.monotonic()
    time.sleep(0.5)
    assert watch.error is None, watch.error
    assert any(t < killed for t in watch.times) and any(t > back for t in watch.times), (len(watch.times), killed, back)


@pytest.mark.timeout(400)
def test_a_lab_process_killed_with_sigkill_is_restarted_and_the_other_keeps_serving(tmp_path: Path) -> None:
    with deployed(tmp_path, token=None, env={"IWIP_RUNLIB_CHECKPOINT": str(CHECKPOINT)}) as lab:
        alice = httpx.Client(base_url=f"http://{lab.host}", timeout=30)
        alice.get("/")  # the identity cookie
        ids = [alice.post("/api/sessions", json={"start": True}).json()["id"] for _ in range(2)]
        made = {str(tag_of(sid)): sid for sid in ids}
        assert set(made) == {"w0", "w1"}  # (new sessions go to the workers in turn)
        watch = StreamWatch(lab.host, made["w0"], alice.cookies)
        watch.start()
        try:
            end = time.monotonic() + 20
            while not watch.times and time.monotonic() < end:
                time.sleep(0.02)
            _kill_w1_and_restart(lab, alice, made, watch)
        finally:
            watch.stop.set()
            watch.ws.close()
        on_w1 = session_on(alice, "w1")  # w1 takes new sessions again
        stepped = alice.post(f"/api/sessions/{on_w1}/control", json={"action": "step", "steps": 250})
        assert stepped.status_code == 200 and stepped.json()["step"] == 250, stepped.text
        lab.labs["w0"].kill()  # the home worker: the page is down, w1's sessions are not
        _down(alice, "/")
        assert alice.get(f"/api/sessions/{on_w1}").status_code == 200
        lab.restart("w0")
        assert _back(alice, "/").status_code == 200
        shared = alice.get("/api/sessions/default").json()  # it ran from the start (IWIP_DEFAULT_AUTOSTART)
        assert shared["id"] == "default" and shared["reason"] == NOTE.format(t=shared["t"]) and shared["t"] > 0, shared
        again_w0 = alice.get(f"/api/sessions/{made['w0']}").json()  # w0's session is back too
        assert again_w0["state"] == "paused" and again_w0["reason"] == NOTE.format(t=again_w0["t"]), again_w0


def test_a_worker_lists_its_sessions_without_a_peer_that_is_down_and_says_which() -> None:
    async def own(request: Request) -> JSONResponse:
        return JSONResponse([{"id": "default", "created": 1.0}, {"id": "w0-a", "created": 2.0}])

    app = Starlette(routes=[Route("/api/sessions", own, methods=["GET", "POST"])])
    settings = Settings(worker_id="w0", home_worker="w0", peers={"w1": f"http://127.0.0.1:{free_port()}"})
    client = TestClient(PeerLists(app, settings))
    listed = client.get("/api/sessions")
    assert listed.status_code == 200 and [s["id"] for s in listed.json()] == ["default", "w0-a"]
    assert listed.headers["x-iwip-missing-workers"] == "w1"
    made = client.post("/api/sessions", json={"id": "w1-mine"})  # its home is down
    assert made.status_code == 503 and made.json() == {"detail": "worker w1 is restarting; retry shortly"}
