"""Heavy reads (rows, exports of live and stored runs, stream history replays) are made off the lab's
interpreter, share the job cap and have a size bound: a watched 1 kHz session keeps time while
twenty of them run."""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import scipy.io
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketDenialResponse

from bench.heavy import stored_run
from server.app import create_app
from server.jobs.heavy import offloaded
from server.streaming.queue import Batch
from server.streaming.view import decode_frame
from server.view3d.recording import RECORD_COLUMNS, stride_for
from sim_core.engine import layout as Lo
from sim_core.io.logcsv import iter_csv
from sim_core.runlib import RunLibrary

from .helpers import (
    LiveServer,
    StreamWatch,
    headless,
    isolated_settings,
    jobs_of,
    manager_of,
    runs_of,
    same,
    wait_for,
)
from .test_recording_api import embedded

ROWS = 100_000  # control steps of the busy session and of the stored run (100 s at 1 kHz)

# the requests come from another process (its own GIL), at a lower priority than the lab's
LOAD = """
import hashlib, json, os, sys, threading, urllib.error, urllib.request
os.nice(5)
base, paths, cookie = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
out = [None] * len(paths)
def get(i, path):
    req = urllib.request.Request(base + path, headers={"cookie": cookie})
    digest, size = hashlib.sha256(), 0
    try:
        with urllib.request.urlopen(req, timeout=300) as resp:
            while chunk := resp.read(1 << 20):
                digest.update(chunk)
                size += len(chunk)
            out[i] = [resp.status, size, digest.hexdigest()]
    except urllib.error.HTTPError as exc:
        out[i] = [exc.code, 0, exc.headers.get("retry-after")]
threads = [threading.Thread(target=get, args=(i, p)) for i, p in enumerate(paths)]
for t in threads: t.start()
for t in threads: t.join()
print(json.dumps(out))
"""


def _stored_run(db: Path, steps: int = ROWS) -> str:
    """A finished run of ``steps`` steps, made by a headless simulation straight into the library."""
    sim = headless()
    sim.step(steps)
    return stored_run(db, sim)


def _load(base: str, paths: list[str], cookie: str) -> list[list[object]]:
    out = subprocess.run(
        [sys.executable, "-c", LOAD, base, json.dumps(paths), cookie], capture_output=True, text=True, check=True
    )
    answers: list[list[object]] = json.loads(out.stdout)
    return answers


def _replays(url: str, cookie: str, n: int) -> subprocess.Popen[str]:
    """``n`` history replays of the stream at ``url`` at once, from another process (bench/replays.py)."""
    cmd = [sys.executable, "-m", "bench.replays", url, cookie, str(n)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)


@pytest.mark.timeout(300)
@pytest.mark.alone  # its gap and re-syncs are the CPU another worker's test would take
def test_sixteen_heavy_reads_and_history_replays_leave_a_watched_1khz_session_without_resync_or_long_gap(
    live_server: Callable[..., LiveServer], tmp_path: Path
) -> None:
    db = tmp_path / "runs.sqlite"
    run = _stored_run(db)
    srv = live_server(default_autostart=True, runlib_path=str(db), max_jobs=20)  # every read admitted at once
    with httpx.Client(base_url=srv.http, timeout=120) as http:
        assert http.post("/api/sessions", json={"id": "busy"}).status_code == 201
        r = http.post("/api/sessions/busy/control", json={"action": "step", "steps": ROWS})
        assert r.status_code == 200, r.text
        cookie = "; ".join(f"{k}={v}" for k, v in http.cookies.items())
    rows = "/api/sessions/busy/rows?max_points=1000000"
    exports = [f"/api/runs/{run}/{kind}" for kind in ("export.csv", "export.mat", "replay.json", "rows?format=binary")]
    _load(srv.http, [rows, exports[0]], cookie)  # the formatting process started (a cold start is not the figure)
    watch = StreamWatch(f"{srv.ws}/api/sessions/default/stream")
    try:
        assert wait_for(lambda: len(watch.arrivals) > 10, timeout=30)
        t0 = time.monotonic()
        histories = [
            _replays(f"{srv.ws}/api/sessions/busy/stream?history=1", cookie, 2),
            _replays(f"{srv.ws}/api/sessions/busy/stream?history=1&format=binary", cookie, 2),
        ]
        answers = _load(srv.http, [rows] * 8 + exports * 2, cookie)
        replayed = [json.loads(p.communicate(timeout=240)[0]) for p in histories]
        t1 = time.monotonic()
        assert wait_for(lambda: any(t > t1 for t in watch.arrivals), timeout=30)
    finally:
        watch.close()
    assert [a[0] for a in answers] == [200] * 16, answers
    for pair in replayed:  # each history whole (up to the hello's first step), the same for the same view
        assert [r[:2] for r in pair] == [[101, ROWS]] * 2 and pair[0][2] == pair[1][2], pair
    assert len({a[2] for a in answers[:8]}) == 1 and int(str(answers[0][1])) > ROWS * Lo.N_L * 10  # whole, same
    assert wait_for(lambda: srv.app.state.jobs.active() == [], timeout=10)  # every slot given back
    gap, resyncs = watch.largest_gap(t0, t1), watch.resyncs_between(t0, t1)
    assert resyncs == 0 and gap <= 0.2, f"during {t1 - t0:.1f} s of reads: {resyncs} re-syncs, largest gap {gap:.3f} s"


