"""``./lab bench fork``: what "resume from here" costs 599 s into a 1 ms run (server/sessions/timeline.py).

A session of the default preset (dt = 1 ms) with a run library in a temporary folder is
stepped ``--seconds`` + 1 simulated seconds, checkpointed every ``runlib_checkpoint`` (2 s)
of simulated time as a session running at real time is; then forked ``--repeats`` times
(paused, no start), each fork 0.3 s earlier than the last from about ``--seconds`` on (a fork
at the run's present does not fork). Prints each fork's wall time (the whole
:func:`fork_session`: re-simulation, metrics, archiving the discarded run) and the median.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path


def main(seconds: float = 599.0, repeats: int = 5) -> int:
    """Print the forks' wall times (module docstring)."""
    from server.jobs.pool import JobPool
    from server.runs.recorder import RunStore
    from server.sessions.manager import SessionManager
    from server.sessions.timeline import fork_session
    from server.settings import Settings

    with tempfile.TemporaryDirectory(prefix="iwip-bench-fork-") as tmp:
        settings = Settings(runlib_path=str(Path(tmp) / "runs.sqlite"), default_session=False)
        runs = RunStore(settings)
        manager = SessionManager(settings, runs=runs)
        session = manager.create()
        dt = session.sim.dt
        total = round((seconds + 1.0) / dt)
        chunk = max(1, round(settings.runlib_checkpoint / dt))
        t0 = time.perf_counter()
        while session.sim.k < total:  # the checkpoints of a run at real time: one per 2 s
            session.control("step", steps=min(chunk, total - session.sim.k))
            with session.lock:
                assert session.recorder is not None
                session.recorder.checkpoint(time.monotonic(), force=True)
        if not runs.flush(timeout=600):
            raise RuntimeError("the run library's writer did not catch up")
        made = time.perf_counter() - t0
        jobs = JobPool(max_jobs=4, workers=1)
        times = []
        for i in range(repeats):
            step = round((seconds - 0.3 * i) / dt)
            t1 = time.perf_counter()
            out = fork_session(session, jobs, step=step, start=False)
            times.append(time.perf_counter() - t1)
            if not out["forked"]:
                raise RuntimeError(f"no fork at step {step}")
        for sid in manager.ids():
            manager.delete(sid)
        runs.close()
    print(
        f"fork of a {seconds + 1:g} s run at dt = {dt:g} s (made in {made:.1f} s), {repeats} forks from t = {seconds:g} s:"
    )
    print(
        f"  fork_session: median {statistics.median(times):.3f} s, max {max(times):.3f} s, "
        f"runs {', '.join(f'{t:.3f}' for t in times)}"
    )
    return 0
