"""The loop never waits on a request: long steps, exports and compares run beside it, over real TCP.

The tests check that the default stream flows during the work (batches all along); how
large its gaps and re-syncs are on this machine is ``./lab bench loop``'s figure."""

from __future__ import annotations

import hashlib
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
import pytest

from sim_core.io.logcsv import iter_csv

from .helpers import LiveServer, StreamWatch, headless, same, wait_for

EIGHT_EXPORTS = """
import hashlib, sys, threading, httpx
url, cookie = sys.argv[1], sys.argv[2]
digests = [""] * 8
def get(i):
    r = httpx.get(url, headers={"cookie": cookie}, timeout=150)
    r.raise_for_status()
    digests[i] = hashlib.sha256(r.content).hexdigest()
threads = [threading.Thread(target=get, args=(i,)) for i in range(8)]
for t in threads: t.start()
for t in threads: t.join()
print(" ".join(digests))
"""


@pytest.mark.timeout(180)
def test_a_million_step_request_leaves_another_clients_stream_flowing(live_server: Callable[..., LiveServer]) -> None:
    srv = live_server(default_autostart=True)
    with httpx.Client(base_url=srv.http, timeout=150) as http:
        # 4 RK4 substeps a step: a million steps take well over 0.5 s, so a stall would show
        http.post("/api/sessions", json={"id": "busy", "params": {"sim.substeps": 4}}).raise_for_status()
        watch = StreamWatch(f"{srv.ws}/api/sessions/default/stream")
        try:
            assert wait_for(lambda: len(watch.arrivals) > 10, timeout=30)
            t0 = time.monotonic()
            r = http.post("/api/sessions/busy/control", json={"action": "step", "steps": 1_000_000})
            t1 = time.monotonic()
            assert r.status_code == 200, r.text
            assert r.json()["step"] == 1_000_000
            assert wait_for(lambda: any(t > t1 for t in watch.arrivals), timeout=30)
        finally:
            watch.close()
    watch.assert_streamed_during(t0, t1, "a million-step request")


@pytest.mark.timeout(120)
def test_a_long_step_request_is_chunked_others_get_the_lock_and_the_rows_are_exact(
    live_server: Callable[..., LiveServer],
) -> None:
    srv = live_server()
    n = 400_000
    with httpx.Client(base_url=srv.http, timeout=100) as http:
        watch = StreamWatch(f"{srv.ws}/api/sessions/default/stream")
        answer: dict[str, Any] = {}

        def step() -> None:
            answer["r"] = http.post("/api/sessions/default/control", json={"action": "step", "steps": n})

        worker = threading.Thread(target=step)
        t0 = time.monotonic()
        worker.start()
        answered_during = 0  # GETs answered while the request still ran
        while worker.is_alive():
            info = httpx.get(f"{srv.http}/api/sessions/default", timeout=60)  # takes the session's lock
            assert info.status_code == 200
            answered_during += worker.is_alive()
            time.sleep(0.05)
        worker.join()
        t1 = time.monotonic()
        assert wait_for(lambda: any(t > t1 for t in watch.arrivals), timeout=30)
        watch.close()
    assert answer["r"].status_code == 200 and answer["r"].json()["step"] == n
    # a lock held for the whole request would answer the first GET only once it ended
    assert answered_during >= 2, f"{answered_during} requests answered during the step request"
    # the session's own clients got the rows while the request ran, not all at its end
    during = [t for t in watch.arrivals if t0 < t < t1]
    assert len(during) >= 3
    twin = headless()
    twin.step(n)
    assert same(srv.manager.get("default").sim.log, twin.log)  # chunking changes no number


def test_a_later_control_request_ends_a_step_request_early(live_server: Callable[..., LiveServer]) -> None:
    srv = live_server()
    n = 1_000_000
    with httpx.Client(base_url=srv.http, timeout=100) as http:
        answer: dict[str, Any] = {}

        def step() -> None:
            answer["r"] = http.post("/api/sessions/default/control", json={"action": "step", "steps": n})

        worker = threading.Thread(target=step)
        worker.start()
        session = srv.manager.get("default")
        assert wait_for(lambda: session.sim.k > 10_000, timeout=60)
        httpx.post(f"{srv.http}/api/sessions/default/control", json={"action": "pause"}, timeout=60)
        worker.join(timeout=60)
    assert not worker.is_alive()
    k = answer["r"].json()["step"]
    assert 10_000 <= k < n  # ended at a chunk after the pause, not after its million steps


@pytest.mark.timeout(180)
def test_the_loop_keeps_time_during_eight_parallel_exports(live_server: Callable[..., LiveServer]) -> None:
    srv = live_server(default_autostart=True, max_jobs=8)  # each export takes a job slot: all 8 admitted
    n = 30_000  # rows: long enough to see the stream during the work (bench loop: 10^6)
    with httpx.Client(base_url=srv.http, timeout=150) as http:
        http.post("/api/sessions", json={"id": "big"}).raise_for_status()
        http.post("/api/sessions/big/control", json={"action": "step", "steps": n}).raise_for_status()
        cookie = "; ".join(f"{k}={v}" for k, v in http.cookies.items())  # the private session's browser
        watch = StreamWatch(f"{srv.ws}/api/sessions/default/stream")
        try:
            assert wait_for(lambda: len(watch.arrivals) > 10, timeout=30)
            t0 = time.monotonic()
            # the 8 downloads run in another process, so that they do not take this one's GIL
            # from the stream watcher (its arrival times would then measure the test itself)
            out = subprocess.run(
                [sys.executable, "-c", EIGHT_EXPORTS, f"{srv.http}/api/sessions/big/export.csv", cookie],
                capture_output=True,
                text=True,
                timeout=150,
                check=True,
            )
            t1 = time.monotonic()
            assert wait_for(lambda: any(t > t1 for t in watch.arrivals), timeout=30)
        finally:
            watch.close()
    twin = headless()
    twin.step(n)
    expected = hashlib.sha256("".join(iter_csv(twin.log)).encode()).hexdigest()
    assert out.stdout.split() == [expected] * 8  # every export complete and exact
    watch.assert_streamed_during(t0, t1, "8 parallel exports")


