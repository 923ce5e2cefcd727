"""``iwip-lab bench --classroom N``: a whole class, N private sessions at once, measured from outside.

Starts ``iwip-lab serve`` (one lab process) on 127.0.0.1, makes N private
sessions of ``--preset`` (each its own browser identity, as N students), connects one
client per session reading the page's stream (binary frames of the plotted columns, at most
1 kHz: ``web/js/main.js``) and decoding every frame into typed arrays, the clients spread
over ``--procs`` separate processes at ``nice`` 10 (so the figure is the server's, not the
clients'), starts every session, lets ``WARMUP`` s pass, then measures for ``--duration``:

- per-session real-time factor (simulated s per wall s, from the batches' status time
  against the clients' receive times): minimum, median, maximum;
- re-syncs (the server's count for each session; how many after the first ``EARLY`` s);
- rows lost: reported as ``missed`` or seen as a gap between consecutive batches;
- server CPU (the lab process and its children, % of one core) and memory (their RSS
  summed, MiB; the largest sum sampled), and the CPU by role in us per session and tick (the
  loop, the lab's named threads: ``bench/proc_cpu.py``);
- the load average before and after (the machine may be shared).

``--search`` then looks for the largest N that holds (every session RTF >= 0.99, no row
lost), on the same lab: N doubles from ``--classroom`` until it fails (or reaches
``--search-max``), then bisects, each trial ``--search-duration`` s long.

``--profile`` measures instead, in this process and without a server, what one loop tick
costs per session and where the time goes (``bench/tick.py``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench import proc_cpu
from bench.page import PAGE_QUERY
from bench.served import served_lab

WARMUP = 5.0  # s between starting the sessions and measuring
EARLY = 10.0  # s: re-syncs in the first seconds of the measurement are counted apart
RTF_GOAL = 0.99


@dataclass
class SessionLog:
    """What one client saw of its session during the measurement."""

    sid: str
    first: tuple[float, float] | None = None  # (arrival wall s, status t s)
    last: tuple[float, float] | None = None
    next_step: int | None = None
    gaps: int = 0
    missed0: int | None = None
    missed: int = 0
    resyncs0: int | None = None
    resyncs: int = 0
    late_resyncs: int = 0
    frames: int = 0
    values: int = 0
    error: str | None = None

    def rtf(self) -> float:
        """Simulated seconds per wall second over the measurement (nan if too short)."""
        if self.first is None or self.last is None or self.last[0] <= self.first[0]:
            return float("nan")
        return (self.last[1] - self.first[1]) / (self.last[0] - self.first[0])


def decode(frame: bytes) -> tuple[int, int, int, dict[str, Any], list[np.ndarray]]:
    """(first_step, steps, missed, status, columns) of a binary batch frame (docs/api.md)."""
    from server.streaming.view import decode_frame

    got = decode_frame(frame)
    if got["status"] is None:
        raise ValueError("a stream batch frame without its status block")
    return got["first_step"], got["steps"], got["missed"], got["status"], list(got["cols"].values())


async def _client(url: str, cookie: str, log: SessionLog, measure_at: float, stop_at: float) -> None:
    from websockets.asyncio.client import connect

    async with connect(
        url, additional_headers={"Cookie": cookie}, compression=None, max_size=None, ping_interval=None
    ) as ws:
        while True:
            now = time.monotonic()
            if now >= stop_at:
                return
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=min(0.5, max(0.01, stop_at - now)))
            except TimeoutError:
                continue
            now = time.monotonic()
            if not isinstance(frame, bytes):
                msg = json.loads(frame)
                if msg.get("type") == "hello":
                    log.next_step = int(msg["first_step"])
                continue
            first_step, steps, missed, status, cols = decode(frame)
            if now < measure_at:
                log.next_step = first_step + steps
                continue
            if log.next_step is not None and first_step != log.next_step:
                log.gaps += abs(first_step - log.next_step)
            log.next_step = first_step + steps
            resyncs = int(status["resyncs"])
            if log.missed0 is None or log.resyncs0 is None:
                log.missed0, log.resyncs0 = missed, resyncs
            new = resyncs - log.resyncs0 - log.resyncs
            if new > 0 and now - measure_at > EARLY:
                log.late_resyncs += new
            log.resyncs = resyncs - log.resyncs0
            log.missed = missed - log.missed0
            log.frames += 1
            log.values += sum(c.size for c in cols)
            point = (now, float(status["t"]))
            if log.first is None:
                log.first = point
            log.last = point


def _client_process(port: int, sessions: list[tuple[str, str]], measure_at: float, stop_at: float, out: Any) -> None:
    """One niced client process: a client per (session id, cookie); sends the logs back on ``out``."""
    os.nice(10)
    logs = [SessionLog(sid) for sid, _ in sessions]

    async def main() -> None:
        async def one(log: SessionLog, cookie: str) -> None:
            url = f"ws://127.0.0.1:{port}/api/sessions/{log.sid}/stream{PAGE_QUERY}"
            try:
                await _client(url, cookie, log, measure_at, stop_at)
            except Exception as exc:  # reported with the figures: a client that failed is a finding
                log.error = repr(exc)

        await asyncio.gather(*(one(log, cookie) for log, (_, cookie) in zip(logs, sessions, strict=True)))

    asyncio.run(main())
    out.send(logs)
    out.close()


class SessionsRefusedError(RuntimeError):
    """The server refused a session (409): it admits ``admitted`` sessions of the preset; ``detail`` says why."""

    def __init__(self, admitted: int, detail: str) -> None:
        super().__init__(f"the server admits {admitted} sessions: {detail}")
        self.admitted = admitted
        self.detail = detail


def trial(port: int, pid: int, n: int, preset: str, duration: float, procs: int) -> dict[str, Any]:
    """N private sessions with a client each for ``duration`` s on the lab at ``port``; the figures."""
    import httpx

    from server.settings import Settings

    base = f"http://127.0.0.1:{port}"
    students = [httpx.Client(base_url=base, timeout=60) for _ in range(n)]
    sessions: list[tuple[str, str]] = []
    try:
        for client in students:
            r = client.post("/api/sessions", json={"preset": preset})
            if r.status_code == 409:  # the server's limits (its log budget, IWIP_MAX_SESSIONS) admit no more
                raise SessionsRefusedError(len(sessions), r.json().get("detail", r.text)[:300])
            if r.status_code != 201:
                raise RuntimeError(f"creating session {len(sessions) + 1} of {n}: {r.status_code} {r.text[:200]}")
            sessions.append((r.json()["id"], f"iwip_owner={client.cookies['iwip_owner']}"))
        procs = max(1, min(procs, n))
        shares = [sessions[i::procs] for i in range(procs)]
        ctx = multiprocessing.get_context("spawn")
        connect_time = 5.0 + 0.2 * n  # spawned interpreters import first
        start_at = time.monotonic() + connect_time
        measure_at = start_at + WARMUP
        stop_at = measure_at + duration
        pipes, workers = [], []
        for share in shares:
            recv_end, send_end = ctx.Pipe(duplex=False)
            w = ctx.Process(target=_client_process, args=(port, share, measure_at, stop_at, send_end), daemon=True)
            w.start()
            pipes.append(recv_end)
            workers.append(w)
        while time.monotonic() < start_at:
            time.sleep(0.05)
        for client, (sid, _) in zip(students, sessions, strict=True):
            client.post(f"/api/sessions/{sid}/control", json={"action": "start"}).raise_for_status()
        while time.monotonic() < measure_at:
            time.sleep(0.05)
        pids = proc_cpu.tree(pid)
        cpu0, wall0, roles0 = proc_cpu.cpu_and_rss(pids)[0], time.monotonic(), proc_cpu.by_role(pids, pid)
        peak_rss = 0.0
        while time.monotonic() < stop_at:
            time.sleep(min(2.0, max(0.0, stop_at - time.monotonic())))
            peak_rss = max(peak_rss, proc_cpu.cpu_and_rss(pids)[1])
        cpu1, wall1, roles1 = proc_cpu.cpu_and_rss(pids)[0], time.monotonic(), proc_cpu.by_role(pids, pid)
        logs: list[SessionLog] = []
        for recv_end in pipes:
            logs += recv_end.recv()
        for w in workers:
            w.join(timeout=10)
    finally:
        for client, (sid, _) in zip(students, sessions, strict=False):
            try:
                client.delete(f"/api/sessions/{sid}")
            except httpx.HTTPError:
                pass
        for client in students:
            client.close()
    rtfs = [log.rtf() for log in logs]
    measured = [r for r in rtfs if r == r]
    return {
        "sessions": n,
        "duration": wall1 - wall0,
        "rtf_min": min(measured) if measured else float("nan"),
        "rtf_median": statistics.median(measured) if measured else float("nan"),
        "rtf_max": max(measured) if measured else float("nan"),
        "unmeasured": len(rtfs) - len(measured),
        "resyncs": sum(log.resyncs for log in logs),
        "late_resyncs": sum(log.late_resyncs for log in logs),
        "lost": sum(log.missed + log.gaps for log in logs),
        "frames": sum(log.frames for log in logs),
        "cpu": (cpu1 - cpu0) / (wall1 - wall0),
        "roles": proc_cpu.spent_between(roles0, roles1),
        "tick_hz": Settings().tick_hz,  # (the server's: it inherits this environment)
        "rss_mib": peak_rss,
        "processes": len(pids),
        "errors": [f"{log.sid}: {log.error}" for log in logs if log.error],
    }


def holds(r: dict[str, Any]) -> bool:
    """Every session at RTF >= 0.99, every one measured, no row lost, no client error."""
    return r["rtf_min"] >= RTF_GOAL and r["unmeasured"] == 0 and r["lost"] == 0 and not r["errors"]


def _print(r: dict[str, Any]) -> None:
    print(
        f"  N = {r['sessions']:3d}: RTF min {r['rtf_min']:.4f} median {r['rtf_median']:.4f} max {r['rtf_max']:.4f}; "
        f"re-syncs {r['resyncs']} ({r['late_resyncs']} after the first {EARLY:g} s); rows lost {r['lost']}; "
        f"server CPU {r['cpu'] * 100:.0f} % of a core, RSS {r['rss_mib']:.0f} MiB ({r['processes']} processes); "
        f"{'holds' if holds(r) else 'does NOT hold'}",
        flush=True,
    )
    tick_hz = r["tick_hz"]
    per = r["duration"] * tick_hz * r["sessions"]  # session-ticks measured
    parts = [
        f"{role} {(u + s) / per * 1e6:.1f}" + (f" (system {s / per * 1e6:.1f})" if s > 0.2 * (u + s) else "")
        for role, (u, s) in r["roles"].items()
        if u + s > 0
    ]
    print(f"    where it goes, us per session and {tick_hz:g} Hz tick: {', '.join(parts)}", flush=True)
    for e in r["errors"][:3]:
        print(f"    client error {e}", flush=True)


def run(
    n: int,
    preset: str,
    duration: float,
    procs: int,
    search: bool,
    search_duration: float,
    search_max: int,
) -> int:
    """Run the benchmark (and the search) and print it; exit status 0, 1 if the N given does not hold."""
    load0 = os.getloadavg()
    scratch = tempfile.TemporaryDirectory(prefix="iwip-bench-classroom-")  # the runs recorded: not the user's library
    env = {
        "IWIP_DATA_DIR": scratch.name,
        "IWIP_DEFAULT_AUTOSTART": "false",
        "IWIP_MAX_SESSIONS": str(max(n, search_max) + 2),
        "IWIP_MAX_RUN_TIME": repr(max(duration, search_duration) + 600.0),
        "IWIP_IDLE_TIMEOUT": "3600",
    }
    print(
        f"iwip-lab bench --classroom {n} --preset {preset}: one lab process on {os.cpu_count()} cores, "
        f"{procs} client process(es) at nice 10, {duration:g} s measured after {WARMUP:g} s",
        flush=True,
    )
    with served_lab(env, start_timeout=240.0) as (proc, port):
        main = trial(port, proc.pid, n, preset, duration, procs)
        _print(main)
        found: dict[int, bool] = {n: holds(main)}
        if search:
            cap = search_max  # lowered to what the server admits if it refuses sessions (its log budget)

            def attempt(probe: int) -> bool | None:
                nonlocal cap
                try:
                    r = trial(port, proc.pid, probe, preset, search_duration, procs)
                except SessionsRefusedError as exc:
                    cap = min(cap, exc.admitted)
                    print(f"  N = {probe:3d}: refused after {exc.admitted}: {exc.detail}", flush=True)
                    return None
                _print(r)
                found[probe] = holds(r)
                return found[probe]

            lo, hi = (n, None) if found[n] else (0, n)
            while hi is None and lo < cap:
                probe = min(cap, lo * 2)
                ok = attempt(probe)
                if ok is not None:
                    lo, hi = (probe, None) if ok else (lo, probe)
            while hi is not None and hi - lo > 1:
                probe = (lo + hi) // 2
                lo, hi = (probe, hi) if attempt(probe) else (lo, probe)
            limit = "the search's limit" if cap == search_max else "the most sessions the server admits"
            bound = f"< {hi}" if hi is not None else f">= {cap} ({limit})"
            print(f"  largest N holding RTF >= {RTF_GOAL} with no row lost: {lo} (N {bound})", flush=True)
    scratch.cleanup()
    load1 = os.getloadavg()
    print(f"  load average (1 min)    {load0[0]:.2f} before, {load1[0]:.2f} after ({os.cpu_count()} cores)")
    return 0 if found[n] else 1


def cli_main(args: argparse.Namespace) -> int:
    """``iwip-lab bench --classroom N`` from parsed arguments; bad values exit 2 with a one-line message."""
    from sim_core.config.presets import PresetError, load_preset

    def bad(message: str) -> int:
        print(f"iwip-lab bench: {message}", file=sys.stderr)
        return 2

    n = args.classroom
    if not 1 <= n <= 1000:
        return bad(f"--classroom N must be within 1-1000, not {n}")
    try:
        load_preset(args.preset)
    except PresetError as exc:
        return bad(f"--preset: {exc.message}")
    if not 1 <= args.search_max <= 1000:
        return bad(f"--search-max must be within 1-1000, not {args.search_max}")
    if not 1 <= args.search_duration <= 86_400:
        return bad(f"--search-duration must be within 1-86400 s, not {args.search_duration}")
    if args.procs < 1:
        return bad(f"--procs must be >= 1, not {args.procs}")
    if args.profile:
        from bench.tick import profile

        return profile(n, args.preset, args.duration, spin=args.spin)
    if args.spin:
        return bad("--spin goes with --profile")
    return run(n, args.preset, args.duration, args.procs, args.search, args.search_duration, args.search_max)