def test_a_heavy_read_at_the_job_cap_gets_429_and_a_small_one_is_served(make_client: Callable[..., TestClient]) -> None:
    lab = make_client(max_jobs=2)
    assert lab.post("/api/sessions/default/control", json={"action": "step", "steps": 8_000}).status_code == 200
    jobs = jobs_of(lab)
    held = [jobs.acquire("compare"), jobs.acquire("tune", "default")]  # the cap is taken by other jobs
    # 8,000 rows x 29 columns: beyond 4 MiB in JSON or CSV (server/jobs/reads.py), so each takes a slot
    s = "/api/sessions/default"
    heavy = (f"{s}/rows?max_points=1000000", f"{s}/export.csv", f"{s}/bundle.zip")
    for path in heavy:
        r = lab.get(path)
        assert r.status_code == 429 and "IWIP_MAX_JOBS" in r.json()["detail"], (path, r.text)
        assert int(r.headers["retry-after"]) >= 1
    small = lab.get("/api/sessions/default/rows?max_points=100&columns=t")  # 100 values: no slot needed
    assert small.status_code == 200 and len(small.json()["rows"]) == small.json()["n_rows"] <= 100
    for slot in held:
        jobs.release(slot)
    twin = headless()
    twin.step(8_000)
    r = lab.get(heavy[0])
    assert r.status_code == 200 and same(np.array(r.json()["rows"], dtype=float), twin.log)  # every row, exact
    assert r.json()["first_step"] == 0 and r.json()["n_rows"] == 8_000
    assert jobs.active() == []  # the read's slot was given back when its answer ended


def test_exports_beyond_their_size_bound_get_413_naming_the_setting(
    make_client: Callable[..., TestClient], tmp_path: Path
) -> None:
    db = tmp_path / "runs.sqlite"
    run = _stored_run(db, 12_000)
    lab = make_client(runlib_path=str(db), max_read_rows=10_000)
    assert lab.post("/api/sessions/default/control", json={"action": "step", "steps": 12_000}).status_code == 200
    for path in (f"/api/runs/{run}/export.csv", "/api/sessions/default/export.csv", "/api/sessions/default/bundle.zip"):
        r = lab.get(path)
        assert r.status_code == 413 and "IWIP_MAX_READ_ROWS" in r.json()["detail"], (path, r.text)
    window = lab.get("/api/sessions/default/export.csv?t0=1&t1=2")  # a shorter window is served
    assert window.status_code == 200 and window.text.count("\n") == 1 + 1001
    assert manager_of(lab).get("default").sim.k == 12_000  # the session untouched


def test_a_mat_export_beyond_the_session_log_budget_gets_413_naming_it(
    make_client: Callable[..., TestClient], tmp_path: Path
) -> None:
    db = tmp_path / "runs.sqlite"
    run = _stored_run(db, 20_000)  # 20,000 rows x 29 columns x 8 B = 4.64 MB
    lab = make_client(runlib_path=str(db), session_log_budget=4_000_000, server_log_budget=4_000_000)
    r = lab.get(f"/api/runs/{run}/export.mat")
    assert r.status_code == 413 and "IWIP_SESSION_LOG_BUDGET" in r.json()["detail"], r.text


def _decimated(log: np.ndarray, stride: int) -> np.ndarray:
    """Every ``stride``-th row of ``log`` from step 0, plus its last row (docs/api.md, Rows)."""
    rows = log[::stride]
    return rows if (log.shape[0] - 1) % stride == 0 else np.concatenate([rows, log[-1:]])


