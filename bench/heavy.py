"""``./lab bench heavy``: does a watched 1 kHz session keep time while heavy reads are answered?

Makes a stored run of ``--rows`` steps (a headless simulation written straight into a run
library in a temporary folder), serves the lab on it (``iwip-lab serve`` in a subprocess,
``IWIP_MAX_JOBS`` = 16 so that every request of a phase is admitted at once), steps a private
``busy`` session ``--rows`` steps, reads the ``default`` session's stream (1x, dt = 1 ms) and,
one phase after the other, from another process:

- **idle**: no request (the machine's own floor, over 5 s);
- **rows**: 8 x ``GET /api/sessions/busy/rows?max_points=1000000`` (JSON);
- **exports**: 8 exports of the stored run (2 each of CSV, .mat, replay.json, binary rows);
- **history**: 8 stream clients of ``busy`` replaying its history at once (``?history=1``,
  at most ``IWIP_HISTORY_ROWS`` rows, JSON; ``bench/replays.py``);
- **both**: the 16 reads and the 8 replays at once (``IWIP_MAX_JOBS`` = 24).

``--repeats N`` runs it all N times (a fresh server each) and prints each figure's median.

For each phase: its wall time, the largest gap between two batches of the ``default`` stream
(30 Hz: 33 ms when nothing stalls), the session's re-syncs, the answers by status, the bytes
answered and the lab process's resident memory after it (and its peak, ``VmHWM``). Single
runs on a shared machine: read them as orders of magnitude.
"""

from __future__ import annotations

import asyncio
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.loop import LOAD, Watch, _request, _watch
from bench.served import served_lab

# the LOAD script of bench/loop.py counts statuses; this one also counts the bytes
SIZED_LOAD = LOAD.replace(
    "out[i] = resp.status\n            while resp.read(1 << 20):\n                pass",
    "size = 0\n            while chunk := resp.read(1 << 20):\n                size += len(chunk)\n"
    "            out[i] = [resp.status, size]",
).replace("out[i] = exc.code", "out[i] = [exc.code, 0]")
assert "size += len(chunk)" in SIZED_LOAD and "[exc.code, 0]" in SIZED_LOAD, (
    "bench/loop.py's LOAD changed: update SIZED_LOAD"
)


def _memory(pid: int) -> tuple[float, float]:
    """(resident, peak resident) MiB of process ``pid`` (Linux ``/proc``; NaN elsewhere)."""
    try:
        fields = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines())
    except OSError:
        return float("nan"), float("nan")
    return int(fields["VmRSS"].split()[0]) / 1024, int(fields["VmHWM"].split()[0]) / 1024


def stored_run(db: Path, sim: Any) -> str:
    """Store the stepped simulation ``sim`` as a finished run (of everybody's) in the library file ``db``; its id."""
    from sim_core.runlib import RunLibrary

    library = RunLibrary(db)
    run = library.begin_run(dt=sim.dt, config=sim.reset_config, preset=sim.preset, controller="astw", session="old")
    library.append_rows(run, 0, sim.log)
    library.finish_run(run, reason="reset", replay=sim.replay_document())
    library.close()
    return run