@pytest.mark.timeout(120)
def test_a_compare_beyond_the_cap_gets_429_with_retry_after_and_a_second_of_a_session_409(
    live_server: Callable[..., LiveServer],
) -> None:
    srv = live_server(max_jobs=2, job_workers=2)
    jobs = srv.app.state.jobs
    slow: dict[str, Any] = {
        "session": "default",
        "controllers": ["astw", "stw", "smc", "rise", "lqr", "none"],
        "duration": 120.0,
    }
    answers: list[httpx.Response] = []

    def run(body: dict[str, Any]) -> None:
        answers.append(httpx.post(f"{srv.http}/api/compare", json=body, timeout=100))

    first = threading.Thread(target=run, args=(slow,))
    first.start()
    assert wait_for(lambda: len(jobs.active()) == 1, timeout=10)
    again = httpx.post(f"{srv.http}/api/compare", json={**slow, "duration": 1.0}, timeout=30)
    assert again.status_code == 409 and "already has a compare" in again.json()["detail"]
    other = {"preset": "sim-s1-case1", "controllers": [*slow["controllers"]], "duration": 120.0}
    second = threading.Thread(target=run, args=(other,))
    second.start()
    assert wait_for(lambda: len(jobs.active()) == 2, timeout=10)
    refused = httpx.post(f"{srv.http}/api/compare", json={**other, "duration": 1.0}, timeout=30)
    assert refused.status_code == 429
    assert int(refused.headers["Retry-After"]) >= 1
    assert "retry" in refused.json()["detail"]
    first.join()
    second.join()
    assert [a.status_code for a in answers] == [200, 200]
    assert jobs.active() == []
    ok = httpx.post(f"{srv.http}/api/compare", json={**other, "duration": 1.0}, timeout=60)
    assert ok.status_code == 200  # slots are given back


@pytest.mark.timeout(120)
def test_the_tuner_and_compares_share_the_cap(make_client: Callable[..., Any]) -> None:
    client = make_client(max_jobs=1)
    r = client.post("/api/sessions/default/tune", json={"budget": "quick"})
    assert r.status_code == 202, r.text
    busy = client.post("/api/compare", json={"preset": "sim-s1-case1", "controllers": ["smc"], "duration": 1.0})
    assert busy.status_code == 429 and int(busy.headers["Retry-After"]) >= 1
    assert wait_for(lambda: client.get("/api/sessions/default/tune").json()["state"] != "running", timeout=100)
    ok = client.post("/api/compare", json={"preset": "sim-s1-case1", "controllers": ["smc"], "duration": 1.0})
    assert ok.status_code == 200  # the tuner gave its slot back when it ended


@pytest.mark.timeout(180)
def test_the_loop_keeps_time_while_ten_clients_fetch_history(live_server: Callable[..., LiveServer]) -> None:
    srv = live_server(default_autostart=True)
    n = 30_000  # rows: long enough to see the stream during the work (bench loop: 10^6)
    with httpx.Client(base_url=srv.http, timeout=150) as http:
        http.post("/api/sessions", json={"id": "past"}).raise_for_status()
        http.post("/api/sessions/past/control", json={"action": "step", "steps": n}).raise_for_status()
        cookie = "; ".join(f"{k}={v}" for k, v in http.cookies.items())
        watch = StreamWatch(f"{srv.ws}/api/sessions/default/stream")
        try:
            assert wait_for(lambda: len(watch.arrivals) > 10, timeout=30)
            t0 = time.monotonic()
            out = subprocess.run(  # another process: its clients must not take this one's GIL
                [sys.executable, "-c", TEN_HISTORIES, f"{srv.ws}/api/sessions/past/stream?history=1", cookie, str(n)],
                capture_output=True,
                text=True,
                timeout=150,
                check=True,
            )
            t1 = time.monotonic()
            assert wait_for(lambda: any(t > t1 for t in watch.arrivals), timeout=30)
        finally:
            watch.close()
    assert out.stdout.split() == [str(n)] * 10  # every client got every past row (some after a 429)
    watch.assert_streamed_during(t0, t1, "10 clients fetching history")


TEN_HISTORIES = """
import json, sys, threading, time
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect
url, cookie, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
got = [0] * 10
def read(i):
    while True:  # a heavy history beyond the job cap: 429, then again after its Retry-After (docs/api.md)
        try:
            ws = connect(url, max_size=None, compression=None, additional_headers={"cookie": cookie})
            break
        except InvalidStatus as busy:
            assert busy.response.status_code == 429, busy.response.status_code
            time.sleep(float(busy.response.headers["Retry-After"]))
    with ws:
        while got[i] < n:
            msg = json.loads(ws.recv(timeout=60))
            got[i] += len(msg.get("rows", []))
threads = [threading.Thread(target=read, args=(i,)) for i in range(10)]
for t in threads: t.start()
for t in threads: t.join()
print(" ".join(map(str, got)))
"""
