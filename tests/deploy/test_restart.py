"""A worker of ``serve --workers`` that dies is restarted and the lab keeps serving (server/front/supervise.py).

The lab itself: ``serve --workers 2`` on loopback, a session on each worker and a stream open
on w0's, then ``kill -9`` of w1: w0's stream and REST carry on, w1's old id answers 503 while
w1 is down and, once it is back, is the same session (server/runs/restore.py): paused, private, its
rows byte for byte those w1 had stepped up to its last checkpoint, its stream serving again; a
new session lands on w1 and steps; the home worker w0 killed in turn comes back with
``default`` and its session while w1 serves on; a second kill of w1, past
``IWIP_WORKER_RESTARTS=1``, stops the lab saying why. The front's answer for a worker that is
down, the restart budget (fake clock), and SIGTERM during a restart (fake workers that never
answer, each with a child) without orphans are tested apart; so is ``kill -9`` of the front
(its workers stop, and a new front gives their sessions back, no row lost, a share link
handed out before joining again).
"""

from __future__ import annotations

import asyncio
import io
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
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
from server.front.supervise import RestartBudget, Worker
from server.front.workers_front import Router, handle
from server.runs.restore import NOTE
from server.settings import Settings
from server.streaming.view import MAGIC
from server.workers import PeerLists, tag_of
from sim_core import replay
from sim_core.io.logcsv import write_csv

from .drive import _ws, stream_two_batches, wait_health

RESTARTING = {"detail": "worker w1 is restarting; retry shortly"}
CHECKPOINT = 0.5  # s of wall clock between the run library's checkpoints


def _csv(log: np.ndarray) -> str:
    buf = io.StringIO()
    write_csv(log, buf)
    return buf.getvalue()


def test_the_restart_budget_counts_restarts_within_the_window_only() -> None:
    now = [100.0]
    budget = RestartBudget(limit=2, window=60.0, clock=lambda: now[0])
    assert budget.take()
    now[0] = 130.0
    assert budget.take()
    assert not budget.take()  # a third within 60 s: spent
    now[0] = 159.9
    assert not budget.take()
    now[0] = 160.0  # the first restart is 60 s old: it no longer counts
    assert budget.take() and budget.used() == 2  # those of t = 130 and 160
    assert not RestartBudget(limit=0, window=60.0).take()  # 0: a death stops the lab


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


async def _ask(port: int, head: str) -> tuple[int, dict[str, str], bytes]:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    writer.write(head.encode())
    raw = await asyncio.wait_for(reader.read(), 10)
    writer.close()
    top, _, body = raw.partition(b"\r\n\r\n")
    lines = top.decode().split("\r\n")
    headers = {k.lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:])}
    return int(lines[0].split(" ")[1]), headers, body


def test_the_front_answers_503_for_a_worker_that_is_down_and_sends_new_sessions_elsewhere() -> None:
    dead_port = free_port()  # nothing listens there
    sleeper = subprocess.Popen(["sleep", "30"])
    gone = subprocess.Popen(["true"])
    gone.wait()
    try:
        w0 = Worker("w0", dead_port, proc=sleeper, up=True)  # alive yet unreachable: a plain 502
        w1 = Worker("w1", dead_port, up=False)  # being restarted
        router = Router([w0, w1], home="w0")

        async def run() -> list[tuple[int, dict[str, str], bytes]]:
            server = await asyncio.start_server(lambda r, w: handle(router, r, w), "127.0.0.1", 0)
            port = server.sockets[0].getsockname()[1]
            heads = [
                "GET /api/sessions/w1-abc HTTP/1.1\r\nHost: x\r\n\r\n",
                "GET /api/sessions/w1-abc/stream HTTP/1.1\r\nHost: x\r\nConnection: Upgrade\r\nUpgrade: websocket\r\n"
                "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n",
                "GET /viser/w1-abc/ HTTP/1.1\r\nHost: x\r\n\r\n",
                "GET /api/sessions/w0-abc HTTP/1.1\r\nHost: x\r\n\r\n",
            ]
            out = [await _ask(port, h) for h in heads]
            mute = await asyncio.start_server(lambda r, w: w.close(), "127.0.0.1", 0)  # accepts, answers nothing
            w0.port = mute.sockets[0].getsockname()[1]
            out.append(await _ask(port, heads[3]))  # alive: 502 (after DEATH_WAIT)
            w0.proc = gone
            out.append(await _ask(port, heads[3]))  # dead with the request in its backlog: 503
            mute.close()
            router.pick("POST", "/api/sessions")  # w0; the next would be w1, which is down:
            assert router.pick("POST", "/api/sessions") is w0
            w1.up, w1.proc = True, gone  # marked up, but its process has just exited
            out.append(await _ask(port, heads[0]))
            server.close()
            await server.wait_closed()
            return out

        answers = asyncio.run(run())
    finally:
        sleeper.kill()
        sleeper.wait()
    for status, headers, body in answers[:3] + answers[6:]:
        assert status == 503 and json.loads(body) == RESTARTING and headers["retry-after"] == "1"
    assert [(status, json.loads(body)["detail"]) for status, _, body in answers[3:6]] == [
        (502, "worker w0 is not reachable"),
        (502, "worker w0 closed the connection without an answer"),
        (503, "worker w0 is restarting; retry shortly"),
    ]


