"""A session: one simulation run in real time, its log, its events and its stream clients.

Every change reaches the simulation through this one door, under the session's lock (a
``threading.RLock``), so it takes effect at a control-step boundary: the loop's
:meth:`Session.tick` holds the same lock while it steps. The loop only ever *tries* the lock,
and a long step request takes it one chunk of bounded wall time at a time
(``server/sessions/chunked.py``), sending each chunk's rows to the clients itself, so it never
stalls the loop, the other sessions or this one's clients.

A session is its state and writers (:class:`server.sessions.core.SessionCore`: the run, the
lock, the numbers, events, the one status writer and the one batch writer) plus the parts it
owns, each a small class given that core: :attr:`Session.loop` (``server/realtime/session_loop.py``:
stepping, pacing, publishing), :attr:`Session.changes` (``server/sessions/changes.py``: run
control, parameters, pushes, forks) and :attr:`Session.clients` (``server/sessions/clients.py``:
the stream's subscribers). What a session reads out and the bookkeeping of a new run are here.

Times: ``t`` is simulation time (s); ``lag`` and ``jitter`` are wall-clock seconds.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from server.realtime.session_loop import HEARTBEAT, SessionLoop
from server.sessions.budget import window_rows
from server.sessions.changes import SessionChanges
from server.sessions.clients import History, SessionClients
from server.sessions.core import SessionCore
from server.sessions.fallen import FallenDetector
from server.sessions.live_metrics import RunningMetrics
from server.sessions.notices import Listener, Restarted
from server.sessions.scenario import scenario_info
from server.settings import Settings
from server.streaming.messages import WS_GONE, Reset
from server.streaming.queue import FULL_VIEW, Subscriber
from server.streaming.view import StreamView
from sim_core import Simulation
from sim_core.config.values import to_json
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import Event

if TYPE_CHECKING:
    from server.runs.recorder import RunStore

__all__ = ["HEARTBEAT", "WS_GONE", "History", "Listener", "Session"]


class Session(SessionCore):
    """One simulation run paced against the wall clock (see the module docstring)."""

    def __init__(
        self,
        session_id: str,
        sim: Simulation,
        settings: Settings,
        listeners: list[Listener] | None = None,
        clock: Callable[[], float] = time.monotonic,
        runs: RunStore | None = None,
    ) -> None:
        super().__init__(session_id, sim, settings, listeners, clock)
        self.loop = SessionLoop(self)
        self.changes = SessionChanges(self, self.loop, self._restarted)
        self.clients = SessionClients(self)
        self._restarted(announce=False)
        if runs is not None:
            self.recorder = runs.recorder(self)
            self._restarted(announce=False)

    # ------------------------------------------------------------------ the parts' doors
    def tick(self, budget: float, jitter: float = 0.0, tick_period: float = 1 / 60) -> None:
        """One pass of the loop for this session (:meth:`SessionLoop.tick`; budget s of compute)."""
        self.loop.tick(budget, jitter, tick_period)

    def set_params(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Apply validated ``changes`` from the next control step (:meth:`SessionChanges.set_params`)."""
        return self.changes.set_params(changes)

    def push(
        self, force: float | None = None, duration: float | None = None, height: float | None = None
    ) -> dict[str, Any]:
        """The punctual push at the next control step (N, s, m: :meth:`SessionChanges.push`)."""
        return self.changes.push(force, duration, height)

    def hold_push(self, force: float, height: float | None = None) -> dict[str, Any]:
        """Hold the push by mouse (N, m: :meth:`SessionChanges.hold_push`)."""
        return self.changes.hold_push(force, height)

    def control(
        self,
        action: str,
        speed: float | None = None,
        new_sim: Simulation | None = None,
        steps: int | None = None,
        changes: dict[str, Any] | None = None,
        variant: int | None = None,
    ) -> None:
        """Run control: start, pause, reset, step (:meth:`SessionChanges.control`)."""
        self.changes.control(action, speed, new_sim, steps, changes, variant)

    def pause(self, note: str | None = None) -> None:
        """Pause the session, saying why (:meth:`SessionChanges.pause`)."""
        self.changes.pause(note)

    def fail(self, exc: BaseException) -> None:
        """An unexpected error while stepping: pause with the error as the reason."""
        self.changes.fail(exc)

    def adopt_fork(self, forked: Simulation, metrics: RunningMetrics, parent_run: str | None = None) -> None:
        """Continue with ``forked`` (:meth:`SessionChanges.adopt_fork`)."""
        self.changes.adopt_fork(forked, metrics, parent_run)

    def resume_run(self, run_id: str | None, events: list[dict[str, Any]], metrics: RunningMetrics, note: str) -> None:
        """Continue a run restored from the run library (:meth:`SessionChanges.resume_run`)."""
        self.changes.resume_run(run_id, events, metrics, note)

    def schedule(self, events: list[Event]) -> None:
        """Apply ``events`` as the run reaches their steps (:meth:`SessionChanges.schedule`)."""
        self.changes.schedule(events)

    def subscribe(
        self, loop: asyncio.AbstractEventLoop, history: bool, view: StreamView = FULL_VIEW, owner: str | None = None
    ) -> tuple[Subscriber, str, History | None]:
        """Register a stream client of the browser ``owner`` (:meth:`SessionClients.subscribe`)."""
        return self.clients.subscribe(loop, history, view, owner)

    def unsubscribe(self, sub: Subscriber) -> None:
        """Forget a client (:meth:`SessionClients.unsubscribe`)."""
        self.clients.unsubscribe(sub)

    def has_live_client(self) -> bool:
        """True if a stream client is reading (:meth:`SessionClients.has_live_client`)."""
        return self.clients.has_live_client()

    def close_others(self, keep: frozenset[str], reason: str) -> int:
        """Close the streams and 3D views of every browser not in ``keep`` (:meth:`SessionClients.close_others`)."""
        return self.clients.close_others(keep, reason)

    def close(self, reason: str, code: int = WS_GONE, keep_run: bool = False) -> None:
        """Close every client's stream and archive the run, or keep it (:meth:`SessionClients.close`)."""
        self.clients.close(reason, code, keep_run)

    # ------------------------------------------------------------------ read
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
            published = self.events_sent
            return list(self.run_events[max(0, published - limit) : published])

    def replay_document(self) -> dict[str, Any]:
        """The run's configuration at its last reset plus every change since (``sim_core.replay``)."""
        with self.lock:
            return self.sim.replay_document()

    def run_id(self) -> str | None:
        """The id of the run being recorded (None before its first checkpoint or without a library)."""
        with self.lock:
            return self.recorder.run_id if self.recorder is not None else None

    # ------------------------------------------------------------------ a new run
    def _restarted(self, announce: bool = True) -> None:
        """Bookkeeping after the log restarted (reset, new simulation)."""
        sim = self.sim
        self.pacer.anchor(self.clock(), sim.k, dt=sim.dt)
        self.metrics = RunningMetrics.for_config(sim.dt, sim.config)
        self.fallen = FallenDetector(self.settings.fallen_angle, self.settings.fallen_hold)
        if sim.k:  # a run that already has rows (a fork): the detector starts from their state
            self.fallen.update(sim.log, sim.log_start)
        self.scheduled = []
        self.rows_sent = 0
        self.run_events = []
        self.events_sent = 0
        self.loop.restarted()
        self.dirty = True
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
            self.offer_all(Reset(self.status(), to_json(sim.config)).to_json())
        self.notify(Restarted())
