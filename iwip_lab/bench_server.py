"""``iwip-lab bench --server``: the lab server under load, measured from outside.

Starts ``iwip-lab serve`` on 127.0.0.1 in a subprocess, runs the ``default`` session at the
set speed, measures the server's CPU for a few seconds with no client (the baseline), then
connects ``clients`` WebSocket clients that read every frame (plus ``stalled`` clients that
never read) for ``duration`` seconds, and prints:

- real-time factor: simulated seconds per wall second, from the sim time in the batches
  against the clients' receive times (target: within 1 % of the set speed), and the
  server's own figure;
- pacing lag p50/p99: how far the simulation trails the wall clock after each loop tick,
  as the server reports it in every batch (target p99 < 20 ms); and the loop's wake-up
  jitter and the batch inter-arrival time seen by a client;
- samples lost by the fast clients: rows never received, whether reported as ``missed`` or
  seen as a gap in ``first_step`` (target 0);
- server CPU per client: (server CPU with clients - baseline) / clients, in % of one core,
  at the stream rate (target <= 1 % at 30 Hz); and the total.

CPU is read from ``/proc/<pid>/stat`` (Linux). Takes about ``duration`` + 10 s.
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import statistics
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass, field
from typing import Any

from websockets.asyncio.client import connect

SESSION = "default"


@dataclass
class ClientLog:
    """What one fast client saw."""

    arrivals: list[float] = field(default_factory=list)  # wall s
    sim_t: list[float] = field(default_factory=list)  # status t, s
    lags: list[float] = field(default_factory=list)  # status lag, s
    jitters: list[float] = field(default_factory=list)  # status jitter, s
    rtfs: list[float] = field(default_factory=list)
    first_step: int | None = None
    next_step: int | None = None
    gaps: int = 0
    missed: int = 0
    rows: int = 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` (all its threads), s."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks


def _request(base: str, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(base + path, data=data, method=method, headers={"content-type": "application/json"})
    with urllib.request.urlopen(req, timeout=10) as resp:
        return json.loads(resp.read() or b"null")


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    i = min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))
    return ordered[i]


async def _fast_client(url: str, log: ClientLog, stop: asyncio.Event) -> None:
    async with connect(url, compression=None, max_size=None, ping_interval=None) as ws:
        while not stop.is_set():
            try:
                text = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            now = time.monotonic()
            msg = json.loads(text)
            if msg["type"] == "hello":
                log.next_step = msg["first_step"]
                log.first_step = msg["first_step"]
                continue
            if msg["type"] != "batch":
                continue
            if log.next_step is not None and msg["first_step"] != log.next_step:
                log.gaps += abs(msg["first_step"] - log.next_step)
            log.next_step = msg["first_step"] + len(msg["rows"])
            log.rows += len(msg["rows"])
            log.missed = msg["missed"]
            status = msg["status"]
            log.arrivals.append(now)
            log.sim_t.append(status["t"])
            log.lags.append(status["lag"])
            log.jitters.append(status["jitter"])
            log.rtfs.append(status["rtf"])


async def _stalled_client(port: int, path: str, stop: asyncio.Event) -> None:
    """Handshake, then never read (a tiny receive buffer makes back-pressure reach the server)."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    sock.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    await stop.wait()
    sock.close()


async def _measure(
    port: int, pid: int, clients: int, stalled: int, duration: float
) -> tuple[list[ClientLog], float, float]:
    url = f"ws://127.0.0.1:{port}/api/sessions/{SESSION}/stream"
    stop = asyncio.Event()
    logs = [ClientLog() for _ in range(clients)]
    tasks = [asyncio.create_task(_fast_client(url, log, stop)) for log in logs]
    tasks += [
        asyncio.create_task(_stalled_client(port, f"/api/sessions/{SESSION}/stream", stop)) for _ in range(stalled)
    ]
    await asyncio.sleep(2.0)  # all connected, queues of stalled clients full
    for log in logs:  # measure from here
        log.arrivals.clear()
        log.sim_t.clear()
        log.lags.clear()
        log.jitters.clear()
        log.rtfs.clear()
    cpu0, wall0 = _cpu_seconds(pid), time.monotonic()
    await asyncio.sleep(duration)
    cpu1, wall1 = _cpu_seconds(pid), time.monotonic()
    stop.set()
    await asyncio.gather(*tasks)
    return logs, (cpu1 - cpu0) / (wall1 - wall0), wall1 - wall0