FAKE_WORKER = """
import os, subprocess, sys, time
child = subprocess.Popen(["sleep", "120"])
with open(os.path.join(sys.argv[1], f"{os.getpid()}.pids"), "w") as f:
    f.write(f"{os.getpid()} {child.pid}")
time.sleep(120)
"""

FAKE_FRONT = """
import asyncio, sys
from server.main import bind
from server.front.supervise import Supervisor, Worker, spawn
from server.front.workers_front import Router, run_front

cmd = lambda port: [sys.executable, "-c", sys.argv[2], sys.argv[1]]
workers = [Worker("w0", 1, up=True)]
workers[0].proc = spawn(cmd(1), {})
supervisor = Supervisor(workers, token=None, restarts=3, window=60.0, command=cmd, env={})
print("stopped as:", asyncio.run(run_front(bind("127.0.0.1", 0), Router(workers), supervisor)), flush=True)
"""


def _pids(folder: Path, count: int, timeout: float = 30.0) -> list[tuple[int, int]]:
    end = time.monotonic() + timeout
    while True:
        found = sorted(folder.glob("*.pids"), key=lambda p: p.stat().st_mtime)
        texts = [p.read_text().split() for p in found]
        if len(texts) >= count and all(len(t) == 2 for t in texts):
            return [(int(a), int(b)) for a, b in texts]
        assert time.monotonic() < end, f"{count} fake workers did not start"
        time.sleep(0.05)


@pytest.mark.timeout(60)
def test_sigterm_during_a_restart_stops_the_front_and_leaves_no_process_behind(tmp_path: Path) -> None:
    front = subprocess.Popen(
        [sys.executable, "-c", FAKE_FRONT, str(tmp_path), FAKE_WORKER],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parents[2],
    )
    try:
        [(first, first_child)] = _pids(tmp_path, 1)
        os.kill(first, signal.SIGKILL)  # its child is orphaned: the supervisor ends it with the group
        (_, _), (second, second_child) = _pids(tmp_path, 2)  # the restart: it never answers /api/health
        assert _alive(second)
        front.send_signal(signal.SIGTERM)
        out, err = front.communicate(timeout=30)
    finally:
        if front.poll() is None:
            front.kill()
            front.wait()
    assert front.returncode == 0 and "stopped as: stopped" in out, (out, err)
    assert "worker w0 (pid" in err and "exited with status -9 (SIGKILL)" in err and "restart 1 of 3" in err, err
    assert "worker w0 is back" not in err
    end = time.monotonic() + 10
    while any(_alive(p) for p in (first_child, second, second_child)) and time.monotonic() < end:
        time.sleep(0.05)
    assert not any(_alive(p) for p in (first, first_child, second, second_child))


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


def _env(pid: int) -> dict[str, str]:
    """Process ``pid``'s environment (as it started)."""
    items = Path(f"/proc/{pid}/environ").read_bytes().decode().split("\0")
    return dict(item.split("=", 1) for item in items if "=" in item)


def _workers_of(front: int) -> dict[str, int]:
    """tag -> pid of the front's child processes (from their environment)."""
    children = Path(f"/proc/{front}/task/{front}/children").read_text().split()
    return {_env(pid)["IWIP_WORKER_ID"]: pid for pid in map(int, children)}


def _dead(pid: int, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while _alive(pid):
        assert time.monotonic() < end, f"process {pid} still runs"
        time.sleep(0.01)


def _serve(data_dir: Path, port: int) -> subprocess.Popen[str]:
    """``serve --workers 2`` on ``port`` with its run library in ``data_dir`` (stderr piped)."""
    env = {
        **os.environ,
        "IWIP_WORKER_RESTARTS": "1",
        "IWIP_WORKER_RESTART_WINDOW": "600",
        "IWIP_DATA_DIR": str(data_dir),  # the runs its killed workers leave recording stay here
        "IWIP_RUNLIB_CHECKPOINT": str(CHECKPOINT),
    }
    env.pop("IWIP_TOKEN", None)
    cmd = [
        sys.executable,
        "-m",
        "iwip_lab.cli.main",
        "serve",
        "--workers",
        "2",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
    ]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], int, list[str]]]:
    """``serve --workers 2`` on loopback with one restart allowed per worker, its run library of its
    own checkpointing every ``CHECKPOINT`` s; (front, port, stderr lines)."""
    port = free_port()
    front = _serve(tmp_path, port)
    lines: list[str] = []
    assert front.stderr is not None
    stderr = front.stderr
    reader = threading.Thread(target=lambda: lines.extend(iter(stderr.readline, "")), daemon=True)
    reader.start()
    try:
        wait_health(f"http://127.0.0.1:{port}", timeout=120)
        yield front, port, lines
    finally:
        if front.poll() is None:
            front.terminate()
            try:
                front.wait(timeout=15)
            except subprocess.TimeoutExpired:
                front.kill()
                front.wait()
        reader.join(timeout=5)


