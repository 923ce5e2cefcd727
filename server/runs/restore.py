"""A lab process that starts gives back the sessions its dead predecessor left recording in the run library.

:func:`restore_sessions` runs once at startup (``server/app.py``'s lifespan, off the event loop)
when the process has a run library. Each run the library's recovery marked ``interrupted``
(``RunStore.recovered``: the runs of this process's sessions, ``server/workers.py:holds``) is,
newest per session id: validated (its session id, stored columns, control period, owner,
events); continued from the newest full state its checkpoints stored (``sim_core/engine/snapshot.py``:
plant, controller, sensors, noise generator, pending changes and the running metrics) or, for
a run without one (an older lab's), from its stored configuration at t = 0, with its
``set``/``push`` events (``sim_core.engine.simulation.replay`` semantics) block by block up to
the last step the library holds (at most ``restore_max_time`` simulated s re-simulated, else
the run is not given back; two runs at a time), keeping only the session's window in memory,
every stored row from there compared byte for byte with the re-simulated one in the
:data:`CHECKED` columns; then reopened in the library and given back as a paused session with
the SAME id and owner (a private session stays private to its browser; the browsers that had
joined it and its share key come back, so links handed out before the restart still join),
recording on as the SAME run, with the reason :data:`NOTE` (:data:`HANDED_OVER_NOTE` when the
run's events end with the previous process's hand-over at its last stored step: every row
kept). A run that fails any of this is skipped with one log line (it stays ``interrupted`` in
the runs drawer, its share key cleared); nothing a run holds can stop the startup.
"""

from __future__ import annotations

import logging
import math
import os
import sqlite3
import struct
import time
import zlib
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from server.api.validation import SESSION_ID
from server.auth.privacy import well_formed
from server.realtime.pacing import MAX_SPEED, MIN_SPEED
from server.runs.recorder import HAND_OVER, contiguous_tail
from server.sessions.budget import window_rows
from server.sessions.errors import SessionError
from server.sessions.live_metrics import RunningMetrics
from server.sessions.manager import DEFAULT_ID, SessionManager
from server.sessions.scenario import scenario_config
from server.workers import holds
from sim_core import Simulation
from sim_core.config.schema import ConfigError
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import Event, replay, replay_events, resume
from sim_core.engine.snapshot import SimState, StateFormatError, fits
from sim_core.runlib import RunLibrary, RunLibraryError, UnknownRunError

if TYPE_CHECKING:
    from server.auth.privacy import Access
    from server.sessions.session import Session

log = logging.getLogger("iwip.server")

NOTE = "restored after the lab process restarted at t = {t:.3f} s (rows after the last checkpoint are lost)"
"""The restored session's pause reason (``t``: simulated time of its last stored step, s)."""
HANDED_OVER_NOTE = "restored after the lab process restarted at t = {t:.3f} s (every row was kept)"
"""The pause reason instead of :data:`NOTE` when the run's last event is the hand-over of a
clean stop (``server/runs/recorder.py``'s ``HAND_OVER``) at the last step the library holds."""
WINDOW_NOTE = "; rows before t = {t:.3f} s are in the run library only"
"""Added to :data:`NOTE` when the run is longer than the session's in-memory window."""
THREADS = 2  # runs re-simulated at once (the kernel and zlib release the GIL)
CHECKED = ("t", "theta1", "theta1_dot", "theta2_dot", "tau", "k1", "theta1_meas")
"""The stored columns compared with the re-simulated ones: the plant's state, the torque, the
adaptive gain and a noisy measurement (the noise generator's state); a run that did not repeat
differs there, and decoding only these costs a quarter of decoding every column."""
CHUNK = 4096  # control steps re-simulated per call between comparisons (the library's block size)
PAST_ROWS = 1024  # stored rows before a run's state loaded back with it (its newest rows in memory)
SKIPPED = (
    RunLibraryError,
    UnknownRunError,
    ConfigError,
    SessionError,
    ValueError,
    KeyError,
    TypeError,
    sqlite3.Error,
    zlib.error,
    struct.error,
)
"""What a corrupt, foreign or unsimulatable run may raise while it is read and re-simulated."""


class RestoreError(ValueError):
    """Why one run is not given back (the log line says it)."""


@dataclass(frozen=True)
class Restored:
    """One session given back: its id, its run's id, its steps, the step its re-simulation
    started from (its last stored state's; 0: none) and the wall time taken (s)."""

    session: str
    run: str
    steps: int
    seconds: float
    from_step: int = 0


@dataclass
class Report:
    """What :func:`restore_sessions` did: the sessions given back, the runs skipped (id, why), wall s."""

    restored: list[Restored] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    seconds: float = 0.0


