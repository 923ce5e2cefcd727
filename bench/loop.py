"""``iwip-lab bench --loop``: does the served lab's loop keep time while requests do long work?

Starts ``iwip-lab serve`` on 127.0.0.1 in a subprocess, runs the ``default`` session at 1x
with one WebSocket client reading its stream, and, one after the other:

- **step**: a second session gets one ``control`` request of ``steps`` control steps
  (10^6 by default) while a client streams it too;
- **exports**: that session's log (``steps`` rows) is exported as CSV by 8 parallel clients;
- **compare**: 3 ``POST /api/compare`` requests at once (beyond the server's cap: 429);
- **history**: 10 clients join a third session's stream with its history (``HISTORY_ROWS``
  past rows each).

The requests come from another process, so that their clients do not take the watchers'
GIL. For each phase it prints the wall time of the work, the largest gap between two
batches of the ``default`` stream during it (30 Hz: 33 ms when nothing stalls), the
``default`` session's re-syncs during it, the gap on the busy session's own stream, the
requests refused (409/429) and those answered whole (history: the clients that got every
row; a reader too slow is dropped). Takes a few minutes (the exports are 8 x 10^6 rows). Figures
are single runs on a shared machine: read them as orders of magnitude.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from websockets.asyncio.client import connect

from bench.served import served_lab


def _request(base: str, method: str, path: str, body: dict[str, Any] | None = None, cookie: str = "") -> str:
    """Make one request; returns the browser identity cookie the server set ("" if none)."""
    data = None if body is None else json.dumps(body).encode()
    headers = {"content-type": "application/json", **({"cookie": cookie} if cookie else {})}
    req = urllib.request.Request(base + path, data=data, method=method, headers=headers)
    with urllib.request.urlopen(req, timeout=10) as resp:
        resp.read()
        set_cookie = resp.headers.get("set-cookie", "")
    return set_cookie.split(";", 1)[0]


@dataclass
class Watch:
    """Arrival times of one client's batches (wall s) and the session's re-sync count."""

    arrivals: list[float] = field(default_factory=list)
    resyncs: list[tuple[float, int]] = field(default_factory=list)

    def max_gap(self, t0: float, t1: float) -> float:
        """Largest interval between batches that touches [t0, t1], s."""
        times = [t for t in self.arrivals if t0 <= t <= t1]
        before = [t for t in self.arrivals if t < t0]
        after = [t for t in self.arrivals if t > t1]
        seq = ([before[-1]] if before else []) + times + ([after[0]] if after else [])
        if len(seq) < 2:
            return t1 - t0
        return max(b - a for a, b in itertools.pairwise(seq))

    def resyncs_during(self, t0: float, t1: float) -> int:
        """Re-syncs reported between t0 and t1 (from the batches' status)."""
        inside = [r for t, r in self.resyncs if t0 <= t <= t1 + 0.5]
        earlier = [r for t, r in self.resyncs if t < t0]
        if not inside:
            return 0
        return inside[-1] - (earlier[-1] if earlier else inside[0])


LOAD = """
import json, sys, threading, urllib.error, urllib.request
base, calls, cookie = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3]
out = [None] * len(calls)
def call(i, method, path, body):
    data = None if body is None else json.dumps(body).encode()
    headers = {"content-type": "application/json", "cookie": cookie}
    req = urllib.request.Request(base + path, data=data, method=method, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=600) as resp:
            out[i] = resp.status
            while resp.read(1 << 20):
                pass
    except urllib.error.HTTPError as exc:
        out[i] = exc.code
threads = [threading.Thread(target=call, args=(i, *c)) for i, c in enumerate(calls)]
for t in threads: t.start()
for t in threads: t.join()
print(json.dumps(out))
"""


HISTORIES = """
import json, sys, threading
from websockets.sync.client import connect
url, cookie, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
got = [0] * 10
def read(i):
    with connect(url, max_size=None, compression=None, additional_headers={"cookie": cookie}) as ws:
        while got[i] < n:
            msg = json.loads(ws.recv(timeout=120))
            got[i] += len(msg.get("rows", []))
threads = [threading.Thread(target=read, args=(i,)) for i in range(10)]
for t in threads: t.start()
for t in threads: t.join()
print(json.dumps([200 if g >= n else 0 for g in got]))  # 0: dropped before it had every row
"""
HISTORY_ROWS = 60_000  # the past of the "past" session, sent to each of the 10 clients


def _histories(ws: str, cookie: str) -> list[int]:
    """10 clients read the ``past`` session's history from another process; 200 for each that got it all."""
    url = f"{ws}/api/sessions/past/stream?history=1"
    out = subprocess.run(
        [sys.executable, "-c", HISTORIES, url, cookie, str(HISTORY_ROWS)], capture_output=True, text=True, check=True
    )
    statuses: list[int] = json.loads(out.stdout)
    return statuses


def _load(base: str, calls: list[tuple[str, str, dict[str, Any] | None]], cookie: str) -> list[int]:
    """Make ``calls`` at once from another process (its GIL, not the watchers'); their statuses."""
    out = subprocess.run(
        [sys.executable, "-c", LOAD, base, json.dumps(calls), cookie], capture_output=True, text=True, check=True
    )
    statuses: list[int] = json.loads(out.stdout)
    return statuses


async def _watch(url: str, watch: Watch, stop: asyncio.Event, parse: bool, cookie: str) -> None:
    headers = {"cookie": cookie} if cookie else None
    async with connect(url, compression=None, max_size=None, ping_interval=None, additional_headers=headers) as ws:
        while not stop.is_set():
            try:
                text = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            now = time.monotonic()
            if not parse:  # a busy session's frames are large: only their arrival counts
                if str(text).startswith('{"seq"'):
                    watch.arrivals.append(now)
                continue
            msg = json.loads(text)
            if msg.get("type") == "batch":
                watch.arrivals.append(now)
                watch.resyncs.append((now, int(msg["status"]["resyncs"])))


async def _phases(base: str, ws: str, steps: int, cookie: str) -> list[dict[str, Any]]:
    stop = asyncio.Event()
    live, busy = Watch(), Watch()
    tasks = [
        asyncio.create_task(_watch(f"{ws}/api/sessions/default/stream", live, stop, True, cookie)),
        asyncio.create_task(_watch(f"{ws}/api/sessions/busy/stream", busy, stop, False, cookie)),
    ]
    await asyncio.sleep(2.0)
    out: list[dict[str, Any]] = []

    async def settle(limit: float = 120.0) -> None:
        """Wait until both streams flow again (the previous phase's rows all sent)."""
        end = time.monotonic() + limit
        while time.monotonic() < end:
            now = time.monotonic()
            if all(w.arrivals and now - w.arrivals[-1] < 0.1 for w in (live, busy)):
                return
            await asyncio.sleep(0.05)

    async def phase(name: str, *calls: tuple[str, str, dict[str, Any] | None]) -> None:
        await timed(name, lambda: _load(base, list(calls), cookie))

    async def timed(name: str, work: Callable[[], list[int]]) -> None:
        await settle()
        await asyncio.sleep(1.0)
        t0 = time.monotonic()
        statuses = await asyncio.to_thread(work)
        t1 = time.monotonic()
        await asyncio.sleep(0.6)
        refused = sum(1 for code in statuses if code in (409, 429))
        complete = sum(1 for code in statuses if code == 200)
        out.append(
            {
                "phase": name,
                "wall": t1 - t0,
                "gap_default": live.max_gap(t0, t1),
                "resyncs_default": live.resyncs_during(t0, t1),
                "gap_busy": busy.max_gap(t0, t1),
                "refused": refused,
                "complete": f"{complete}/{len(statuses)}",
            }
        )

    await phase("step", ("POST", "/api/sessions/busy/control", {"action": "step", "steps": steps}))
    export = ("GET", "/api/sessions/busy/export.csv", None)
    await phase("exports", *([export] * 8))
    body = {"preset": "sim-s1-case1", "controllers": ["astw", "stw", "smc", "rise", "lqr"], "duration": 60.0}
    await phase("compare", *([("POST", "/api/compare", body)] * 3))
    await timed("history", lambda: _histories(ws, cookie))
    stop.set()
    await asyncio.gather(*tasks)
    return out


def run(steps: int = 1_000_000) -> list[dict[str, Any]]:
    """Run the phases against a fresh server; one dict of figures per phase."""
    with served_lab({"IWIP_DEFAULT_AUTOSTART": "true"}) as (_, port):
        base, ws = f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}"
        cookie = _request(base, "POST", "/api/sessions", {"id": "busy"})  # private to this identity
        _request(base, "POST", "/api/sessions", {"id": "past"}, cookie)
        _request(base, "POST", "/api/sessions/past/control", {"action": "step", "steps": HISTORY_ROWS}, cookie)
        return asyncio.run(_phases(base, ws, steps, cookie))


def main(steps: int = 1_000_000) -> int:
    """Run and print the benchmark; exit status 0."""
    print(f"iwip-lab bench --loop: default session at 1x streamed while other requests work ({steps} steps) ...")
    for r in run(steps):
        print(
            f"  {r['phase']:8s} work {r['wall']:6.2f} s; default stream: max gap {r['gap_default'] * 1e3:7.0f} ms, "
            f"re-syncs {r['resyncs_default']}; busy session's stream: max gap {r['gap_busy'] * 1e3:7.0f} ms; "
            f"refused {r['refused']}, answered whole {r['complete']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000))
