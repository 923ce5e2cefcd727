"""``iwip-lab bench --server``: the lab server under load, measured from outside.

Starts ``iwip-lab serve`` on 127.0.0.1 in a subprocess, runs the ``default`` session at the
set speed, measures the server's CPU for a few seconds with no client (the baseline), then
connects ``clients`` WebSocket clients that read every frame, spread over ``procs`` client
processes (so that the clients are not the bottleneck), plus ``stalled`` clients that never
read, for ``duration`` seconds, and prints:

- real-time factor: simulated seconds per wall second, from the sim time in the batches
  against the clients' receive times, and the server's own figure;
- pacing lag p50/p99: how far the simulation trails the wall clock after each loop tick,
  as the server reports it in every batch (target p99 < 20 ms); and the loop's wake-up
  jitter and the batch inter-arrival time seen by a client;
- control steps lost by the fast clients: reported as ``missed`` or seen as a gap between
  ``first_step + steps`` of one batch and ``first_step`` of the next (target 0);
- when the stalled clients were dropped (``IWIP_STALLED_CLIENT_TIMEOUT`` after their queue
  filled);
- server CPU per client: (server CPU with clients - baseline) / clients, in % of one core;
- the goals of issue 12 for the run's speed: at 10x, RTF >= 9.9 and 0 rows lost; at 1x,
  RTF error < 0.5 % and 0 rows lost; and the load average (the machine may be shared).

The stream view is chosen as in the lab: ``fmt`` json or binary, ``dtype``, ``columns``,
``max_rate`` (``docs/api.md``). CPU is read from ``/proc/<pid>/stat`` (Linux); clock times
are ``time.monotonic`` (one clock for every process on Linux). Takes about ``duration`` + 15 s.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import os
import socket
import statistics
import sys
import time
import urllib.parse
import urllib.request
from dataclasses import dataclass, field
from typing import Any

from bench.served import served_lab

SESSION = "default"
GOALS = {10.0: ("RTF >= 9.9 and 0 rows lost", 0.01), 1.0: ("RTF error < 0.5 % and 0 rows lost", 0.005)}
"""Issue 12's goals by speed: (text, largest relative RTF error allowed)."""


@dataclass
class ClientLog:
    """What one fast client saw (the series only for the reference client)."""

    series: bool = False
    arrivals: list[float] = field(default_factory=list)  # wall s
    sim_t: list[float] = field(default_factory=list)  # status t, s
    lags: list[float] = field(default_factory=list)  # status lag, s
    jitters: list[float] = field(default_factory=list)  # status jitter, s
    rtfs: list[float] = field(default_factory=list)
    first: tuple[float, float] | None = None  # (arrival, sim t) of the first measured batch
    last: tuple[float, float] | None = None
    next_step: int | None = None
    gaps: int = 0
    missed: int = 0
    missed_at_start: int = 0
    rows: int = 0
    steps: int = 0
    batches: int = 0
    bytes: int = 0
    error: str | None = None

    def reset(self) -> None:
        """Start measuring now: forget what came before (but keep following the steps)."""
        self.arrivals.clear()
        self.sim_t.clear()
        self.lags.clear()
        self.jitters.clear()
        self.rtfs.clear()
        self.first = self.last = None
        self.gaps = self.rows = self.steps = self.batches = self.bytes = 0
        self.missed_at_start = self.missed

    def batch(self, now: float, first_step: int, steps: int, n_rows: int, missed: int, status: dict[str, Any]) -> None:
        """Record one batch."""
        if self.next_step is not None and first_step != self.next_step:
            self.gaps += abs(first_step - self.next_step)
        self.next_step = first_step + steps
        self.rows += n_rows
        self.steps += steps
        self.batches += 1
        self.missed = missed
        point = (now, float(status["t"]))
        if self.first is None:
            self.first = point
        self.last = point
        if self.series:
            self.arrivals.append(now)
            self.sim_t.append(point[1])
            self.lags.append(status["lag"])
            self.jitters.append(status["jitter"])
            self.rtfs.append(status["rtf"])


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


def _read_binary(frame: bytes) -> tuple[int, int, int, int, dict[str, Any]]:
    """(first_step, steps, n_rows, missed, status) of a binary batch frame (docs/api.md)."""
    from server.streaming.view import decode_frame

    got = decode_frame(frame)
    if got["status"] is None:
        raise ValueError("a stream batch frame without its status block")
    return got["first_step"], got["steps"], got["n"], got["missed"], got["status"]