def restore_sessions(manager: SessionManager, access: Access | None = None) -> Report:
    """Give back the sessions of the runs ``manager.runs`` recovered (see the module docstring);
    ``access``: the private sessions' grants (``server/auth/privacy.py``; None: owners are set on
    the sessions only). Blocking: call it off the event loop. Off without a run library."""
    report = Report()
    store = manager.runs
    if store is None or not store.recovered:
        return report
    if manager.settings.restore_max_time == 0:
        _forget_keys(store.library, store.recovered)
        return report
    start = time.perf_counter()
    library = store.library
    newest: dict[str, tuple[float, str]] = {}
    for run_id in store.recovered:
        try:
            info = library.get_run(run_id)
            sid = info["session"]
            if not isinstance(sid, str) or not SESSION_ID.match(sid):
                raise RestoreError(f"its session id {sid!r} is not one this lab makes")
            created = float(info["created"])
        except SKIPPED as exc:
            _skip(report, run_id, exc)
            continue
        seen = newest.get(sid)
        if seen is None or created > seen[0]:
            if seen is not None:
                _skip(report, seen[1], RestoreError(f"session {sid!r} has a newer interrupted run"))
            newest[sid] = (created, run_id)
        else:
            _skip(report, run_id, RestoreError(f"session {sid!r} has a newer interrupted run"))
    room = manager.settings.max_sessions
    for sid, (_created, run_id) in sorted(newest.items(), key=lambda item: -item[1][0])[room:]:
        del newest[sid]  # no work for a session that would find no room: the newest runs first
        _skip(report, run_id, RestoreError(f"more interrupted sessions than IWIP_MAX_SESSIONS = {room}"))

    def one(sid: str, run_id: str) -> tuple[tuple[Session, int] | Exception, float]:
        t0 = time.perf_counter()
        try:
            return restore_run(manager, library, run_id, sid, access), time.perf_counter() - t0
        except Exception as exc:  # reported below, on the caller's thread
            return exc, time.perf_counter() - t0

    threads = max(1, min(THREADS, os.cpu_count() or 1, len(newest)))
    with ThreadPoolExecutor(threads, thread_name_prefix="iwip-restore") as pool:
        futures = [(sid, run_id, pool.submit(one, sid, run_id)) for sid, (_created, run_id) in newest.items()]
        for sid, run_id, future in futures:
            got, seconds = future.result()
            if isinstance(got, SKIPPED):
                _skip(report, run_id, got)
            elif isinstance(got, Exception):  # a bug must not stop the startup either: said with its traceback
                log.error("run %s not restored", run_id, exc_info=got)
                report.skipped.append((run_id, f"{type(got).__name__}: {got}"))
            else:
                session, from_step = got
                report.restored.append(Restored(sid, run_id, session.sim.k, seconds, from_step))
                log.info(
                    "session %s restored from run %s at t = %.3f s (re-simulated from t = %.3f s) in %.3f s",
                    sid,
                    run_id,
                    session.sim.t,
                    from_step * session.sim.dt,
                    seconds,
                )
    _forget_keys(library, [run_id for run_id, _why in report.skipped])
    report.seconds = time.perf_counter() - start
    if report.restored or report.skipped:
        log.info(
            "restore: %d sessions given back, %d runs skipped, in %.3f s",
            len(report.restored),
            len(report.skipped),
            report.seconds,
        )
    return report


def _forget_keys(library: RunLibrary, run_ids: list[str]) -> None:
    """Clear the share keys of interrupted runs this process will not give back (nothing reads
    them again: a secret at rest for nothing); a library that refuses is said in the log."""
    try:
        library.forget_share_keys(run_ids)
    except sqlite3.Error as exc:  # the startup goes on; the keys stay in the (owner-only) file
        log.error("run library: the share keys of %d runs not restored were not cleared: %s", len(run_ids), exc)


def _skip(report: Report, run_id: str, exc: BaseException) -> None:
    why = str(exc) if isinstance(exc, RestoreError) else f"{type(exc).__name__}: {exc}"
    report.skipped.append((run_id, why))
    log.warning("run %s not restored: %s", run_id, why)


