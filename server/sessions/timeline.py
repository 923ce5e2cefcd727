"""The timeline of a session: the moment its pages look at, and resuming the run from a past moment.

**View time.** A paused session may be looked at at a past time ``t`` (s, ``0 <= t <= t_now``):
:func:`set_view` keeps the log row of that moment, and the 3D scene draws the live pendulum
there instead of at the run's present (``server/api/web_mount.py``'s reader asks
:func:`scene_state`). The view belongs to the session (every page of it sees the same
moment) and lapses by itself when the run starts again, is reset, replaced or forked.

**Fork.** :func:`fork_session` resumes the run from control step ``K``: the run's replay
document truncated to ``K`` steps is re-simulated off the session's lock and off the event
loop (``sim_core/engine/fork.py``: plant, controller and sensor states, the noise generator, a push
in progress and the pending keys are those of step ``K`` exactly), from the newest state the
run's checkpoints stored at or before ``K`` (``server/runs/recorder.py``: in memory, else in the
run library; less than one checkpoint interval to re-simulate, its running metrics with it),
or from t = 0 when there is none (no run library, a C backend), the settings in force now
are applied as one ``set`` event at ``K``, the discarded run goes to the library as
``forked`` (``Session.archive``), and the session continues with the fork. Its replay
document (``GET /api/sessions/{id}/config``) repeats its CSV byte for byte.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.jobs.pool import JobPool
from server.runs.recorder import contiguous_tail, session_blocks
from server.sessions.errors import SessionError
from server.sessions.live_metrics import RunningMetrics
from server.sessions.session import Session
from sim_core import Simulation
from sim_core.engine import layout as Lo
from sim_core.engine.fork import fork, nearest_state, settings_now
from sim_core.engine.snapshot import SimState
from sim_core.runlib.damage import guarded


class TimeOutsideRunError(ValueError):
    """A time or step outside the run; ``field`` names it (HTTP 422)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field
        self.message = message


@dataclass(frozen=True)
class ViewTime:
    """The moment a session's pages look at: control step ``step`` (time ``t`` = step dt, s)
    of the run ``sim``, with the plant state and log values the 3D scene draws there."""

    run: weakref.ref[Simulation]  # the run it belongs to (weak: a stale view keeps no old log alive)
    events: list[Any]  # ``sim.events`` then (small): a reset makes a new list, so the view lapses too
    step: int
    t: float
    theta1: float  # rad
    theta2: float  # rad, wheel relative to the body
    theta2_dot: float  # rad/s
    tau: float  # N m, motor torque applied over [t, t + dt)
    push_force: float  # N, the push's force at t (0: none)

    def to_json(self) -> dict[str, Any]:
        """``{"t", "step", "theta1", "theta2", "theta2_dot", "tau", "push_force"}`` (SI units)."""
        return {
            "t": self.t,
            "step": self.step,
            "theta1": self.theta1,
            "theta2": self.theta2,
            "theta2_dot": self.theta2_dot,
            "tau": self.tau,
            "push_force": self.push_force,
        }


_views: weakref.WeakKeyDictionary[Session, ViewTime] = weakref.WeakKeyDictionary()
_views_lock = threading.Lock()


def step_of(sim: Simulation, t: float | None = None, step: int | None = None, field: str = "t") -> int:
    """The control step of time ``t`` (s, nearest) or ``step`` itself, checked to lie in
    ``[0, sim.k]``; raises :class:`TimeOutsideRunError` naming ``field`` otherwise."""
    k = sim.k
    if step is not None:
        if not 0 <= step <= k:
            raise TimeOutsideRunError(field, f"step {step} is outside the run: expected 0 <= step <= {k}")
        return step
    if t is None or not math.isfinite(t):
        raise TimeOutsideRunError(field, f"expected a finite time in s, got {t!r}")
    end = k * sim.dt
    if not -0.5 * sim.dt < t < end + 0.5 * sim.dt:
        raise TimeOutsideRunError(field, f"t = {t:g} s is outside the run: expected 0 <= t <= {end:.6g} s")
    return min(k, max(0, round(t / sim.dt)))