@dataclass(frozen=True)
class SplitLab:
    """A lab whose session ``w`` ran 12,000 steps, its first rows only in the run library (2 s
    log window, a checkpoint every step), and a stored run of 20,000 steps; with their twins' logs."""

    lab: TestClient
    run: str
    stored: np.ndarray  # the stored run's headless twin's log
    live: np.ndarray  # session w's headless twin's log


@pytest.fixture(scope="module")
def split_lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SplitLab]:
    """One :class:`SplitLab` for the tests that only read it (one lab's start and 12,000 steps instead of one each)."""
    db = tmp_path_factory.mktemp("split") / "runs.sqlite"
    run = _stored_run(db, 20_000)  # 5 pieces of at most 4096 rows
    with TestClient(create_app(isolated_settings(runlib_path=str(db), log_window=2.0, runlib_checkpoint=1e-6))) as lab:
        assert lab.post("/api/sessions", json={"id": "w"}).status_code == 201
        assert lab.post("/api/sessions/w/control", json={"action": "step", "steps": 12_000}).status_code == 200
        assert manager_of(lab).get("w").sim.log_start > 4_000  # its first rows left memory: only the library has them
        stored, live = headless(), headless()
        stored.step(20_000)
        live.step(12_000)
        yield SplitLab(lab, run, stored.log, live.log)


@pytest.mark.integration  # the app (split_lab)
def test_rows_made_in_pieces_are_the_log_decimated_for_stored_runs_and_sessions_reaching_into_the_library(
    split_lab: SplitLab,
) -> None:
    lab, run = split_lab.lab, split_lab.run
    cols = [Lo.L_TH1, Lo.L_TAU]
    cases = [  # (path, log, max_points): many pieces, off-grid last rows, columns without t
        (f"/api/runs/{run}/rows?max_points=1000000", split_lab.stored, 1_000_000),
        (f"/api/runs/{run}/rows?max_points=1000&columns=theta1,tau", split_lab.stored[:, cols], 1000),
        ("/api/sessions/w/rows?max_points=1000000", split_lab.live, 1_000_000),
        ("/api/sessions/w/rows?max_points=7000&columns=theta1,tau", split_lab.live[:, cols], 7000),
    ]
    for path, log, max_points in cases:
        r = lab.get(path).json()
        stride = math.ceil(log.shape[0] / (max_points - 1))  # docs/api.md: k = ceil(steps / (max_points - 1))
        expected = _decimated(log, stride)
        assert (r["stride"], r["first_step"], r["n_rows"]) == (stride, 0, expected.shape[0]), path
        assert same(np.array(r["rows"], dtype=float), expected), path
    window = lab.get(f"/api/runs/{run}/rows?t0=5&t1=15.0005&columns=t&max_points=3000").json()  # stride 4
    t = split_lab.stored[5_000:15_001, Lo.L_T]
    assert window["first_step"] == 5_000 and np.array_equal(np.array(window["rows"])[:, 0], _decimated(t, 4))
    assert lab.get(f"/api/runs/{run}/export.csv").text == "".join(iter_csv(split_lab.stored))


@pytest.mark.timeout(120)
def test_a_client_that_leaves_mid_answer_gives_its_job_slot_back(live_server: Callable[..., LiveServer]) -> None:
    srv = live_server(max_jobs=1)
    with httpx.Client(base_url=srv.http, timeout=60) as http:
        assert http.post("/api/sessions/default/control", json={"action": "step", "steps": 60_000}).status_code == 200
        with http.stream("GET", "/api/sessions/default/rows?max_points=1000000") as r:
            assert r.status_code == 200
            next(r.iter_bytes())  # the answer began: its slot is held
            assert srv.app.state.jobs.active() == [("read", None)]
            assert http.get("/api/sessions/default/export.csv").status_code == 429  # the cap is 1
        # the client closed the connection with most of the answer unread
        assert wait_for(lambda: srv.app.state.jobs.active() == [], timeout=20)
        assert http.get("/api/sessions/default/export.csv").status_code == 200


def lab_reads(monkeypatch: pytest.MonkeyPatch) -> list[tuple[object, ...]]:
    """The lab process's reads of stored rows from now on (the worker is another process: not seen)."""
    decoded: list[tuple[object, ...]] = []
    real = RunLibrary.iter_rows

    def counted(self: RunLibrary, *args: Any, **kwargs: Any) -> Any:
        decoded.append(args)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(RunLibrary, "iter_rows", counted)
    return decoded