def restore_run(
    manager: SessionManager, library: RunLibrary, run_id: str, session_id: str, access: Access | None
) -> tuple[Session, int]:
    """(the session ``session_id`` given back from the interrupted run ``run_id``, the step its
    re-simulation started from); raises one of :data:`SKIPPED` (nothing changed) when the run
    cannot be."""
    settings = manager.settings
    info = library.get_run(run_id)
    if library.recorded_by(run_id) == os.getpid():  # a second run store in one process (tests, benches)
        raise RestoreError("it was recorded by this process, which is alive")
    if not holds(settings, session_id):
        raise RestoreError(f"session {session_id!r} belongs to another worker")
    if session_id == DEFAULT_ID and not settings.default_session:
        raise RestoreError("this process holds no default session")
    if manager.find(session_id) is not None and session_id != DEFAULT_ID:
        raise RestoreError(f"session {session_id!r} exists already")
    if library.columns(run_id) != list(Lo.COLUMNS):
        raise RestoreError("it stores other columns than this lab's log (another version of the lab)")
    dt, steps = info["dt"], info["steps"]
    if not (isinstance(dt, float) and math.isfinite(dt) and dt > 0):
        raise RestoreError(f"its control period {dt!r} is not a time > 0 s")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
        raise RestoreError(f"its step count {steps!r} is not a whole number >= 0")
    owner = None if session_id == DEFAULT_ID else library.owner(run_id)  # `default` is everybody's
    if owner is not None and not well_formed(owner):
        raise RestoreError("its owner is not a browser identity")
    members = library.members(run_id) if owner is not None else []
    if not all(well_formed(m) for m in members):
        raise RestoreError("one of its members is not a browser identity")
    key = library.share_key(run_id) if owner is not None else None  # (`default` has no share key)
    if key is not None and not well_formed(key):
        raise RestoreError("its share key is not one this lab makes")  # (never the value: it may be a secret)
    events = library.events(run_id)
    for i, event in enumerate(events):
        step = event.get("step") if isinstance(event, Mapping) else None
        if not isinstance(step, int) or isinstance(step, bool) or step < 0:
            raise RestoreError(f"its event {i} has no control step")
    speed, variant = _controls(events)
    last = events[-1] if events else {}
    handed_over = last.get("kind") == "control" and last.get("changes") == HAND_OVER and last.get("step") == steps
    window = window_rows(settings, dt) if manager.runs is not None else None
    doc = library.replay_document(run_id)
    sim, metrics, from_step = resimulate(library, run_id, doc, steps, window, max_time=settings.restore_max_time)
    if sim.dt != dt:
        raise RestoreError(f"its configuration runs at dt = {sim.dt:g} s, the run was stored at {dt:g} s")
    note = (HANDED_OVER_NOTE if handed_over else NOTE).format(t=sim.t)
    if window is not None and steps > window:  # (the run is longer than the session keeps in memory)
        note += WINDOW_NOTE.format(t=sim.log_start * sim.dt)

    def setup(session: Session) -> None:
        library.reopen(run_id)  # first: if the library refuses, nothing else has changed
        session.owner = owner
        if owner is not None and access is not None:
            access.claim(session_id, owner)
            access.admit(session_id, members)  # who had joined by the share link,
            if key is not None:
                access.restore_key(session_id, key)  # and the link itself: it joins again
        # what the run's record holds (the manager does not show the session to Access yet)
        session.members, session.share_key = frozenset(members), key
        session.variant = variant
        session.pacer.speed = speed
        session.resume_run(run_id, events, metrics, note)

    if variant is not None and sim.preset is not None:
        try:
            scenario_config(sim.preset, str(sim.reset_config["controller.name"]), sim.reading, variant)
        except ConfigError as exc:
            raise RestoreError(f"its variant {variant} does not read: {exc}") from None
    session = manager.adopt(session_id, sim, setup)
    session.created = float(info["created"])
    return session, from_step


def _controls(events: list[Any]) -> tuple[float, int | None]:
    """(speed factor, preset variant) the run's control events leave in force: each new run's
    first event names them (``Session.control``), a later speed change too; 1 and None without."""
    speed, variant = 1.0, None
    for i, event in enumerate(events):
        changes = event.get("changes") if event.get("kind") == "control" else None
        if not isinstance(changes, Mapping):
            continue
        if "speed" in changes:
            value = changes["speed"]
            if isinstance(value, bool) or not isinstance(value, int | float) or not MIN_SPEED <= value <= MAX_SPEED:
                raise RestoreError(
                    f"its event {i} sets the speed {value!r}, not a factor in [{MIN_SPEED}, {MAX_SPEED}]"
                )
            speed = float(value)
        if "variant" in changes:
            value = changes["variant"]
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise RestoreError(f"its event {i} names the variant {value!r}, not a whole number >= 0")
            variant = value
    return speed, variant


