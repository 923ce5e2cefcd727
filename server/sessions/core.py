"""What a session is made of, shared by its parts: the run, its lock, its numbers, its events, its
clients, and the three things every part does with them (write an event, write the status,
send a batch).

:class:`server.sessions.session.Session` is this core plus its parts, each a small class
given the core: the loop's (``server/realtime/session_loop.py``), the changes'
(``server/sessions/changes.py``) and the clients' (``server/sessions/clients.py``). The
status (:meth:`SessionCore.status_snapshot`) and the batches to the clients
(:meth:`SessionCore.flush`) have one writer each, here.

Times: ``lag`` and ``jitter`` are wall-clock seconds; steps are control steps.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from server.realtime.pacing import Pacer
from server.sessions.fallen import FallenDetector
from server.sessions.live_metrics import RunningMetrics
from server.sessions.notices import EventNotice, Listener, Notice
from server.settings import Settings
from server.streaming.queue import Batch, Subscriber
from server.streaming.status import N_STATUS, StatusSnapshot, session_block
from sim_core import Simulation
from sim_core.engine.simulation import Event

if TYPE_CHECKING:
    from server.runs.recorder import SessionRecorder

log = logging.getLogger("iwip.server")


class SessionCore:
    """A session's state (plain attributes) and its event, status and batch writers."""

    def __init__(
        self,
        session_id: str,
        sim: Simulation,
        settings: Settings,
        listeners: list[Listener] | None,
        clock: Callable[[], float],
    ) -> None:
        self.id = session_id
        self.owner: str | None = None  # the browser identity that created it (server/auth/privacy.py); None: public
        self.members: frozenset[str] = frozenset()  # the browsers that joined it by its share link (privacy.py)
        self.share_key: str | None = None  # that link's key (privacy.py; a secret: only its run's record keeps it)
        self.settings = settings
        self.sim = sim
        # reentrant; the loop only tries it, so a request holding it never stalls the loop
        self.lock = threading.RLock()
        self.running = False  # runs on its own (paced by the loop)
        self.note: str | None = None  # why the session paused itself (other than divergence)
        self.lag = 0.0  # s of wall clock the run trails its schedule (after the last tick)
        self.jitter = 0.0  # s the last tick started late
        self.created = time.time()  # wall time of creation, s since the epoch
        self.subscribers: set[Subscriber] = set()
        self.clock = clock
        self._listeners = listeners if listeners is not None else []
        self._own_listeners: list[Listener] = []
        self.pacer = Pacer(sim.dt)
        self.last_active = clock()
        self.stopping = threading.Event()  # set when the server stops: long requests end early
        self.variant: int | None = None  # the preset's variant the run was built with (0-based)
        self.recorder: SessionRecorder | None = None  # records its runs in the run library (server/runs/recorder.py)
        self.metrics = RunningMetrics.for_config(sim.dt, sim.config)
        self.fallen = FallenDetector(settings.fallen_angle, settings.fallen_hold)
        self.run_events: list[dict[str, Any]] = []  # the current run's events, oldest first
        self.events_sent = 0  # of _events, those sent to the clients
        self.scheduled: list[Event] = []  # an imported run's changes waiting for their steps
        self.rows_sent = 0  # the first step not sent to the clients yet
        self.dirty = True  # the clients get a batch even without new rows

    # ------------------------------------------------------------------ read
    @property
    def state(self) -> str:
        """``running``, ``paused`` or ``diverged``."""
        if self.sim.diverged:
            return "diverged"
        return "running" if self.running else "paused"

    @property
    def reason(self) -> str | None:
        """Why the session is not running on its own (the divergence or another pause reason) and
        what is wrong with its recording (``SessionRecorder.problem``: the run library's writes
        fail, it lost rows), that first."""
        if self.sim.diverged:
            return self.sim.diverged_reason
        problem = self.recorder.problem() if self.recorder is not None else None
        if problem is None or self.note is None:
            return problem or self.note
        return f"{problem} (and paused: {self.note})"

    def status(self) -> dict[str, Any]:
        """The stream's Status object (``docs/api.md``): :meth:`status_snapshot`'s."""
        with self.lock:
            return self.status_snapshot().to_dict()

    def status_snapshot(self) -> StatusSnapshot:
        """The status now (the one status writer: ``server/streaming/status.py``); the caller holds the lock."""
        sim = self.sim
        fallen = self.fallen
        diverged_t = sim.diverged_t
        fallen_t = fallen.fallen_t
        pacer = self.pacer
        block = np.empty(N_STATUS)
        session_block(
            block,
            self.metrics.state,
            sim.k,
            sim.dt,
            pacer.speed,
            pacer.rtf() if self.running else 0.0,
            pacer.resyncs,
            self.lag,
            self.jitter,
            self.running,
            math.nan if diverged_t is None else diverged_t,
            fallen.fallen,
            math.nan if fallen_t is None else fallen_t,
            len(self.subscribers),
            self.metrics.dwell_n,
        )
        return StatusSnapshot(block, self.state, self.reason)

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

    def keep_for_library(self) -> None:
        """Let the window drop only rows the library has been handed and the clients were sent."""
        if self.recorder is not None:
            self.sim.keep_from = self.recorder.keep_from()

    # ------------------------------------------------------------------ events, listeners
    def touch(self) -> None:
        """Note activity (requests and clients keep a session from being reaped)."""
        self.last_active = self.clock()

    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(session_id, message)`` on this session's events; returns a remover."""
        self._own_listeners.append(listener)
        return lambda: self._own_listeners.remove(listener) if listener in self._own_listeners else None

    def notify(self, notice: Notice) -> None:
        """Tell every listener (the manager's and this session's) ``notice``; a failing listener is logged."""
        for listener in (*self._listeners, *self._own_listeners):
            try:
                listener(self.id, notice)
            except Exception:
                log.exception("session %s: listener failed", self.id)

    def add_event(self, event: dict[str, Any]) -> None:
        self.run_events.append(event)
        self.notify(EventNotice(event))

    def add_control_event(self, changes: dict[str, Any]) -> None:
        self.add_event({"step": self.sim.k, "t": self.sim.t, "kind": "control", "changes": changes})

    # ------------------------------------------------------------------ the stream
    def offer_all(self, message: Any) -> None:
        """Queue ``message`` (a text frame, a :class:`Batch` or a close) for every client."""
        for sub in list(self.subscribers):
            sub.offer(message)

    def flush(self, force: bool = False) -> None:
        """Send the rows and events not yet sent as one batch to every client, encoded for
        their views (the one frame writer: ``server/streaming/codec.py``); ``force``: even
        without news (the status)."""
        k = self.sim.k
        events = self.run_events[self.events_sent :]
        if not force and k == self.rows_sent and not events:
            return
        if self.subscribers:  # no client: no batch
            sim = self.sim
            batch = Batch(self.rows_sent, sim.log_rows(self.rows_sent, k), events, self.status_snapshot(), sim.dt)
            for sub in list(self.subscribers):
                batch.encode(sub.view)  # encoded here (the loop's or a step request's thread), once per codec
                sub.offer(batch)
        self.rows_sent = k
        self.events_sent = len(self.run_events)
        self.dirty = False

    def has_news(self) -> bool:
        """True when the clients have not been sent something: rows, events or a change."""
        return self.dirty or len(self.run_events) > self.events_sent or self.sim.k > self.rows_sent
