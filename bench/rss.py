"""``iwip-lab bench --rss``: the served lab's memory over a long fast run (default: one simulated
hour at 10x, six minutes of wall clock), with the run library recording it.

A lab is served in a subprocess with its data in a temporary folder; one session runs at
``--rss-speed`` for ``--sim-time`` simulated seconds. Every 5 s of wall clock the server
process's resident memory (RSS), the simulated time, the real-time factor and the library's
size are sampled. With the in-memory log a window (``IWIP_LOG_WINDOW``, default 600 s), the
RSS grows until the window is full and then stays flat; the report gives the RSS when the
window filled and at the end, their difference, and the library's bytes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.served import served_lab

SAMPLE = 5.0  # s of wall clock between samples


def main(args: argparse.Namespace) -> int:
    """Run the benchmark; print the samples and the summary. Exit 1 if the session stopped early."""
    sim_time, speed = float(args.sim_time), float(args.rss_speed)
    with tempfile.TemporaryDirectory(prefix="iwip-bench-rss-") as data:
        env = {"IWIP_DATA_DIR": data, "IWIP_DEFAULT_AUTOSTART": "false"}
        if args.window is not None:
            env["IWIP_LOG_WINDOW"] = str(args.window)
        window = float(args.window) if args.window is not None else 600.0
        with served_lab(env) as (proc, port):
            return _measure(proc.pid, port, Path(data) / "runs.sqlite", sim_time, speed, window)


def _measure(pid: int, port: int, db: Path, sim_time: float, speed: float, window: float) -> int:
    import httpx
    import psutil

    server = psutil.Process(pid)
    http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30)
    r = http.post("/api/sessions", json={"id": "rss", "start": True, "speed": speed})
    r.raise_for_status()
    dt = float(r.json()["dt"])
    print(f"session at {speed:g}x, dt = {dt:g} s, window {window:g} s; sampling every {SAMPLE:g} s", flush=True)
    print(f"{'wall s':>7} {'sim s':>8} {'rtf':>6} {'RSS MiB':>8} {'library MiB':>12} {'state':>8}", flush=True)
    samples: list[dict[str, Any]] = []
    start = time.monotonic()
    state = "running"
    while True:
        time.sleep(SAMPLE)
        info = http.get("/api/sessions/rss").json()
        rss = server.memory_info().rss / 2**20
        lib = sum(p.stat().st_size for p in db.parent.glob("runs.sqlite*")) / 2**20 if db.exists() else 0.0
        wall = time.monotonic() - start
        samples.append({"wall": wall, "t": info["t"], "rss": rss, "lib": lib, "rtf": info["rtf"]})
        state = info["state"]
        print(f"{wall:7.0f} {info['t']:8.0f} {info['rtf']:6.2f} {rss:8.1f} {lib:12.1f} {state:>8}", flush=True)
        if info["t"] >= sim_time or state != "running":
            break
    http.post("/api/sessions/rss/control", json={"action": "pause"})
    full = [s for s in samples if s["t"] >= window]
    print()
    print(
        f"simulated {samples[-1]['t']:.0f} s in {samples[-1]['wall']:.0f} s of wall clock "
        f"(mean rtf {samples[-1]['t'] / samples[-1]['wall']:.2f}); state {state}"
    )
    print(f"RSS at the first sample      {samples[0]['rss']:8.1f} MiB")
    if full:
        rss_full = [s["rss"] for s in full]
        print(f"RSS when the window filled   {full[0]['rss']:8.1f} MiB (t = {full[0]['t']:.0f} s)")
        print(f"RSS after that: median {statistics.median(rss_full):.1f}, max {max(rss_full):.1f} MiB")
        print(
            f"RSS at the end               {samples[-1]['rss']:8.1f} MiB "
            f"({samples[-1]['rss'] - full[0]['rss']:+.1f} MiB since the window filled)"
        )
    print(
        f"run library on disk          {samples[-1]['lib']:8.1f} MiB "
        f"({samples[-1]['lib'] / max(samples[-1]['t'], 1e-9) * 3600:.0f} MiB per simulated hour)"
    )
    return 0 if state == "running" and samples[-1]["t"] >= sim_time else 1


if __name__ == "__main__":
    sys.exit(main(argparse.Namespace(sim_time=3600.0, rss_speed=10.0, window=None)))