def _moment(sim: Simulation, step: int, row: np.ndarray | None = None) -> ViewTime:
    """Under the session's lock: the view of ``sim`` at ``step``: log row ``row`` (default: the
    in-memory log's), or at the run's present the plant state now with the newest row's torque."""
    if step < sim.k:
        if row is None:
            row = np.array(sim.log_rows(step, step + 1)[0])
        th1, th2, th2d = row[Lo.L_TH1], row[Lo.L_TH2], row[Lo.L_TH2D]
        tau, push = row[Lo.L_TAU], row[Lo.L_PUSH]
    else:
        th1, th2, th2d = sim.x[Lo.X_TH1], sim.x[Lo.X_TH2], sim.x[Lo.X_TH2D]
        tau = sim.log[-1, Lo.L_TAU] if sim.log.shape[0] else 0.0
        push = 0.0
    return ViewTime(
        weakref.ref(sim), sim.events, step, step * sim.dt, float(th1), float(th2), float(th2d), float(tau), float(push)
    )


def set_view(session: Session, t: float | None) -> ViewTime | None:
    """Look at the paused session at time ``t`` (s), or back at its present (None).

    A row older than the in-memory window is read from the run library (this may wait for
    its writer: call it off the event loop). Raises :class:`SessionError` (409) while the
    session runs or when its run changes meanwhile, :class:`TimeOutsideRunError` (422, field
    ``t``) for a time outside the run or whose row the library no longer has."""
    if t is None:
        with _views_lock:
            _views.pop(session, None)
        return None
    with session.lock:
        if session.running:
            raise SessionError(f"session {session.id!r} is running: pause it to look at a past moment")
        sim = session.sim
        step = step_of(sim, t=t)
        if step >= sim.log_start or step == sim.k:
            return _keep_view(session, _moment(sim, step))
        marker = (sim.k, sim.events)
    stored = [rows for _a, rows in session_blocks(session, step, step + 1)]
    if not stored or stored[0].shape[0] == 0:
        raise TimeOutsideRunError("t", f"the row at t = {t:g} s is no longer stored (run library size limit)")
    with session.lock:
        if session.sim is not sim or (sim.k, sim.events) != marker or session.running:
            raise SessionError(f"session {session.id!r} changed meanwhile; try again")
        return _keep_view(session, _moment(sim, step, row=np.array(stored[0][0])))


def _keep_view(session: Session, view: ViewTime) -> ViewTime:
    with _views_lock:
        _views[session] = view
    return view


def view_of(session: Session) -> ViewTime | None:
    """The session's view time if it still holds (paused, same run, the step still logged), else None."""
    with _views_lock:
        view = _views.get(session)
    if view is None:
        return None
    sim = session.sim
    if view.run() is not sim or view.events is not sim.events or session.running or view.step > sim.k:
        with _views_lock:
            if _views.get(session) is view:
                del _views[session]
        return None
    return view


def view_json(session: Session) -> dict[str, Any]:
    """``{"live": bool, "view": ViewTime JSON or null, "t_now": s, "step_now": int}``."""
    view = view_of(session)
    with session.lock:
        now = {"t_now": session.sim.t, "step_now": session.sim.k}
    return {"live": view is None, "view": view.to_json() if view is not None else None, **now}