def run(
    duration: float = 60.0, clients: int = 20, speed: float = 1.0, stalled: int = 1, baseline: float = 5.0
) -> dict[str, Any]:
    """Run the benchmark; returns its figures (see the module docstring)."""
    port = _free_port()
    env = {**os.environ, "IWIP_DEFAULT_AUTOSTART": "false"}
    env.pop("IWIP_TOKEN", None)
    cmd = [sys.executable, "-m", "iwip_lab.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                _request(base, "GET", "/api/health")
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(
                        f"the server did not start: {proc.stderr.read().decode() if proc.stderr else ''}"
                    ) from None
                time.sleep(0.2)
        _request(base, "POST", f"/api/sessions/{SESSION}/control", {"action": "reset"})
        _request(base, "POST", f"/api/sessions/{SESSION}/control", {"action": "start", "speed": speed})
        time.sleep(1.0)
        c0, w0 = _cpu_seconds(proc.pid), time.monotonic()
        time.sleep(baseline)
        idle_cpu = (_cpu_seconds(proc.pid) - c0) / (time.monotonic() - w0)
        logs, cpu, wall = asyncio.run(_measure(port, proc.pid, clients, stalled, duration))
        info = _request(base, "GET", f"/api/sessions/{SESSION}")
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
    rtf_clients = [
        (log.sim_t[-1] - log.sim_t[0]) / (log.arrivals[-1] - log.arrivals[0]) for log in logs if len(log.arrivals) > 1
    ]
    ref = logs[0]
    intervals = [b - a for a, b in zip(ref.arrivals, ref.arrivals[1:], strict=False)]
    lost = sum(log.missed + log.gaps for log in logs)
    return {
        "speed": speed,
        "clients": clients,
        "stalled": stalled,
        "duration": wall,
        "rtf_clients_median": statistics.median(rtf_clients),
        "rtf_clients_min": min(rtf_clients),
        "rtf_clients_max": max(rtf_clients),
        "rtf_server_median": statistics.median(ref.rtfs),
        "lag_p50": _percentile(ref.lags, 50),
        "lag_p99": _percentile(ref.lags, 99),
        "lag_max": max(ref.lags),
        "jitter_p50": _percentile(ref.jitters, 50),
        "jitter_p99": _percentile(ref.jitters, 99),
        "interarrival_p50": _percentile(intervals, 50),
        "interarrival_p99": _percentile(intervals, 99),
        "batch_rate": len(ref.arrivals) / wall,
        "rows_per_client": statistics.median(log.rows for log in logs),
        "lost": lost,
        "resyncs": info["resyncs"],
        "cpu_idle": idle_cpu,
        "cpu_total": cpu,
        "cpu_per_client": (cpu - idle_cpu) / clients,
    }


def main(duration: float = 60.0, clients: int = 20, speed: float = 1.0, stalled: int = 1) -> int:
    """Run and print the benchmark; exit status 0."""
    print(
        f"iwip-lab bench --server: {clients} WebSocket clients (+{stalled} stalled) for {duration:g} s at {speed:g}x ...",
        flush=True,
    )
    r = run(duration=duration, clients=clients, speed=speed, stalled=stalled)
    ms = 1e3
    print(
        f"  real-time factor        {r['rtf_clients_median']:.4f} (clients, median; min {r['rtf_clients_min']:.4f}, max {r['rtf_clients_max']:.4f}); server {r['rtf_server_median']:.4f}; target {speed:g} +- 1 %"
    )
    print(
        f"  pacing lag              p50 {r['lag_p50'] * ms:.2f} ms, p99 {r['lag_p99'] * ms:.2f} ms, max {r['lag_max'] * ms:.2f} ms (target p99 < 20 ms); re-syncs {r['resyncs']}"
    )
    print(f"  loop wake-up jitter     p50 {r['jitter_p50'] * ms:.2f} ms, p99 {r['jitter_p99'] * ms:.2f} ms")
    print(
        f"  batches at a client     {r['batch_rate']:.1f} Hz, inter-arrival p50 {r['interarrival_p50'] * ms:.1f} ms, p99 {r['interarrival_p99'] * ms:.1f} ms; {r['rows_per_client']:.0f} rows each"
    )
    print(f"  samples lost by fast clients  {r['lost']} (target 0)")
    print(
        f"  server CPU              {r['cpu_total'] * 100:.1f} % of a core with clients, {r['cpu_idle'] * 100:.1f} % without"
    )
    print(
        f"  server CPU per client   {r['cpu_per_client'] * 100:.2f} % of a core at {r['batch_rate']:.0f} Hz (target <= 1 %)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