async def _fast_client(url: str, log: ClientLog, measure_at: float, stop_at: float) -> None:
    from websockets.asyncio.client import connect

    measuring = False
    async with connect(url, compression=None, max_size=None, ping_interval=None) as ws:
        while True:
            now = time.monotonic()
            if now >= stop_at:
                return
            if not measuring and now >= measure_at:
                log.reset()
                measuring = True
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=min(0.5, max(0.01, stop_at - now)))
            except TimeoutError:
                continue
            now = time.monotonic()
            log.bytes += len(frame)
            if isinstance(frame, bytes):
                first_step, steps, n_rows, missed, status = _read_binary(frame)
                log.batch(now, first_step, steps, n_rows, missed, status)
                continue
            msg = json.loads(frame)
            if msg["type"] == "hello":
                log.next_step = msg["first_step"]
            elif msg["type"] == "batch":
                steps = msg.get("steps", len(msg["rows"]))
                log.batch(now, msg["first_step"], steps, len(msg["rows"]), msg["missed"], msg["status"])


async def _clients(url: str, logs: list[ClientLog], measure_at: float, stop_at: float) -> None:
    async def one(log: ClientLog) -> None:
        try:
            await _fast_client(url, log, measure_at, stop_at)
        except Exception as exc:  # reported with the figures: a client that failed is a finding
            log.error = repr(exc)

    await asyncio.gather(*(one(log) for log in logs))


def _client_process(url: str, n: int, series: bool, measure_at: float, stop_at: float, out: Any) -> None:
    """A client process: ``n`` fast clients; sends their logs back on ``out``."""
    logs = [ClientLog(series=series and i == 0) for i in range(n)]
    asyncio.run(_clients(url, logs, measure_at, stop_at))
    out.send(logs)
    out.close()


def _stalled_socket(port: int, path: str) -> socket.socket:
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
    return sock


def stream_query(fmt: str, dtype: str | None, columns: list[str] | None, max_rate: float | None) -> str:
    """The stream URL's query for a view (empty for the full-rate JSON)."""
    q: dict[str, str] = {}
    if fmt != "json":
        q["format"] = fmt
    if dtype:
        q["dtype"] = dtype
    if columns:
        q["columns"] = ",".join(columns)
    if max_rate is not None:
        q["max_rate"] = repr(max_rate)
    return ("?" + urllib.parse.urlencode(q, safe=",")) if q else ""


