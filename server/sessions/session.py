"""A session: one simulation run in real time, its log, its events and its stream clients.

Every change reaches the simulation through this one door, under the session's lock, so it
takes effect at a control-step boundary: the loop's :meth:`Session.tick` holds the same lock
while it steps. The loop only ever *tries* the lock, and a long step request takes it one
chunk of bounded wall time at a time (``server/sessions/chunked.py``), sending each chunk's rows to
the clients itself, so it never stalls the loop, the other sessions or this one's clients.

The class is put together from three parts, one module each: the loop path
(``server/realtime/session_loop.py``), the changes (``server/sessions/changes.py``) and the stream
clients (``server/sessions/clients.py``); what a session reads out, its events, listeners and
the bookkeeping of a new run are here.

Times: ``t`` is simulation time (s); ``lag`` and ``jitter`` are wall-clock seconds.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from server.realtime import tickstate as T
from server.realtime.pacing import Pacer
from server.realtime.session_lock import Gate, SessionLock
from server.realtime.session_loop import HEARTBEAT, LOCKSTEP_AHEAD, SessionLoop
from server.realtime.tickstate import BoolEntry, Entry, IntEntry, OptionalEntry, Replaced, Replans, new_state
from server.sessions.budget import window_rows
from server.sessions.changes import SessionChanges
from server.sessions.clients import WS_GONE, History, SessionClients
from server.sessions.fallen import FallenDetector
from server.sessions.live_metrics import RunningMetrics
from server.sessions.scenario import scenario_info
from server.settings import Settings
from server.streaming.queue import Subscriber, dumps
from server.streaming.status import N_STATUS, StatusSnapshot, session_block
from sim_core import Simulation
from sim_core.config.values import to_json
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import Event

if TYPE_CHECKING:
    from server.runs.recorder import RunStore, SessionRecorder

__all__ = [  # (the re-exported ones live in session_clients.py and session_loop.py)
    "HEARTBEAT",
    "LOCKSTEP_AHEAD",
    "WS_GONE",
    "History",
    "Listener",
    "Session",
]

log = logging.getLogger("iwip.server")

Listener = Callable[[str, dict[str, Any]], None]
"""``listener(session_id, message)``: called on the thread that made the change; must not block."""


class Session(SessionLoop, SessionChanges, SessionClients):
    """One simulation run paced against the wall clock (see the module docstring): its loop
    path is :class:`server.realtime.session_loop.SessionLoop`'s, its changes
    :class:`server.sessions.changes.SessionChanges`', its clients
    :class:`server.sessions.clients.SessionClients`'; what it reads and its bookkeeping are here."""

    # the loop's numbers, kept in tick_state for the lockstep's call (server/realtime/tickstate.py)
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
    else:  # (replacing one renews the lockstep's slot, setting the note its frames' plan: server/realtime/tickstate.py)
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
        gate: Gate | None = None,
    ) -> None:
        self.tick_state = (
            new_state()
        )  # (server/realtime/tickstate.py; never replaced: the lockstep's table points at it)
        self.id = session_id
        self.owner: str | None = None  # the browser identity that created it (server/auth/privacy.py); None: public
        self.members: frozenset[str] = frozenset()  # the browsers that joined it by its share link (privacy.py)
        self.share_key: str | None = None  # that link's key (privacy.py; a secret: only its run's record keeps it)
        self.settings = settings
        self.sim = sim
        # reentrant; the loop holds its worker's ``gate`` for a tick instead (server/realtime/session_lock.py)
        self.lock = SessionLock(self.tick_state, T.BUSY, Gate() if gate is None else gate)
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
        self.recorder: SessionRecorder | None = None  # records its runs in the run library (server/runs/recorder.py)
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
        """The status now, without building its dict (``server/streaming/status.py``); the caller holds the lock."""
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
        ``server.runs.recorder.session_blocks``). The rows never change once written, so the view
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

    def _control_event(self, changes: dict[str, Any]) -> None:
        self._event({"step": self.sim.k, "t": self.sim.t, "kind": "control", "changes": changes})

    # ------------------------------------------------------------------ activity, a new run
    def touch(self) -> None:
        """Note activity (requests and clients keep a session from being reaped)."""
        self.last_active = self._clock()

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