@pytest.mark.timeout(120)
def test_a_worker_killed_with_sigkill_is_restarted_and_the_other_keeps_serving(
    lab: tuple[subprocess.Popen[str], int, list[str]],
) -> None:
    front, port, lines = lab
    host = f"127.0.0.1:{port}"
    pids = _workers_of(front.pid)
    assert set(pids) == {"w0", "w1"}
    alice = httpx.Client(base_url=f"http://{host}", timeout=30)
    alice.get("/")  # the identity cookie
    made = {
        tag_of(r.json()["id"]): r.json()["id"]
        for r in (alice.post("/api/sessions", json={"start": True}) for _ in range(2))
    }
    assert set(made) == {"w0", "w1"}
    watch = StreamWatch(host, made["w0"], alice.cookies)
    watch.start()
    try:
        end = time.monotonic() + 20
        while not watch.times and time.monotonic() < end:
            time.sleep(0.02)
        before = alice.get(f"/api/sessions/{made['w1']}/export.csv").text  # the rows w1 has stepped so far
        time.sleep(3 * CHECKPOINT)  # the run library holds them
        os.kill(pids["w1"], signal.SIGKILL)
        _dead(pids["w1"])
        killed = time.monotonic()
        seen: list[int] = []
        while True:  # w1's old id, polled until w1 is back; w0 answers throughout
            try:
                r = alice.get(f"/api/sessions/{made['w1']}")
            except Exception as exc:
                waited = time.monotonic() - killed
                raise AssertionError(f"w1's old id failed {waited:.1f} s after the kill; seen {seen}; {lines}") from exc
            seen.append(r.status_code)
            if r.status_code == 503:
                assert r.json() == RESTARTING
            assert alice.get(f"/api/sessions/{made['w0']}").status_code == 200
            listed = alice.get("/api/sessions")
            assert listed.status_code == 200 and made["w0"] in [s["id"] for s in listed.json()]
            if r.status_code != 503:
                break
            assert time.monotonic() - killed < 90, "w1 did not come back"
            time.sleep(0.05)
        assert seen[0] == 503 and seen[-1] == 200, seen  # down, then back with the session (server/runs/restore.py)
        restored = r.json()
        assert restored["state"] == "paused" and restored["reason"] == NOTE.format(t=restored["t"]), restored
        after = alice.get(f"/api/sessions/{made['w1']}/export.csv").text
        assert after.startswith(before) and len(after) > len(before)  # byte for byte, up to the last checkpoint
        doc = alice.get(f"/api/sessions/{made['w1']}/config").json()
        assert doc["steps"] == restored["step"] and _csv(replay(doc).log) == after
        assert httpx.get(f"http://{host}/api/sessions/{made['w1']}").status_code == 404  # still private
        assert {s["id"] for s in alice.get("/api/sessions").json()} == {"default", made["w0"], made["w1"]}
        assert alice.post(f"/api/sessions/{made['w1']}/control", json={"action": "start"}).status_code == 200
        hello, end_step = stream_two_batches(host, made["w1"], alice.cookies, None)  # the page's stream URL
        assert hello["first_step"] >= restored["step"] and end_step > restored["step"]
        back = time.monotonic()
        fresh = [alice.post("/api/sessions", json={"start": False}).json()["id"] for _ in range(2)]
        on_w1 = next(sid for sid in fresh if tag_of(sid) == "w1")
        stepped = alice.post(f"/api/sessions/{on_w1}/control", json={"action": "step", "steps": 250})
        assert stepped.status_code == 200 and stepped.json()["step"] == 250, stepped.text
        time.sleep(0.5)
        assert watch.error is None, watch.error
        assert any(t < killed for t in watch.times) and any(t > back for t in watch.times), (
            len(watch.times),
            watch.times[:1],
            watch.times[-1:],
            killed,
            back,
        )
        assert any("worker w1 (pid" in line and "SIGKILL" in line and "restart 1 of 1" in line for line in lines), lines
        assert any("worker w1 is back" in line for line in lines), lines
        again = _workers_of(front.pid)
        assert again["w0"] == pids["w0"] and again["w1"] != pids["w1"]  # w0 untouched
    finally:
        watch.stop.set()
        watch.ws.close()
    os.kill(pids["w0"], signal.SIGKILL)  # the home worker: the page is down, w1's sessions are not
    _dead(pids["w0"])
    pages: list[int] = []
    while not pages or pages[-1] == 503:
        pages.append(alice.get("/").status_code)
        assert alice.get(f"/api/sessions/{on_w1}").status_code == 200
        assert len(pages) < 2000, "w0 did not come back"
        time.sleep(0.05)
    assert pages[0] == 503 and pages[-1] == 200, pages
    shared = alice.get("/api/sessions/default").json()  # it ran from the start (IWIP_DEFAULT_AUTOSTART)
    assert shared["id"] == "default" and shared["reason"] == NOTE.format(t=shared["t"]) and shared["t"] > 0, shared
    again_w0 = alice.get(f"/api/sessions/{made['w0']}").json()  # w0's session is back too
    assert again_w0["state"] == "paused" and again_w0["reason"] == NOTE.format(t=again_w0["t"]), again_w0
    last = _workers_of(front.pid)
    assert last["w1"] == again["w1"] and last["w0"] != pids["w0"]
    os.kill(last["w1"], signal.SIGKILL)  # past IWIP_WORKER_RESTARTS=1: the lab stops
    assert front.wait(timeout=30) == 1
    time.sleep(0.2)
    assert any("after 1 restarts within 600 s" in line and "the lab stopped" in line for line in lines), lines
    _dead(last["w0"])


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
    assert made.status_code == 503 and made.json() == RESTARTING