def _wait_clients(base: str, n: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while _request(base, "GET", f"/api/sessions/{SESSION}")["clients"] < n:
        if time.monotonic() > deadline:
            raise RuntimeError(f"fewer than {n} clients connected within {timeout:g} s")
        time.sleep(0.2)


def _measure(
    base: str, port: int, pid: int, clients: int, stalled: int, duration: float, procs: int, query: str
) -> dict[str, Any]:
    path = f"/api/sessions/{SESSION}/stream{query}"
    url = f"ws://127.0.0.1:{port}{path}"
    procs = max(1, min(procs, clients))
    shares = [clients // procs + (1 if i < clients % procs else 0) for i in range(procs)]
    ctx = multiprocessing.get_context("spawn")
    warmup = 3.0 + 0.05 * clients
    measure_at = time.monotonic() + warmup + 2.0  # spawned interpreters import first
    stop_at = measure_at + duration
    pipes, workers = [], []
    for i, n in enumerate(shares):
        recv_end, send_end = ctx.Pipe(duplex=False)
        w = ctx.Process(target=_client_process, args=(url, n, i == 0, measure_at, stop_at, send_end), daemon=True)
        w.start()
        pipes.append(recv_end)
        workers.append(w)
    _wait_clients(base, clients, timeout=warmup + 30)
    socks = [_stalled_socket(port, path) for _ in range(stalled)]
    stalled_at = time.monotonic()
    dropped_at: float | None = None
    while time.monotonic() < measure_at:
        time.sleep(0.05)
    cpu0, wall0 = _cpu_seconds(pid), time.monotonic()
    while time.monotonic() < stop_at:  # watch for the stalled clients being dropped
        time.sleep(1.0)
        if stalled and dropped_at is None and _request(base, "GET", f"/api/sessions/{SESSION}")["clients"] <= clients:
            dropped_at = time.monotonic()
    cpu1, wall1 = _cpu_seconds(pid), time.monotonic()
    logs: list[ClientLog] = []
    for recv_end in pipes:
        logs += recv_end.recv()
    for w in workers:
        w.join(timeout=10)
    for sock in socks:
        sock.close()
    return {
        "logs": logs,
        "cpu": (cpu1 - cpu0) / (wall1 - wall0),
        "wall": wall1 - wall0,
        "stalled_dropped_after": None if dropped_at is None else dropped_at - stalled_at,
    }


def run(
    duration: float = 60.0,
    clients: int = 20,
    speed: float = 1.0,
    stalled: int = 1,
    baseline: float = 5.0,
    procs: int = 2,
    fmt: str = "json",
    dtype: str | None = None,
    columns: list[str] | None = None,
    max_rate: float | None = None,
) -> dict[str, Any]:
    """Run the benchmark; returns its figures (see the module docstring)."""
    load0 = os.getloadavg()
    with served_lab({"IWIP_DEFAULT_AUTOSTART": "false"}) as (proc, port):
        base = f"http://127.0.0.1:{port}"
        _request(base, "POST", f"/api/sessions/{SESSION}/control", {"action": "reset"})
        _request(base, "POST", f"/api/sessions/{SESSION}/control", {"action": "start", "speed": speed})
        time.sleep(1.0)
        c0, w0 = _cpu_seconds(proc.pid), time.monotonic()
        time.sleep(baseline)
        idle_cpu = (_cpu_seconds(proc.pid) - c0) / (time.monotonic() - w0)
        query = stream_query(fmt, dtype, columns, max_rate)
        m = _measure(base, port, proc.pid, clients, stalled, duration, procs, query)
        info = _request(base, "GET", f"/api/sessions/{SESSION}")
    logs: list[ClientLog] = m["logs"]
    errors = [log.error for log in logs if log.error]
    ok = [log for log in logs if log.first and log.last and log.last[0] > log.first[0]]
    if not ok:
        raise RuntimeError(f"no client measured anything: {errors[:3]}")
    rtf_clients = [(log.last[1] - log.first[1]) / (log.last[0] - log.first[0]) for log in ok]  # type: ignore[index]
    ref = next(log for log in logs if log.series)
    intervals = [b - a for a, b in zip(ref.arrivals, ref.arrivals[1:], strict=False)]
    lost = sum(log.missed - log.missed_at_start + log.gaps for log in logs)
    wall = m["wall"]
    return {
        "speed": speed,
        "clients": clients,
        "stalled": stalled,
        "procs": procs,
        "view": query or "(full-rate JSON)",
        "duration": wall,
        "rtf_clients_median": statistics.median(rtf_clients),
        "rtf_clients_min": min(rtf_clients),
        "rtf_clients_max": max(rtf_clients),
        "rtf_server_median": statistics.median(ref.rtfs) if ref.rtfs else float("nan"),
        "lag_p50": _percentile(ref.lags, 50),
        "lag_p99": _percentile(ref.lags, 99),
        "lag_max": max(ref.lags, default=float("nan")),
        "jitter_p50": _percentile(ref.jitters, 50),
        "jitter_p99": _percentile(ref.jitters, 99),
        "interarrival_p50": _percentile(intervals, 50),
        "interarrival_p99": _percentile(intervals, 99),
        "batch_rate": ref.batches / wall,
        "rows_per_client": statistics.median(log.rows for log in logs),
        "steps_per_client": statistics.median(log.steps for log in logs),
        "mb_per_s_per_client": statistics.median(log.bytes for log in logs) / wall / 1e6,
        "lost": lost,
        "client_errors": errors,
        "resyncs": info["resyncs"],
        "stalled_dropped_after": m["stalled_dropped_after"],
        "cpu_idle": idle_cpu,
        "cpu_total": m["cpu"],
        "cpu_per_client": (m["cpu"] - idle_cpu) / clients,
        "loadavg_before": load0[0],
        "loadavg_after": os.getloadavg()[0],
    }


def goal(r: dict[str, Any]) -> tuple[str, bool] | None:
    """Issue 12's goal for this run's speed (with >= 20 clients) and whether it is met."""
    if r["speed"] not in GOALS or r["clients"] < 20:
        return None
    text, tolerance = GOALS[r["speed"]]
    error = abs(r["rtf_clients_median"] / r["speed"] - 1.0)
    met = r["lost"] == 0 and (r["rtf_clients_min"] >= 9.9 if r["speed"] == 10.0 else error < tolerance)
    return text, met


def main(
    duration: float = 60.0,
    clients: int = 20,
    speed: float = 1.0,
    stalled: int = 1,
    procs: int = 2,
    fmt: str = "json",
    dtype: str | None = None,
    columns: list[str] | None = None,
    max_rate: float | None = None,
) -> int:
    """Run and print the benchmark; exit status 0 (1 if a client failed)."""
    query = stream_query(fmt, dtype, columns, max_rate)
    print(
        f"iwip-lab bench --server: {clients} WebSocket clients in {procs} processes (+{stalled} stalled) for {duration:g} s at {speed:g}x, stream {query or '(full-rate JSON)'} ...",
        flush=True,
    )
    r = run(
        duration=duration,
        clients=clients,
        speed=speed,
        stalled=stalled,
        procs=procs,
        fmt=fmt,
        dtype=dtype,
        columns=columns,
        max_rate=max_rate,
    )
    ms = 1e3
    print(
        f"  real-time factor        {r['rtf_clients_median']:.4f} (clients, median; min {r['rtf_clients_min']:.4f}, max {r['rtf_clients_max']:.4f}); server {r['rtf_server_median']:.4f}; error {abs(r['rtf_clients_median'] / speed - 1) * 100:.3f} %"
    )
    print(
        f"  pacing lag              p50 {r['lag_p50'] * ms:.2f} ms, p99 {r['lag_p99'] * ms:.2f} ms, max {r['lag_max'] * ms:.2f} ms (target p99 < 20 ms); re-syncs {r['resyncs']}"
    )
    print(f"  loop wake-up jitter     p50 {r['jitter_p50'] * ms:.2f} ms, p99 {r['jitter_p99'] * ms:.2f} ms")
    print(
        f"  batches at a client     {r['batch_rate']:.1f} Hz, inter-arrival p50 {r['interarrival_p50'] * ms:.1f} ms, p99 {r['interarrival_p99'] * ms:.1f} ms; {r['rows_per_client']:.0f} rows of {r['steps_per_client']:.0f} steps each, {r['mb_per_s_per_client']:.3f} MB/s"
    )
    print(f"  steps lost by fast clients  {r['lost']} (target 0)")
    if stalled:
        after = r["stalled_dropped_after"]
        print(
            "  stalled clients         "
            + (f"dropped {after:.1f} s after connecting" if after is not None else "NOT dropped during the run")
        )
    print(
        f"  server CPU              {r['cpu_total'] * 100:.1f} % of a core with clients, {r['cpu_idle'] * 100:.1f} % without; {r['cpu_per_client'] * 100:.2f} % per client"
    )
    print(f"  load average (1 min)    {r['loadavg_before']:.2f} before, {r['loadavg_after']:.2f} after (2 cores)")
    if r["client_errors"]:
        print(f"  client errors           {len(r['client_errors'])}: {r['client_errors'][0]}")
    g = goal(r)
    if g is not None:
        print(f"  goal (issue 12)         {g[0]}: {'met' if g[1] else 'NOT met'}")
    return 1 if r["client_errors"] else 0


def cli_main(args: argparse.Namespace) -> int:
    """``iwip-lab bench --server`` from parsed arguments; bad values exit 2 with a one-line message."""
    from server.streaming.view import StreamQueryError, parse_view

    query = {"format": [args.format]}
    for name, value in (("dtype", args.dtype), ("columns", args.columns), ("max_rate", args.max_rate)):
        if value is not None:
            query[name] = [str(value)]
    try:
        parse_view(query)
    except StreamQueryError as exc:
        print(f"iwip-lab bench: --{exc.field.replace('_', '-')}: {exc.message}", file=sys.stderr)
        return 2
    if args.speed < 0.1:  # the lab's range is 0.1-10; the upper bound and the counts are checked by the CLI
        print(f"iwip-lab bench: --speed must be within 0.1-10, not {args.speed}", file=sys.stderr)
        return 2
    if args.procs < 1:
        print(f"iwip-lab bench: --procs must be >= 1, not {args.procs}", file=sys.stderr)
        return 2
    return main(
        duration=args.duration,
        clients=args.clients,
        speed=args.speed,
        stalled=args.stalled,
        procs=args.procs,
        fmt=args.format,
        dtype=args.dtype,
        columns=args.columns.split(",") if args.columns else None,
        max_rate=args.max_rate,
    )


if __name__ == "__main__":
    sys.exit(main())