@pytest.mark.integration  # the app (split_lab)
def test_binary_rows_and_mat_of_a_session_decode_its_older_rows_in_the_worker_not_the_lab(
    split_lab: SplitLab, monkeypatch: pytest.MonkeyPatch
) -> None:
    lab, log = split_lab.lab, split_lab.live
    decoded = lab_reads(monkeypatch)
    r = lab.get("/api/sessions/w/rows?format=binary&max_points=1000000&columns=theta1,tau")
    assert r.status_code == 200, r.text
    frame = decode_frame(r.content)
    assert (frame["first_step"], frame["steps"], frame["stride"]) == (0, 12_000, 1)
    assert np.array_equal(frame["cols"]["theta1"], log[:, Lo.L_TH1])  # every row, the stored ones first
    assert np.array_equal(frame["cols"]["tau"], log[:, Lo.L_TAU])
    r = lab.get("/api/sessions/w/rows?format=binary&max_points=1000&columns=t")  # decimated across the split
    expected = _decimated(log[:, Lo.L_T], math.ceil(12_000 / 999))
    assert np.array_equal(decode_frame(r.content)["cols"]["t"], expected)
    mat = scipy.io.loadmat(io.BytesIO(lab.get("/api/sessions/w/export.mat").content))
    assert np.array_equal(mat["theta1"].ravel(), log[:, Lo.L_TH1]) and mat["t"].size == 12_000
    assert decoded == []  # none of it decoded in the lab process