@pytest.mark.timeout(120)
def test_the_workers_stop_when_their_front_is_killed_and_a_new_front_gives_their_sessions_back(
    lab: tuple[subprocess.Popen[str], int, list[str]], tmp_path: Path
) -> None:
    """kill -9 of the front leaves no worker running: each follows its parent (server/front/supervise.py:
    follow_parent) and stops itself within about half a second, its sessions' rows handed to the
    run library and their runs left to restore; the front started again (as systemd does) gives
    every session back with every row it had stepped, none lost, and its share key: the link
    handed out before the kill joins another browser."""
    front, port, _lines = lab
    pids = _workers_of(front.pid)
    assert set(pids) == {"w0", "w1"}
    alice = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30)
    alice.get("/")  # the identity cookie
    made = [alice.post("/api/sessions", json={"start": False}).json()["id"] for _ in range(2)]
    assert {tag_of(sid) for sid in made} == {"w0", "w1"}
    for n, sid in zip((1200, 2300), made, strict=True):  # paused with every row stepped: none to lose
        assert alice.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": n}).status_code == 200
    before = {sid: alice.get(f"/api/sessions/{sid}/export.csv").text for sid in made}
    key = alice.post(f"/api/sessions/{made[1]}/share").json()["key"]  # a link handed out before the kill
    handoffs = Path(_env(pids["w0"])["IWIP_HANDOFF_SOCKET"]).parent  # (server/front/handoff.py)
    assert handoffs.is_dir()
    os.kill(front.pid, signal.SIGKILL)
    front.wait(timeout=10)
    for pid in pids.values():
        _dead(pid, timeout=20)
    assert not handoffs.exists()  # the last worker out removed the dead front's folder
    port2 = free_port()
    again = _serve(tmp_path, port2)
    try:
        wait_health(f"http://127.0.0.1:{port2}", timeout=120)
        alice2 = httpx.Client(base_url=f"http://127.0.0.1:{port2}", timeout=30, cookies=alice.cookies)
        for sid, steps in zip(made, (1200, 2300), strict=True):
            back = alice2.get(f"/api/sessions/{sid}").json()
            assert back["state"] == "paused" and back["step"] == steps, back
            assert back["reason"] == NOTE.format(t=back["t"])
            assert alice2.get(f"/api/sessions/{sid}/export.csv").text == before[sid]  # every row, byte for byte
            assert httpx.get(f"http://127.0.0.1:{port2}/api/sessions/{sid}").status_code == 404  # still private
        bob = httpx.Client(base_url=f"http://127.0.0.1:{port2}", timeout=30)
        bob.get("/")  # the identity cookie, then the link's key: it joins as before the kill
        assert bob.post(f"/api/sessions/{made[1]}/join", json={"key": key}).json()["step"] == 2300
        assert bob.get(f"/api/sessions/{made[1]}").status_code == 200
        assert bob.get(f"/api/sessions/{made[0]}").status_code == 404  # the key is that session's only
    finally:
        again.terminate()
        again.wait(timeout=30)
