"""A fork of a recorded session goes on from the nearest state its checkpoints stored (server/sessions/timeline.py).

The session steps with checkpoints on a fake clock; the fork at step K must be the one
re-simulated from t = 0 (``sim_core.engine.fork.fork`` without a state): the same rows from
the state's step, the same replay document and the same running metrics; the fork's memory
starts at the state (so it was used); a fork of the fork, earlier, starts from a state of
the parent's; a session without a run library forks from t = 0 as before.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.jobs.pool import JobPool
from server.runs.recorder import RunStore, whole_run
from server.sessions.live_metrics import RunningMetrics
from server.sessions.manager import SessionManager
from server.sessions.session import Session
from server.sessions.timeline import fork_session
from sim_core import metrics as M
from sim_core.engine import layout as Lo
from sim_core.engine.fork import fork, settings_now

from .helpers import lab_settings
from .test_units import FakeClock


def _recorded(tmp_path: Path) -> tuple[SessionManager, RunStore, Session]:
    settings = lab_settings(runlib_path=str(tmp_path / "runs.sqlite"), default_session=False)
    runs = RunStore(settings)
    manager = SessionManager(settings, clock=FakeClock(), runs=runs)
    session = manager.create()
    for chunk in range(6):  # 6 x 400 steps, a checkpoint (and a state) after each
        if chunk == 2:
            session.set_params({"controller.astw.alpha1": 1.3 * float(session.sim.config["controller.astw.alpha1"])})
        session.control("step", steps=400)
        with session.lock:
            assert session.recorder is not None
            session.recorder.checkpoint(0.0, force=True)
    return manager, runs, session


def test_a_fork_starts_from_the_nearest_stored_state_and_equals_the_fork_from_t0(tmp_path: Path) -> None:
    manager, runs, session = _recorded(tmp_path)
    jobs = JobPool(max_jobs=4, workers=1)
    doc, settings = session.replay_document(), settings_now(session.sim)
    from_zero = fork(doc, 1900, settings)  # the reference: 1900 steps re-simulated
    assert runs.flush(timeout=30)
    run_id = session.run_id()
    assert run_id is not None
    nearest = next(runs.library.iter_states(run_id, 1900))[0]  # the newest stored state at or before 1900
    assert 1600 <= nearest < 1900  # (the 4th forced checkpoint's, or a step request's later one)
    out = fork_session(session, jobs, step=1900, start=False)
    assert out["forked"] and out["step"] == 1900
    forked = session.sim
    assert forked.log_start == nearest - 1024  # it started there, with the 1024 rows before in memory
    assert forked.replay_document() == from_zero.replay_document()
    assert forked.log.tobytes() == from_zero.log_rows(nearest - 1024, 1900).tobytes()
    folded = RunningMetrics.for_config(from_zero.dt, from_zero.reset_config)
    folded.update(from_zero.log)  # every row of the reference at once
    assert session.metrics.to_json() == folded.to_json() and folded.n == 1900
    reference = M.compute(from_zero.log, from_zero.dt)
    for key in ("ise", "iae", "peak_tau", "max_abs_theta1"):
        assert np.isclose(folded.to_json()[key], reference[key], rtol=1e-9, atol=0.0), key
    session.control("step", steps=300)
    from_zero.step(300)
    assert runs.flush(timeout=30)
    rows, _dt = whole_run(session, max_bytes=2**30)  # its past from the library (the parent's rows), then its own
    assert rows.tobytes() == from_zero.log.tobytes()

    doc2, settings2 = session.replay_document(), settings_now(session.sim)
    again = fork(doc2, 900, settings2)
    parent_states = [step for step, _events, _record in runs.library.iter_states(run_id, 900)]
    fork_session(session, jobs, step=900, start=False)  # a fork of the fork, before its step: a parent's state
    # (the rows before that state left the first fork's memory: this one holds those it re-simulated)
    assert session.sim.log_start == parent_states[0] >= 800
    assert session.sim.log.tobytes() == again.log_rows(parent_states[0], 900).tobytes()
    latest = session.latest_row()  # (the 3D view's row: the run's newest)
    assert latest is not None and np.array([latest[c] for c in Lo.COLUMNS]).tobytes() == again.log[-1].tobytes()
    assert session.sim.replay_document() == again.replay_document()
    for sid in manager.ids():
        manager.delete(sid)
    runs.close()


def test_without_a_run_library_a_fork_re_simulates_from_t0(tmp_path: Path) -> None:
    manager = SessionManager(lab_settings(runlib=False, default_session=False), clock=FakeClock())
    session = manager.create()
    session.control("step", steps=1000)
    doc, settings = session.replay_document(), settings_now(session.sim)
    fork_session(session, JobPool(max_jobs=4, workers=1), step=700, start=False)
    assert session.sim.log_start == 0
    assert session.sim.log.tobytes() == fork(doc, 700, settings).log.tobytes()
