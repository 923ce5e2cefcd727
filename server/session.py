"""A session: one simulation run in real time, its log, its events and its stream clients.

Every change reaches the simulation through this one door, under the session's lock, so it
takes effect at a control-step boundary: the loop's :meth:`Session.tick` holds the same lock
while it steps. The loop only ever *tries* the lock, and a long step request takes it one
chunk of bounded wall time at a time (``server/chunked.py``), sending each chunk's rows to
the clients itself, so it never stalls the loop, the other sessions or this one's clients.

Times: ``t`` is simulation time (s); ``lag`` and ``jitter`` are wall-clock seconds.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_core import REGISTRY, Simulation
from sim_core import layout as Lo
from sim_core.config import to_json
from sim_core.simulation import Event

from . import tickstate as T
from .budget import limit_note, row_cap, time_limit, window_rows
from .chunked import step_in_chunks
from .errors import SessionError
from .fallen import FallenDetector, Transition
from .live_metrics import RunningMetrics
from .pacing import Pacer
from .scenario import scenario_info
from .settings import Settings
from .stream import FULL_VIEW, Batch, Close, Subscriber, dumps
from .stream_status import N_STATUS, StatusSnapshot, session_block
from .stream_view import StreamView, status_block_fields
from .tickstate import BoolEntry, Entry, IntEntry, OptionalEntry, Replaced, Replans, flush_due, new_state

if TYPE_CHECKING:
    from .runlib import RunStore, SessionRecorder

log = logging.getLogger("iwip.server")

Listener = Callable[[str, dict[str, Any]], None]
"""``listener(session_id, message)``: called on the thread that made the change; must not block."""

HEARTBEAT = 0.5  # s between status-only batches while nothing changes
LOCKSTEP_AHEAD = 1.0  # simulated s of log rows the lockstep path reserves at a time (plan_room)
WS_GONE = 4410  # close code: the session was deleted


@dataclass(frozen=True)
class History:
    """What a new client asked to see of the past: rows ``first_step...`` and their events."""

    first_step: int
    rows: np.ndarray
    events: list[dict[str, Any]]
    status: StatusSnapshot
    dt: float  # control period, s

    def batches(self, chunk: int) -> Iterator[Batch]:
        """The history as batches of at most ``chunk`` rows (events with the rows they precede)."""
        n = self.rows.shape[0]
        starts = list(range(0, n, chunk)) or [0]
        pending = sorted(self.events, key=lambda e: int(e["step"]))
        for i, a in enumerate(starts):
            b = min(n, a + chunk)
            last = i == len(starts) - 1
            end_step = self.first_step + b
            evs = [e for e in pending if last or int(e["step"]) < end_step]
            pending = pending[len(evs) :]
            yield Batch.build(self.first_step + a, self.rows[a:b], evs, self.status, dt=self.dt)


class Session:
    """One simulation run paced against the wall clock (see the module docstring)."""

    # the loop's numbers, kept in tick_state for the lockstep's call (server/tickstate.py)
    lag = Entry(T.LAG)  # s
    jitter = Entry(T.JITTER)  # s
    _cost = OptionalEntry(T.COST)  # estimated wall time per control step, s (None: not measured)
    _room_until = IntEntry(T.ROOM_UNTIL)  # the lockstep path may step up to this step without rechecking _room
    _published = IntEntry(T.PUBLISHED)  # the first step not sent to the clients yet
    _next_flush = Entry(T.NEXT_FLUSH)  # wall time the next batch is due, s
    _last_flush = Entry(T.LAST_FLUSH)  # wall time of the last batch, s
    running = BoolEntry(T.RUNNING)  # runs on its own (paced by the loop)
    _needs_anchor = BoolEntry(T.ANCHOR_DUE)  # the pacer is anchored at the next tick
    _dirty = BoolEntry(T.DIRTY)  # the clients get a batch even without new rows
    _events_published = IntEntry(T.EVENTS_PUBLISHED)  # of _events, those sent to the clients
    if TYPE_CHECKING:
        sim: Simulation  # the run
        metrics: RunningMetrics  # its running metrics
        fallen: FallenDetector  # its fallen detector
        note: str | None  # why the session paused itself (other than divergence)
    else:  # (replacing one renews the lockstep's slot, setting the note its frames' plan: server/tickstate.py)
        sim = Replaced()
        metrics = Replaced()
        fallen = Replaced()
        note = Replans()

    def __init__(
        self,
        session_id: str,
        sim: Simulation,
        settings: Settings,
        listeners: list[Listener] | None = None,
        clock: Callable[[], float] = time.monotonic,
        runs: RunStore | None = None,
    ) -> None:
        self.tick_state = new_state()  # (server/tickstate.py; never replaced: the lockstep's table points at it)
        self.id = session_id
        self.owner: str | None = None  # the browser identity that created it (server/privacy.py); None: public
        self.members: frozenset[str] = frozenset()  # the browsers that joined it by its share link (privacy.py)
        self.share_key: str | None = None  # that link's key (privacy.py; a secret: only its run's record keeps it)
        self.settings = settings
        self.sim = sim
        self.lock = threading.RLock()
        self.running = False
        self.note = None
        self.created = time.time()
        self.subscribers: set[Subscriber] = set()
        self.lag = 0.0
        self.jitter = 0.0
        self._clock = clock
        self._listeners = listeners if listeners is not None else []
        self._own_listeners: list[Listener] = []
        self.pacer = Pacer(sim.dt)
        self.last_active = clock()
        self._last_flush = -math.inf
        self._next_flush = -math.inf
        self.stopping = threading.Event()  # set when the server stops: long requests end early
        self._step_token = 0  # bumped by every control request: ends an in-flight step request
        self.variant: int | None = None  # the preset's variant the run was built with (0-based)
        self.recorder: SessionRecorder | None = None  # records its runs in the run library (server/runlib.py)
        self._limits_key: tuple[Any, ...] | None = None  # what _limits was computed for (_cap_steps)
        self._limits: tuple[int, str, int | None] = (0, "bytes", None)  # row_cap's rows and limit, time_limit
        self._restarted(announce=False)
        if runs is not None:
            self.recorder = runs.recorder(self)
            self._restarted(announce=False)

    # ------------------------------------------------------------------ read
    @property
    def state(self) -> str:
        """``running``, ``paused`` or ``diverged``."""
        if self.sim.diverged:
            return "diverged"
        return "running" if self.running else "paused"

    @property
    def reason(self) -> str | None:
        """Why the session is not running on its own: the divergence or another pause reason."""
        return self.sim.diverged_reason if self.sim.diverged else self.note

    def status(self) -> dict[str, Any]:
        """The stream's Status object (``docs/api.md``): :meth:`status_snapshot`'s."""
        with self.lock:
            return self.status_snapshot().to_dict()

    def status_snapshot(self) -> StatusSnapshot:
        """The status now, without building its dict (``server/stream_status.py``); the caller holds the lock."""
        sim = self.sim
        fallen = self.fallen
        metrics = self.metrics
        diverged_t = sim.diverged_t
        fallen_t = fallen.fallen_t
        block = np.empty(N_STATUS)
        session_block(  # one compiled call, from the pacer's, the loop's and the metrics' state vectors
            block,
            self.pacer.state,
            self.tick_state,
            metrics.state,
            sim.k,
            sim.dt,
            self.running,
            math.nan if diverged_t is None else diverged_t,
            fallen.fallen,
            math.nan if fallen_t is None else fallen_t,
            len(self.subscribers),
            metrics.dwell_n,
        )
        return StatusSnapshot(block, self.state, self.reason)

    def info(self) -> dict[str, Any]:
        """SessionInfo (``docs/api.md``): the status plus identity and configuration."""
        with self.lock:
            st = self.status()
            return {
                "id": self.id,
                "preset": self.sim.preset,
                "reading": self.sim.reading,
                "controller": self.sim.config["controller.name"],
                "dt": self.sim.dt,
                "created": self.created,
                **st,
                "config": to_json(self.sim.config),
                "pending": to_json(self.sim.pending),
                **scenario_info(self.sim.preset, self.sim.config["controller.name"], self.sim.reading, self.variant),
            }

    def peek(self, wait: float = 0.002) -> tuple[dict[str, float], float] | None:
        """(``state_now()``, the newest row's ``tau`` in N m), or None when the lock is not free
        within ``wait`` s (a chunk of a step request holds it): readers that must not wait."""
        if not self.lock.acquire(timeout=wait):
            return None
        try:
            tau = float(self.sim.log[-1, Lo.L_TAU]) if self.sim.k else 0.0
            return self.sim.state(), tau
        finally:
            self.lock.release()

    def state_now(self) -> dict[str, float]:
        """The plant state at the current simulation time (``Simulation.state()``), for the 3D scene."""
        with self.lock:
            return self.sim.state()

    def config(self) -> dict[str, Any]:
        """A copy of the resolved configuration in force (JSON-safe)."""
        with self.lock:
            return to_json(self.sim.config)

    def latest_row(self) -> dict[str, float] | None:
        """The newest log row as ``{column: value}`` (None before the first step)."""
        with self.lock:
            if self.sim.k == 0:
                return None
            return dict(zip(Lo.COLUMNS, self.sim.log[-1].tolist(), strict=True))

    def log_snapshot(self) -> tuple[np.ndarray, float]:
        """(the rows in memory, dt in s): every row since the last reset, or the window's
        (``log_window``) when the session is recorded in the run library (all of them:
        ``server.runlib.session_blocks``). The rows never change once written, so the view
        stays valid while the run goes on (streamed exports read it off the lock)."""
        with self.lock:
            return self.sim.log, self.sim.dt

    def past_events(self, limit: int) -> list[dict[str, Any]]:
        """The newest ``limit`` events of the current run that the stream has published, oldest
        first, of every kind (``set``, ``push``, ``control``: start, pause, switches, resets,
        fallen, diverged, re-syncs): what a client that joins late has missed."""
        with self.lock:
            published = self._events_published
            return list(self._events[max(0, published - limit) : published])

    def replay_document(self) -> dict[str, Any]:
        """The run's configuration at its last reset plus every change since (``sim_core.replay``)."""
        with self.lock:
            return self.sim.replay_document()

    # ------------------------------------------------------------------ the run library
    def archive(self, reason: str) -> str | None:
        """Store the current run in the run library as finished with ``reason`` (``reset``,
        ``forked``, ``finished``, ``diverged``) and return its id; None without a library or
        when there is nothing to store (no step yet, already archived). The session's next
        steps (after a reset) are recorded as a new run. Never waits for the disk."""
        with self.lock:
            if self.recorder is None:
                return None
            return self.recorder.archive(reason)

    def run_id(self) -> str | None:
        """The id of the run being recorded (None before its first checkpoint or without a library)."""
        with self.lock:
            return self.recorder.run_id if self.recorder is not None else None

    def _keep(self) -> None:
        """Let the window drop only rows the library has been handed and the clients were sent."""
        if self.recorder is not None:
            self.sim.keep_from = self.recorder.keep_from()

    # ------------------------------------------------------------------ listeners
    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(session_id, message)`` on this session's events; returns a remover."""
        self._own_listeners.append(listener)
        return lambda: self._own_listeners.remove(listener) if listener in self._own_listeners else None

    def _emit(self, message: dict[str, Any]) -> None:
        for listener in (*self._listeners, *self._own_listeners):
            try:
                listener(self.id, message)
            except Exception:
                log.exception("session %s: listener failed", self.id)

    def _event(self, event: dict[str, Any]) -> None:
        self._events.append(event)
        self.tick_state[T.EVENTS] = len(self._events)
        self._emit({"type": "event", "event": event})

    def _room_for_a_change(self) -> None:
        """Refuse a change (409) once the run holds ``max_run_events`` of them: every change since
        the reset stays in memory (replay document, fork), so their number is bounded; a reset
        starts a new count."""
        cap = self.settings.max_run_events
        if len(self.sim.events) >= cap:
            raise SessionError(
                f"session {self.id!r}: this run holds {cap} changes, the most a run keeps "
                "(IWIP_MAX_RUN_EVENTS); reset to continue (the run is kept in the run library)"
            )

    def _control_event(self, changes: dict[str, Any]) -> None:
        self._event({"step": self.sim.k, "t": self.sim.t, "kind": "control", "changes": changes})

    # ------------------------------------------------------------------ changes
    def touch(self) -> None:
        """Note activity (requests and clients keep a session from being reaped)."""
        self.last_active = self._clock()

    def set_params(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Apply validated ``changes`` from the next control step (non-live keys at the next reset).

        Raises :class:`sim_core.ConfigError` (nothing changed) on a value the simulation refuses.
        """
        with self.lock:
            self._room_for_a_change()
            clean = self.sim.set(changes)
            self._event(self.sim.events[-1].to_json())
            self._dirty = True
            live = {k: v for k, v in clean.items() if REGISTRY[k].live}
            pending = {k: v for k, v in clean.items() if not REGISTRY[k].live}
            return {"applied": to_json(live), "pending": to_json(pending), "step": self.sim.k, "t": self.sim.t}

    def push(
        self, force: float | None = None, duration: float | None = None, height: float | None = None
    ) -> dict[str, Any]:
        """Trigger the punctual push at the next control step (force in N, duration in s,
        height above the pivot in m)."""
        with self.lock:
            if self.sim.diverged:
                raise SessionError(f"session {self.id!r} has diverged ({self.reason}); reset it first")
            self._room_for_a_change()
            clean = self.sim.push(force=force, duration=duration, height=height)
            self._event(self.sim.events[-1].to_json())
            return {"step": self.sim.k, "t": self.sim.t, "changes": to_json(clean)}

    def hold_push(self, force: float, height: float | None = None) -> dict[str, Any]:
        """Hold the push by mouse from the next control step: ``force`` N (0: release) at
        ``height`` m above the pivot (``Simulation.hold_push``; ``server/perturb.py``)."""
        with self.lock:
            if self.sim.diverged and force != 0.0:
                raise SessionError(f"session {self.id!r} has diverged ({self.reason}); reset it first")
            if force != 0.0:  # a release always goes through: a held force never sticks
                self._room_for_a_change()
            clean = self.sim.hold_push(force, height)
            self._event(self.sim.events[-1].to_json())
            return {"step": self.sim.k, "t": self.sim.t, "changes": to_json(clean)}

    def control(
        self,
        action: str,
        speed: float | None = None,
        new_sim: Simulation | None = None,
        steps: int | None = None,
        changes: dict[str, Any] | None = None,
        variant: int | None = None,
    ) -> None:
        """Run control: ``action`` start/pause/reset/step, an optional speed factor and an optional
        replacement simulation (new preset or controller: the log restarts; ``variant`` names the
        preset's variant it was built with). All checks come first.

        ``step`` runs in chunks of ``step_chunk_time`` s of wall clock, each under the lock and
        sent to the clients as it is done; any later control request (or the server stopping)
        ends it at its next chunk."""
        n = 0
        with self.lock:
            self._step_token += 1
            token = self._step_token
            fresh = new_sim is not None or action == "reset"
            if action in ("start", "step") and self.sim.diverged and not fresh:
                raise SessionError(f"session {self.id!r} has diverged ({self.reason}); reset it first")
            if new_sim is not None:
                self._flush(force=True)
                self.archive("reset")
                self.sim = new_sim
                self.variant = variant
                self._restarted()
            elif action == "reset":
                self._flush(force=True)
                self.archive("reset")
                self.sim.reset()
                self._restarted()
            if speed is not None:
                self.pacer.anchor(self._clock(), self.sim.k, speed=speed)
            if action == "start":
                self.running = True
                self.note = None
                self._needs_anchor = True
            elif action == "pause":
                self.running = False
            elif action == "step":
                self.running = False
                # windowed: checkpoints free memory as the request goes on, so each chunk is capped instead
                n = self._cap_steps(steps or 1) if self.recorder is None else self._cap_time(steps or 1)
            self._dirty = True
            event = dict(changes or {"action": action})
            if fresh:  # a new run's first event names the speed and variant it starts with (server/restore.py)
                if self.variant is not None:
                    event.setdefault("variant", self.variant)
                if self.pacer.speed != 1.0:
                    event.setdefault("speed", self.pacer.speed)
            self._control_event(event)
        if n > 0:
            step_in_chunks(self, n, token, self.settings.step_chunk_time)

    def step_chunk(self, n: int, token: int) -> int | None:
        """Under the lock: ``n`` control steps (fewer on divergence), their rows sent to the
        clients; None (nothing done) once a later control request superseded ``token`` or
        the server is stopping."""
        with self.lock:
            if token != self._step_token or self.stopping.is_set() or self.sim.diverged:
                return None
            done = 0
            while done < n:
                m = self._cap_steps(n - done)  # windowed: rows the library has not taken yet stay within the limit
                if m == 0:
                    break
                got = self._advance(m, deadline=math.inf)
                done += got
                self._flush()
                if self.recorder is not None:  # capped: hand the rows over now to make room (never waits)
                    self.recorder.checkpoint(self._clock(), force=m < n - done + got)
                if got < m:
                    break  # diverged
            return done

    def pause(self, note: str | None = None) -> None:
        """Pause the session, saying why (shown as its ``reason``)."""
        with self.lock:
            if self.running:
                self.running = False
                self.note = note
                self._dirty = True
                self._control_event({"action": "pause", "reason": note})

    def fail(self, exc: BaseException) -> None:
        """An unexpected error while stepping: pause with the error as the reason."""
        with self.lock:
            self.running = False
            self.note = f"internal error: {exc!r}"
            self._dirty = True

    def adopt_fork(self, forked: Simulation, metrics: RunningMetrics, parent_run: str | None = None) -> None:
        """Continue with ``forked``, a run whose rows before its step ``forked.k`` are this run's
        (``server/timeline.py``); ``metrics`` are those of its rows; ``parent_run``: this run's id
        in the library (archived), whose rows stand for those the fork's window dropped. Clients
        get a ``fork`` message: drop what they hold from ``step`` on, the rows from there follow."""
        with self.lock:
            self._flush(force=True)
            self.sim = forked
            self._restarted(announce=False)
            if self.recorder is not None:
                self.recorder.continue_fork(parent_run)
            self.metrics = metrics
            self._published = forked.k
            self._events.extend(e.to_json() for e in forked.events)
            self.tick_state[T.EVENTS] = len(self._events)
            self._events_published = len(self._events)
            self._control_event({"action": "fork", "step": forked.k, "t": forked.t})
            if self.subscribers:
                msg = dumps(
                    {
                        "type": "fork",
                        "step": forked.k,
                        "t": forked.t,
                        "status": self.status(),
                        "config": to_json(forked.config),
                    }
                )
                for sub in list(self.subscribers):
                    sub.offer(msg)
            self._emit({"type": "fork", "step": forked.k})

    def resume_run(self, run_id: str | None, events: list[dict[str, Any]], metrics: RunningMetrics, note: str) -> None:
        """In a session just made around ``sim`` (``SessionManager.adopt``): continue a run
        re-simulated from the run library (``server/restore.py``), paused with
        ``note``: ``sim`` holds its rows up to its step, ``events`` are its stored events and
        ``metrics`` those of its rows; ``run_id``: the library's run, recorded on from here."""
        with self.lock:
            self.metrics = metrics
            self._published = self.sim.k
            self._events.extend(events)  # (a new list: _restarted)
            self.tick_state[T.EVENTS] = len(self._events)
            self._events_published = len(self._events)
            if self.recorder is not None and run_id is not None:
                self.recorder.resume(run_id, events_saved=len(self._events))
            self.running = False
            self.note = note
            self._control_event({"action": "restore", "reason": note})

    def _restarted(self, announce: bool = True) -> None:
        """Bookkeeping after the log restarted (reset, new simulation)."""
        sim = self.sim
        self.pacer.anchor(self._clock(), sim.k, dt=sim.dt)
        self.metrics = RunningMetrics.for_config(sim.dt, sim.config)
        self.fallen = FallenDetector(self.settings.fallen_angle, self.settings.fallen_hold)
        if sim.k:  # a run that already has rows (a fork): the detector starts from their state
            self.fallen.update(sim.log, sim.log_start)
        self._scheduled: list[Event] = []
        self.tick_state[T.SCHEDULED] = 0.0
        self._published = 0
        self._events: list[dict[str, Any]] = []
        self.tick_state[T.EVENTS] = 0.0
        self._events_published = 0
        self._needs_anchor = True
        self._cost = None
        self._room_until = -1
        self._dirty = True
        self.note = None
        self.lag = 0.0
        if self.recorder is not None:
            sim.window_rows = window_rows(self.settings, sim.dt)
            self.recorder.started()
        else:
            sim.window_rows = None
        if not announce:
            return
        if self.subscribers:
            msg = dumps({"type": "reset", "status": self.status(), "config": to_json(sim.config)})
            for sub in list(self.subscribers):
                sub.offer(msg)
        self._emit({"type": "reset"})

    # ------------------------------------------------------------------ the loop
    def _room(self) -> tuple[int, str]:
        """(control steps the session may still take now, which limit bounds them): the log
        budget (rows in memory, ``server/budget.py``) and ``max_run_time`` if set."""
        sim, settings = self.sim, self.settings
        windowed = self.recorder is not None
        key = (sim.dt, windowed, settings.session_log_budget, settings.log_window, settings.max_run_time)
        if key != self._limits_key:  # the same every tick but for a new dt or new settings
            self._limits_key = key
            self._limits = (*row_cap(settings, sim.dt, windowed), time_limit(settings, sim.dt))
        limit, which, by_time = self._limits
        sim.max_rows = limit
        self._keep()
        k = sim.k
        held = k - min(sim.keep_from, k) if windowed else k
        room = max(0, limit - held)
        if by_time is not None and by_time - k < room:
            room, which = max(0, by_time - k), "time"
        return room, which

    def _cap_steps(self, n: int) -> int:
        """``n`` limited by :meth:`_room`; pauses the session at the limit, saying which."""
        room, which = self._room()
        if n > room and self.recorder is not None:  # hand the rows over first (never waits)
            self.recorder.checkpoint(self._clock(), force=True)
            room, which = self._room()
        if room == 0 and n > 0:
            self.running = False
            self.note = limit_note(self.settings, self._limits[0], which)
            self._dirty = True
        return min(n, room)

    def _cap_time(self, n: int) -> int:
        """``n`` limited by ``max_run_time`` only (if set)."""
        by_time = time_limit(self.settings, self.sim.dt)
        return n if by_time is None else max(0, min(n, by_time - self.sim.k))

    def _advance(self, n: int, deadline: float) -> int:
        """Step up to ``n`` whole control steps, stopping early at wall time ``deadline``."""
        done = 0
        sim = self.sim
        while done < n and not sim.diverged:
            left = n - done
            if self._scheduled:  # an imported run's changes, each at its own step
                due = self._scheduled[0].step - sim.k
                if due <= 0:
                    self._apply_scheduled()
                    continue
                left = min(left, due)
            if self._cost is None:
                chunk = min(left, 16)
            else:
                room = deadline - self._clock()
                chunk = left if room == math.inf else max(1, min(left, int(room / self._cost)))
            t0 = self._clock()
            rows = sim.step(chunk)
            elapsed = self._clock() - t0
            m = rows.shape[0]
            if m:
                self.note_cost(max(elapsed / m, 1e-9))
                self.metrics.update(rows)
                self._announce_falls(self.fallen.update(rows, sim.k - m))
            done += m
            if m < chunk or self._clock() >= deadline:
                break
        if sim.diverged:
            self._diverged()
        return done

    def _diverged(self) -> None:
        """The run just diverged: pause, say so, send the last rows, archive the run."""
        sim = self.sim
        self._replan()
        self.running = False
        self._dirty = True
        self._control_event({"state": "diverged", "reason": sim.diverged_reason})
        self._emit({"type": "diverged", "reason": sim.diverged_reason, "t": sim.diverged_t})
        self._flush(force=True)
        self.archive("diverged")

    def schedule(self, events: list[Event]) -> None:
        """Apply ``events`` (``set``/``push``, steps >= the current one) as the run reaches
        their steps, exactly as :func:`sim_core.simulation.replay` does; a reset drops them."""
        with self.lock:
            self._scheduled = sorted(events, key=lambda e: e.step)
            self.tick_state[T.SCHEDULED] = len(self._scheduled)

    def _apply_scheduled(self) -> None:
        sim = self.sim
        while self._scheduled and self._scheduled[0].step <= sim.k:
            ev = self._scheduled.pop(0)
            self.tick_state[T.SCHEDULED] = len(self._scheduled)
            sim.set(ev.changes, kind=ev.kind)
            self._event(sim.events[-1].to_json())
            self._dirty = True

    def _replan(self) -> None:
        """What the frames' plan holds (clients, state, reason, falls) changed: it is made again
        before the next frame (``server/frames.py``)."""
        self.tick_state[T.PLAN] += 1.0

    def _announce_falls(self, transitions: list[Transition]) -> None:
        """Each change of the fallen detector's state is a ``control`` event and a message."""
        if transitions:
            self._replan()
        for tr in transitions:
            state = "fallen" if tr.fallen else "recovered"
            changes = {"state": state, "reason": self.fallen.describe()}
            self._event({"step": tr.step, "t": tr.t, "kind": "control", "changes": changes})
            self._emit({"type": state, "t": tr.t})
            self._dirty = True

    def tick(self, budget: float, jitter: float = 0.0, tick_period: float = 1 / 60) -> None:
        """One pass of the loop: step what the wall clock says is due (within ``budget`` s of
        compute), re-sync if more than ``resync_threshold`` s of wall clock behind, and flush a
        batch to the clients when one is due. Skipped if a request holds the lock. (Most ticks
        of a running session take the lockstep path instead: ``server/lockstep.py``.)"""
        if not self.lock.acquire(blocking=False):
            return
        try:
            now = self._clock()
            if self.running:
                pacer = self.pacer
                k = self.sim.k
                if self._needs_anchor:
                    pacer.anchor(now - tick_period, k)
                    self._needs_anchor = False
                threshold = self.settings.resync_threshold  # wall s
                if pacer.overdue(now, k, threshold, allowance=tick_period):  # held up: skip, don't race
                    skipped = pacer.resync(now - tick_period, k)
                    self._control_event({"resync": skipped})
                n = self._cap_steps(pacer.due(now) - k)
                if n > 0:
                    self._advance(n, deadline=now + budget)
                self._paced(self._clock(), jitter)
            else:
                self.lag = 0.0
            self._publish(now, tick_period)
        finally:
            self.lock.release()

    def plan_room(self, n: int) -> bool:
        """Under the lock: room in the log for the ``n`` steps the lockstep's call found due past
        the room last reserved (``tick_state``'s ``ROOM_UNTIL``): the limits rechecked (they only
        loosen as the run goes, rows handed over), about ``LOCKSTEP_AHEAD`` s of rows reserved
        at once; False when there is not room for ``n`` (the tick then takes :meth:`tick`)."""
        sim = self.sim
        k = sim.k
        room = self._room()[0]  # (and the rows the window may drop: _keep)
        if room < n:
            return False
        sim.reserve(min(room, max(n, round(LOCKSTEP_AHEAD / sim.dt))))
        self._room_until = min(k + room, sim.log_start + sim.log_capacity)
        return True

    def finish_lockstep(
        self,
        now: float,
        done_at: float,
        jitter: float,
        tick_period: float,
        *,
        steps: int,
        status: int,
        per_step: float,
        flips: np.ndarray,
    ) -> None:
        """After the compiled call ran ``steps`` of the planned steps (``status``: the kernel's,
        ``per_step``: its wall time per step, s; ``flips``: the rows where the fallen state
        flipped), folded into the metrics and the detector: account for them, pace
        (``done_at``: wall time after the call, s) and publish."""
        sim = self.sim
        if steps or status:
            k0 = sim.k
            rows = sim.commit_steps(steps, status)
            self.note_cost(per_step)
            if flips.shape[0]:
                self._announce_falls(self.fallen.flipped(rows, k0, flips))
            if sim.diverged:
                self._diverged()
        self._paced(done_at, jitter)
        self._publish(now, tick_period)

    def note_cost(self, per_step: float) -> None:
        """Fold a measured wall time per control step (s) into the stepping cost estimate."""
        cost = self._cost
        self._cost = per_step if cost is None else 0.7 * cost + 0.3 * per_step

    def _paced(self, done: float, jitter: float) -> None:
        """After stepping, at wall time ``done``: the lag, a re-sync if the run cannot keep up, the RTF's record."""
        pacer = self.pacer
        k = self.sim.k
        self.lag = lag = pacer.lag(done, k)
        self.jitter = jitter
        if self.running and lag > self.settings.resync_threshold:  # cannot keep up (Pacer.overdue, no allowance)
            skipped = pacer.resync(done, k)
            self._control_event({"resync": skipped})
        pacer.record(done, k)

    def _publish(self, now: float, tick_period: float) -> None:
        """The run library's checkpoint, and a batch to the clients when one is due
        (``server.tickstate.flush_due``: on a fixed schedule, a heartbeat while nothing changes).
        (The lockstep's call applies the same two rules: ``server/lockstep.py``.)"""
        self._checkpoint(now)
        if flush_due(self.tick_state, now, self.sim.k, tick_period, 1.0 / self.settings.stream_hz, HEARTBEAT):
            self._flush(force=True)

    def _checkpoint(self, now: float, mirror: bool = False) -> None:
        """The run library's checkpoint if due at wall time ``now`` (s), its schedule mirrored
        when it was taken or ``mirror`` (the lockstep's call found the mirror due: a checkpoint
        taken elsewhere, ``_cap_steps`` or a step request, left it early)."""
        if self.recorder is not None and (self.recorder.checkpoint(now) or mirror):
            self._mirror_recorder()

    def _mirror_recorder(self) -> None:
        """Copy the recorder's checkpoint schedule into ``tick_state`` (``server/tickstate.py``)."""
        state = self.tick_state
        if self.recorder is None:
            state[T.RECORDED] = 0.0
            return
        state[T.RECORDED] = 1.0
        state[T.CK_LAST], state[T.CK_INTERVAL], state[T.CK_SAVED], state[T.CK_HALF], state[T.CK_BACKOFF] = (
            self.recorder.schedule()
        )

    def _flush(self, force: bool = False) -> None:
        """Send the rows and events not yet sent as one batch to every client, encoded for their views."""
        k = self.sim.k
        events = self._events[self._events_published :]
        if not force and k == self._published and not events:
            return
        subscribers = self.subscribers
        if subscribers:  # no client: no batch
            sim = self.sim
            batch = Batch(self._published, sim.log_rows(self._published, k), events, self.status_snapshot(), sim.dt)
            for sub in list(subscribers):
                batch.encode(sub.view)  # encoded here (the loop's or a step request's thread), once per codec
                sub.offer(batch)
        self._published = k
        self._events_published = len(self._events)
        self._dirty = False

    # ------------------------------------------------------------------ clients
    def subscribe(
        self, loop: asyncio.AbstractEventLoop, history: bool, view: StreamView = FULL_VIEW
    ) -> tuple[Subscriber, str, History | None]:
        """Register a stream client: its queue, its hello frame and (if asked) the past rows."""
        with self.lock:
            sub = Subscriber(self.settings.client_queue, loop, view=view, clock=self._clock)
            self.subscribers.add(sub)
            self._replan()
            self.touch()
            self._dirty = True
            snapshot = self.status_snapshot()
            hello = dumps(
                {
                    "type": "hello",
                    "session": self.id,
                    "first_step": self._published,
                    "columns": list(Lo.COLUMNS),
                    "dt": self.sim.dt,
                    "status": snapshot.to_dict(),
                    "config": to_json(self.sim.config),
                    **view.hello_fields(),
                    "status_block": status_block_fields(),
                }
            )
            past: History | None = None
            if history:
                first = max(self.sim.log_start, self._published - self.settings.history_rows)
                past = History(
                    first,
                    self.sim.log_rows(first, self._published),
                    list(self._events[: self._events_published]),
                    snapshot,
                    dt=self.sim.dt,
                )
            return sub, hello, past

    def unsubscribe(self, sub: Subscriber) -> None:
        """Forget a client (a stalled one was last active when it stopped reading)."""
        with self.lock:
            self.subscribers.discard(sub)
            self._replan()
            if sub.stalled_for() > 0:
                self.last_active = max(self.last_active, sub.last_progress)
            else:
                self.touch()
            self._dirty = True

    def has_live_client(self) -> bool:
        """True if a stream client is reading (stalled ones do not count: ``stalled_client_timeout``)."""
        timeout = self.settings.stalled_client_timeout
        return any(sub.stalled_for() < timeout for sub in list(self.subscribers))

    def close(self, reason: str, code: int = WS_GONE, keep_run: bool = False) -> None:
        """Close every client's stream (the session is going away) and archive its run, or
        with ``keep_run`` hand every row and event to the run library and leave the run
        recording, for the next lab process to restore (``server/restore.py``)."""
        with self.lock:
            self._flush(force=True)
            msg = dumps({"type": "closed", "reason": reason})
            for sub in list(self.subscribers):
                sub.offer(Close(code, reason, msg))
            self.subscribers.clear()
            self._replan()
            if not keep_run:
                self.archive("finished")
            elif self.recorder is not None:
                self.recorder.checkpoint(self._clock(), force=True, final=True)
            self._emit({"type": "deleted", "reason": reason})