async def _phases(base: str, ws: str, cookie: str, pid: int, run: str) -> list[dict[str, Any]]:
    import json
    import subprocess
    import sys

    stop = asyncio.Event()
    live = Watch()
    task = asyncio.create_task(_watch(f"{ws}/api/sessions/default/stream", live, stop, True, cookie))
    await asyncio.sleep(2.0)
    rows = "/api/sessions/busy/rows?max_points=1000000"
    kinds = ("export.csv", "export.mat", "replay.json", "rows?format=binary&max_points=1000000")
    exports = [f"/api/runs/{run}/{kind}" for kind in kinds] * 2
    out: list[dict[str, Any]] = []

    def load(paths: list[str]) -> list[list[int]]:
        if not paths:
            return []
        calls = json.dumps([("GET", p, None) for p in paths])
        done = subprocess.run(
            [sys.executable, "-c", SIZED_LOAD, base, calls, cookie], capture_output=True, text=True, check=True
        )
        answers: list[list[int]] = json.loads(done.stdout)
        return answers

    def replays(n: int) -> list[list[int]]:
        if n == 0:
            return []
        url = f"{ws}/api/sessions/busy/stream?history=1"
        done = subprocess.run(
            [sys.executable, "-m", "bench.replays", url, cookie, str(n)], capture_output=True, text=True, check=True
        )
        return [[status, 0] for status, _rows, _digest in json.loads(done.stdout)]

    phases: tuple[tuple[str, list[str], int], ...] = (
        ("idle", [], 0),
        ("rows", [rows] * 8, 0),
        ("exports", exports, 0),
        ("history", [], 8),
        ("both", [rows] * 8 + exports, 8),
    )
    for name, paths, histories in phases:
        await asyncio.sleep(1.0)
        t0 = time.monotonic()
        if paths or histories:
            parts = await asyncio.gather(asyncio.to_thread(load, paths), asyncio.to_thread(replays, histories))
            answers = parts[0] + parts[1]
        else:
            await asyncio.sleep(5.0)
            answers = []
        t1 = time.monotonic()
        await asyncio.sleep(0.6)
        statuses: dict[int, int] = {}
        for status, _size in answers:
            statuses[status] = statuses.get(status, 0) + 1
        rss, peak = _memory(pid)
        out.append(
            {
                "phase": name,
                "wall": t1 - t0,
                "gap": live.max_gap(t0, t1),
                "resyncs": live.resyncs_during(t0, t1),
                "statuses": statuses,
                "mb": sum(size for _s, size in answers) / 1e6,
                "rss": rss,
                "peak": peak,
            }
        )
    stop.set()
    await task
    return out


def run(rows: int = 300_000) -> list[dict[str, Any]]:
    """Run the phases against a fresh server; one dict of figures per phase."""
    with tempfile.TemporaryDirectory(prefix="iwip-bench-heavy-") as tmp:
        db = Path(tmp) / "runs.sqlite"
        from sim_core import Simulation
        from sim_core.config.presets import load_preset

        sim = Simulation(dict(load_preset("sim-s1-case1").overrides), preset="sim-s1-case1")
        sim.step(rows)
        run_id = stored_run(db, sim)
        env = {"IWIP_DEFAULT_AUTOSTART": "true", "IWIP_RUNLIB_PATH": str(db), "IWIP_MAX_JOBS": "24"}
        env["IWIP_DATA_DIR"] = tmp
        with served_lab(env) as (proc, port):
            base, ws = f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}"
            cookie = _request(base, "POST", "/api/sessions", {"id": "busy"})
            _request(base, "POST", "/api/sessions/busy/control", {"action": "step", "steps": rows}, cookie)
            return asyncio.run(_phases(base, ws, cookie, proc.pid, run_id))


def main(rows: int = 300_000, repeats: int = 1) -> int:
    """Run the benchmark ``repeats`` times and print each phase's figures (medians); exit status 0."""
    print(
        f"iwip-lab bench heavy: the default session at 1x streamed while heavy reads of {rows} rows run "
        f"({repeats} run{'s' if repeats > 1 else ''}{', medians' if repeats > 1 else ''}) ..."
    )
    runs = [run(rows) for _ in range(repeats)]
    for i, first in enumerate(runs[0]):
        phase = [r[i] for r in runs]

        def median(key: str, phase: list[dict[str, Any]] = phase) -> float:
            return statistics.median(float(r[key]) for r in phase)

        statuses: dict[int, int] = {}
        for r in phase:
            for status, n in r["statuses"].items():
                statuses[status] = statuses.get(status, 0) + n
        print(
            f"  {first['phase']:8s} wall {median('wall'):6.2f} s; default stream: max gap {median('gap') * 1e3:6.0f} ms, "
            f"re-syncs {median('resyncs'):g}; answers {statuses}, {median('mb'):7.1f} MB; "
            f"lab RSS {median('rss'):6.0f} MiB (peak {median('peak'):6.0f})"
        )
    return 0