# ------------------------------------------------------------------------------ fork
def fork_session(
    session: Session, jobs: JobPool, step: int | None = None, t: float | None = None, start: bool = True
) -> dict[str, Any]:
    """Resume ``session`` from control step ``step`` (or time ``t``, s) with the settings in force now.

    Blocking (call it off the event loop): the re-simulation of ``step`` control steps runs
    on the calling thread with the session unlocked (the kernel releases the GIL). The
    session is paused first; if its run changes meanwhile (another client's change or
    reset) the fork is abandoned with 409. At the run's present (``step`` = the run's
    step) nothing is discarded: the run just goes on. Returns ``{"forked", "step", "t",
    "archived"}`` (``archived``: the library's id of the discarded run, or None).
    """
    slot = jobs.acquire("fork", session.id)  # 409 for a second fork of the session, 429 when the server is busy
    try:
        with session.lock:
            k = step_of(session.sim, t=t, step=step, field="step" if step is not None else "t")
            original = session.sim
            at_present = k == original.k and not original.diverged
            if not at_present:
                session.control("pause", changes={"action": "pause", "reason": "fork"})
                doc = original.replay_document()
                settings = settings_now(original)
                marker = (original.k, len(original.events), original.events)
                window = original.window_rows  # the fork keeps as many rows in memory as the run
                records = _state_records(session, k)
                memory = (original.log, original.log_start)  # (a view: rows once written never change)
        if at_present:
            if start:
                session.control("start")
            return {"forked": False, "step": k, "t": k * original.dt, "archived": None}
        state = nearest_state(doc, k, records)
        past = _rows_before(session, memory, state.step, k) if state is not None else None
        forked = fork(doc, k, settings, window_rows=window, state=state, past=past)
        if forked.diverged:  # only at the very step a run diverged
            raise SessionError(f"the run diverged at t = {forked.diverged_t} s: resume from an earlier moment")
        metrics = _fork_metrics(session, forked, state)
        with session.lock:
            if session.sim is not original or (original.k, len(original.events), original.events) != marker:
                raise SessionError(f"session {session.id!r} changed while it was being forked; try again")
            archived = session.archive("forked")
            session.adopt_fork(forked, metrics, parent_run=archived)
            with _views_lock:
                _views.pop(session, None)  # the view belonged to the discarded run
            if start:
                session.control("start")
        return {"forked": True, "step": k, "t": k * forked.dt, "archived": archived}
    finally:
        jobs.release(slot)


def _state_records(session: Session, step: int) -> Iterator[bytes]:
    """Under the session's lock: the records of the run's stored states at steps <= ``step``,
    newest first: the recorder's in memory (taken now), then lazily the run library's."""
    rec = session.recorder
    if rec is None:
        return iter(())
    kept = rec.state_records(step)
    run_id, library = rec.run_id, rec.store.library

    def records() -> Iterator[bytes]:
        yield from kept
        if run_id is not None:  # (older ones; the newest are in memory, committed or not)
            for _at, _events, record in guarded(run_id, library.iter_states(run_id, step)):
                yield record

    return records()


def _fork_metrics(session: Session, forked: Simulation, state: SimState | None) -> RunningMetrics:
    """The running metrics of the fork's rows before its step: the state's, with the rows the
    fork re-simulated since, or without one, every row of the run's up to the fork's step."""
    vector = state.extras.get("metrics") if state is not None else None
    if state is not None and vector is not None and forked.log_start <= state.step:
        metrics = RunningMetrics.resumed(forked.dt, forked.reset_config, vector)
        metrics.update(forked.log_rows(state.step, forked.k))
        return metrics
    metrics = RunningMetrics.for_config(forked.dt, forked.reset_config)
    for _first, rows in session_blocks(session, 0, forked.k):  # the fork's rows before k are the run's
        metrics.update(rows)
    return metrics


def _rows_before(
    session: Session, memory: tuple[np.ndarray, int], step: int, k: int, n: int = 1024
) -> np.ndarray | None:
    """The run's rows of steps ``step - n..step - 1`` for a fork from a state at ``step`` to hold
    its newest rows: from ``memory`` (the run's in-memory log and its first step), or, only when
    the fork re-simulates nothing (``step`` = ``k``) and would hold none, from the library (which
    may wait for its writer); None when memory has none and the fork holds rows of its own."""
    rows, start = memory
    if step - 1 >= start:
        return rows[max(start, step - n) - start : step - start]
    if step < k:
        return None
    return contiguous_tail(session_blocks(session, max(0, step - n), step), step)
