"""``iwip-lab bench --restore``: what giving sessions back costs a lab process that starts (server/runs/restore.py).

A run library in a temporary folder gets ``--restore-sessions`` sessions of the default preset,
each stepped ``--restore-seconds`` simulated seconds and checkpointed, then left as ``kill -9``
leaves it (nothing archived, the recording process gone). Each of 5 repetitions restores a
fresh copy of that library: the run store's opening (recovery) and :func:`restore_sessions`
(validation, re-simulation from each run's last stored state, or from t = 0 for a run without
one, compared block by block with the stored rows, reopening). Prints the medians in s of
wall clock, their sum (what the lab takes before it answers) and the steps re-simulated.
"""

from __future__ import annotations

import shutil
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path

DEAD_PID = 2**22 + 12345  # beyond Linux's pid_max: no such process


def _crashed_library(folder: Path, sessions: int, seconds: float) -> tuple[Path, float]:
    """(a run library as a crash leaves it, the control period in s)."""
    from server.runs.recorder import RunStore
    from server.sessions.manager import SessionManager
    from server.settings import Settings

    path = folder / "crashed.sqlite"
    settings = Settings(runlib_path=str(path), default_session=False)
    runs = RunStore(settings)
    manager = SessionManager(settings, runs=runs)
    dt = 0.0
    for _ in range(sessions):
        session = manager.create()
        dt = session.sim.dt
        total = round(seconds / dt)
        while session.sim.k < total:  # a minute at a time, each written before the next (the writer's queue)
            session.control("step", steps=min(total - session.sim.k, round(60.0 / dt)))
            with session.lock:
                assert session.recorder is not None
                session.recorder.checkpoint(time.monotonic(), force=True)
            if not runs.flush(timeout=600):
                raise RuntimeError("the run library's writer did not catch up")
    runs.close()
    con = sqlite3.connect(path)
    with con:
        con.execute("UPDATE runs SET pid = ? WHERE state = 'recording'", (DEAD_PID,))
    con.close()  # the last connection: its WAL goes into the file, which is copied alone
    return path, dt


def main(sessions: int, seconds: float) -> int:
    """Print the medians (module docstring)."""
    from server.runs.recorder import RunStore
    from server.runs.restore import restore_sessions
    from server.sessions.manager import SessionManager
    from server.settings import Settings

    with tempfile.TemporaryDirectory(prefix="iwip-bench-restore-") as tmp:
        folder = Path(tmp)
        crashed, dt = _crashed_library(folder, sessions, seconds)
        opening, restoring, steps, resimulated = [], [], 0, 0
        for i in range(5):
            path = folder / f"copy{i}.sqlite"
            shutil.copyfile(crashed, path)
            settings = Settings(runlib_path=str(path), default_session=False)
            t0 = time.perf_counter()
            runs = RunStore(settings)
            t1 = time.perf_counter()
            manager = SessionManager(settings, runs=runs)
            report = restore_sessions(manager)
            t2 = time.perf_counter()
            if len(report.restored) != sessions or report.skipped:
                raise RuntimeError(f"restored {len(report.restored)} of {sessions} sessions: {report.skipped}")
            steps = sum(r.steps for r in report.restored)
            resimulated = sum(r.steps - getattr(r, "from_step", 0) for r in report.restored)
            opening.append(t1 - t0)
            restoring.append(t2 - t1)
            for sid in manager.ids():
                manager.delete(sid)
            runs.close()
    print(
        f"restore of {sessions} sessions x {seconds:g} s at dt = {dt:g} s ({steps} steps, {resimulated} re-simulated), 5 runs:"
    )
    print(f"  run store opening (recovery): median {statistics.median(opening):.3f} s")
    print(
        f"  restore_sessions: median {statistics.median(restoring):.3f} s "
        f"({statistics.median(restoring) / sessions:.3f} s per session; "
        f"{steps * dt / statistics.median(restoring):.0f}x real time), runs {', '.join(f'{t:.3f}' for t in restoring)}"
    )
    total = [a + b for a, b in zip(opening, restoring, strict=True)]
    print(f"  opening + restore (before the lab answers): median {statistics.median(total):.3f} s")
    return 0