def resimulate(
    library: RunLibrary,
    run_id: str,
    doc: Mapping[str, Any],
    steps: int,
    window: int | None,
    max_time: float = math.inf,
) -> tuple[Simulation, RunningMetrics, int]:
    """(the run ``run_id`` re-simulated from its replay document ``doc`` up to step ``steps``,
    keeping about ``window`` rows in memory; the metrics of all its rows; the step it was
    re-simulated from: its newest stored state that fits, :func:`stored_start`, else 0); every stored
    row from there compared byte for byte with the re-simulated one in the :data:`CHECKED`
    columns (:class:`RestoreError` on the first that differs: the run cannot be continued exactly;
    or when more than ``max_time`` simulated s would be re-simulated, before any is)."""
    start = stored_start(library, run_id, doc, steps, window)
    if start is None:
        sim = replay({**doc, "steps": 0}, window_rows=window)  # validates the configuration and every event
        events = sorted((e for e in replay_events(doc) if e.step > 0), key=lambda e: e.step)
        metrics = RunningMetrics.for_config(sim.dt, sim.reset_config)
    else:
        sim, events, metrics = start
    from_step = sim.k
    todo = (steps - sim.k) * sim.dt
    if todo > max_time:
        after = f" after its last stored state (t = {sim.t:.3f} s)" if sim.k else ""
        raise RestoreError(
            f"its {todo:.3f} s{after} are more than the {max_time:g} s a restart re-simulates (IWIP_RESTORE_MAX_TIME)"
        )

    def advance(target: int) -> None:
        """Step (folding the metrics) to ``target``, applying the events of steps up to it."""
        while sim.k < target and not sim.diverged:
            a = sim.k
            b = min(target, a + CHUNK)
            sim.keep_from = a  # the chunk's rows stay in memory until they are folded and compared
            due = [e for e in events if a < e.step <= b]
            sim.run(duration=b * sim.dt, events=due)
            if sim.k != b and not sim.diverged:
                raise RestoreError(f"re-simulating to step {b} stopped at step {sim.k}")
            metrics.update(sim.log_rows(a, sim.k))

    checked = [Lo.L[c] for c in CHECKED]
    for first, stored in library.iter_rows(run_id, sim.k, steps, CHECKED):
        advance(first)
        end = first + stored.shape[0]
        at = first
        while at < end:  # the block in chunks, each compared as soon as it is stepped
            b = min(end, at + CHUNK)
            advance(b)
            if sim.k < b:
                raise RestoreError(
                    f"the re-simulated run diverged at t = {sim.diverged_t} s, before its stored rows end"
                )
            mine = np.ascontiguousarray(sim.log_rows(at, b)[:, checked], dtype="<f8")
            theirs = np.ascontiguousarray(stored[at - first : b - first], dtype="<f8")
            if mine.shape != theirs.shape:
                raise RestoreError(f"its stored block of step {first} holds {theirs.shape} rows x columns")
            differ = mine.view("<u8") != theirs.view("<u8")  # bit patterns: byte for byte, NaN payloads too
            if differ.any():
                bad = int(np.flatnonzero(differ.any(axis=1))[0])
                raise RestoreError(f"its stored row of step {at + bad} differs from the re-simulated one")
            at = b
    advance(steps)
    if sim.k != steps:
        raise RestoreError(f"the re-simulated run diverged at t = {sim.diverged_t} s, before step {steps}")
    sim.keep_from = sim.k
    return sim, metrics, from_step


def stored_start(
    library: RunLibrary, run_id: str, doc: Mapping[str, Any], steps: int, window: int | None
) -> tuple[Simulation, list[Event], RunningMetrics] | None:
    """(the run at its newest stored state that fits ``doc`` and has its running metrics, with
    its :data:`PAST_ROWS` stored rows before it in memory; the events after it; those metrics);
    None when it has none (the records that do not decode or fit are passed over: an older
    one, or t = 0, serves)."""
    events = replay_events(doc)
    event_steps = [e.step for e in events]
    for _at, _n, record in library.iter_states(run_id, steps):
        try:
            state = SimState.decode(record)
            vector = state.extras.get("metrics")
            if vector is None or not fits(state, event_steps, steps):
                continue
            past = rows_before(library, run_id, state.step, PAST_ROWS)
            if state.step and past.shape[0] == 0:
                continue  # (the rows before it were pruned: the session would hold none)
            sim = resume({**doc, "steps": state.step}, state, window_rows=window, past=past)
            metrics = RunningMetrics.resumed(sim.dt, sim.reset_config, vector)
        except (StateFormatError, ConfigError, ValueError) as exc:
            log.warning("run %s: its state of step %d is not usable (%s); trying an older one", run_id, _at, exc)
            continue
        later = [e for e in events[state.events :] if e.step > state.step]  # (resume applied those at its step)
        return sim, later, metrics
    return None


def rows_before(library: RunLibrary, run_id: str, step: int, n: int) -> np.ndarray:
    """The run's stored rows of steps ``step - n..step - 1`` (:func:`contiguous_tail`)."""
    return contiguous_tail(library.iter_rows(run_id, max(0, step - n), step), step)