def test_recordings_of_a_session_and_a_stored_run_decode_stored_rows_in_the_worker_not_the_lab(
    make_client: Callable[..., TestClient], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    lab = make_client(runlib_path=str(tmp_path / "runs.sqlite"), log_window=2.0, runlib_checkpoint=1e-6)
    assert lab.post("/api/sessions", json={"id": "w"}).status_code == 201
    n = 45_000  # > MAX_POINTS: decimated, the grid across the split between library and memory
    assert lab.post("/api/sessions/w/control", json={"action": "step", "steps": n - 1_000}).status_code == 200
    runs_of(lab).flush()  # the rows written: the next steps let the older ones leave memory
    assert lab.post("/api/sessions/w/control", json={"action": "step", "steps": 1_000}).status_code == 200
    sim = manager_of(lab).get("w").sim
    assert sim.log_start > n // 2, sim.log_start  # only the library has its first rows (trimmed in chunks)
    twin = headless()
    twin.step(n)
    k = stride_for(n)
    ids = [Lo.L[c] for c in RECORD_COLUMNS]
    expected = twin.log[np.append(np.arange(0, n, k), n - 1) if (n - 1) % k else np.arange(0, n, k)][:, ids]
    decoded = lab_reads(monkeypatch)
    live = embedded(lab.get("/api/sessions/w/recording.html").text)
    assert live["stride"] == k and np.array_equal(live["rows"], expected, equal_nan=True)
    assert lab.post("/api/sessions/w/control", json={"action": "reset"}).status_code == 200
    runs_of(lab).flush()
    run = next(r for r in lab.get("/api/runs").json() if r["session"] == "w" and r["steps"] == n)
    stored = embedded(lab.get(f"/api/runs/{run['id']}/recording.html").text)
    assert np.array_equal(stored["rows"], expected, equal_nan=True)
    assert decoded == []  # none of it decoded in the lab process


def _history(ws: Any) -> tuple[int, np.ndarray]:
    """(the hello's first step, the rows of the history batches up to it) of a JSON stream."""
    end = ws.receive_json()["first_step"]
    parts, reached = [], 0
    while reached < end:
        batch = ws.receive_json()
        if batch["type"] == "batch":
            parts.append(np.array(batch["rows"], dtype=float).reshape(batch["steps"], -1))
            reached = batch["first_step"] + batch["steps"]
    return end, np.concatenate(parts)


def test_a_heavy_history_replay_is_encoded_in_the_worker_holds_a_slot_and_gets_429_at_the_cap(
    make_client: Callable[..., TestClient], monkeypatch: pytest.MonkeyPatch
) -> None:
    lab = make_client(max_jobs=1)
    assert lab.post("/api/sessions/default/control", json={"action": "step", "steps": 8_000}).status_code == 200
    twin = headless()
    twin.step(8_000)
    jobs = jobs_of(lab)
    held = jobs.acquire("compare")  # the cap is taken
    stream = "/api/sessions/default/stream?history=1"
    with pytest.raises(WebSocketDenialResponse) as refused, lab.websocket_connect(stream):
        pass  # 8,000 rows x 29 columns: beyond 4 MiB in JSON (server/jobs/reads.py), so it needs a slot
    assert refused.value.status_code == 429 and int(refused.value.headers["retry-after"]) >= 1
    assert "IWIP_MAX_JOBS" in refused.value.json()["detail"]
    encoded_here: list[int] = []  # first steps of the batches the lab process encoded (the worker is another)
    real = Batch._encode

    def counted(self: Batch, codec: Any) -> Any:
        encoded_here.append(self.first_step)
        return real(self, codec)

    monkeypatch.setattr(Batch, "_encode", counted)
    with lab.websocket_connect(f"{stream}&columns=t") as ws:  # small (8,000 values): no slot, encoded here
        end, rows = _history(ws)
    assert end == 8_000 and np.array_equal(rows[:, 0], twin.log[:, Lo.L_T]) and min(encoded_here) < end
    jobs.release(held)
    encoded_here.clear()
    with lab.websocket_connect(stream) as ws:
        end, rows = _history(ws)
        assert jobs.active() == []  # the history sent: its slot given back, the stream goes on
    assert end == 8_000 and same(rows, twin.log)  # every row, exact
    assert [step for step in encoded_here if step < end] == []  # none of it encoded in the lab (live ones are)


@pytest.mark.timeout(120)
def test_a_served_lab_answers_a_history_beyond_the_job_cap_with_http_429_instead_of_the_upgrade(
    live_server: Callable[..., LiveServer],
) -> None:
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    srv = live_server(max_jobs=1)
    with httpx.Client(base_url=srv.http, timeout=60) as http:
        assert http.post("/api/sessions/default/control", json={"action": "step", "steps": 8_000}).status_code == 200
    held = srv.app.state.jobs.acquire("compare")  # the cap is taken
    try:
        with pytest.raises(InvalidStatus) as refused:
            connect(f"{srv.ws}/api/sessions/default/stream?history=1", open_timeout=60)
        answer = refused.value.response
        assert answer.status_code == 429 and int(answer.headers["retry-after"]) >= 1
        assert b"IWIP_MAX_JOBS" in answer.body
    finally:
        srv.app.state.jobs.release(held)
    with connect(f"{srv.ws}/api/sessions/default/stream?history=1", open_timeout=60, max_size=None) as ws:
        assert json.loads(ws.recv(timeout=60))["type"] == "hello"  # admitted once a slot is free


def test_a_history_waiting_for_the_busy_worker_is_not_dropped_as_a_stalled_client(
    make_client: Callable[..., TestClient],
) -> None:
    lab = make_client(stalled_client_timeout=0.5, client_queue=2)
    assert lab.post("/api/sessions/default/control", json={"action": "step", "steps": 8_000}).status_code == 200
    assert lab.post("/api/sessions/default/control", json={"action": "start"}).status_code == 200  # batches queue up
    twin = headless()
    twin.step(8_000)
    offloaded(time.sleep, 0.1)  # the worker process started
    busy = threading.Thread(target=offloaded, args=(time.sleep, 3.0))  # the one worker busy with another read
    busy.start()
    try:
        with lab.websocket_connect("/api/sessions/default/stream?history=1") as ws:
            end, rows = _history(ws)  # waits for the worker, its queue full, longer than the stalled timeout
        assert end >= 8_000 and same(rows[:8_000], twin.log)  # whole: the server was behind, not the client
    finally:
        busy.join()


def test_a_streamed_read_holds_at_most_three_parts_in_the_lab_at_once() -> None:
    """docs/api.md's memory per request: JSON rows and CSV hold at most 3 parts in flight (the
    one being sent and ``AHEAD`` formatted ahead in the worker), however long the read."""
    from server.jobs import heavy

    drawn = 0

    def parts() -> Iterator[tuple[bytes]]:
        nonlocal drawn
        for i in range(1, 21):
            drawn += 1
            yield (b"x" * i,)

    sent: list[int] = []
    for size in heavy.iter_offloaded(len, parts()):
        assert drawn - len(sent) <= 3, f"{drawn - len(sent)} parts held at once"
        sent.append(size)
    assert sent == list(range(1, 21)) and heavy.AHEAD + 1 == 3
