"""The session manager: creates, finds, reaps and deletes sessions (the loop that ticks them: ``server/realtime/schedule.py``).

Interface for the 3D scene and other in-process consumers (``server/view3d/scene.py``)
------------------------------------------------------------------------------
- ``manager.get(session_id) -> Session`` (raises :class:`~server.sessions.errors.UnknownSessionError`),
  ``manager.find(session_id) -> Session | None``, ``manager.ids() -> list[str]``.
- ``session.state_now() -> dict``: the plant state at the current simulation time,
  ``{"t", "theta1", "theta1_dot", "theta2", "theta2_dot"}`` (s, rad, rad/s) from
  ``Simulation.state()``; ``session.latest_row()``: the newest log row by column name
  (``tau``, ``push_force``...); ``session.config()``: the resolved configuration (JSON-safe).
- ``manager.add_listener(fn) -> remove``: ``fn(session_id, notice)`` for every session,
  ``session.add_listener(fn) -> remove`` for one; the notices (created, deleted, revoked, an
  event, restarted, diverged, fell or recovered, forked) are the dataclasses of
  ``server/sessions/notices.py``. Listeners run on the thread that made the change while the
  session's lock is held: they must be quick and must not block.
All these methods are thread-safe.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

from server.ids import new_session_id
from server.runs.recorder import RunStore
from server.sessions import budget
from server.sessions.errors import OwnerSessionLimitError, SessionError, SessionLimitError, UnknownSessionError
from server.sessions.notices import Created, Listener
from server.sessions.scenario import build_simulation
from server.sessions.session import Session
from server.settings import Settings
from sim_core import Simulation

__all__ = ["DEFAULT_ID", "SessionManager", "build_simulation"]

DEFAULT_ID = "default"


class SessionManager:
    """Every session of the server and the loop that paces them (see the module docstring)."""

    def __init__(
        self, settings: Settings, clock: Callable[[], float] = time.monotonic, runs: RunStore | None = None
    ) -> None:
        self.settings = settings
        self._clock = clock
        self.runs = runs  # the run library (server/runs/recorder.py); None: runs are not recorded
        self._sessions: dict[str, Session] = {}
        self._lock = threading.RLock()
        self._listeners: list[Listener] = []
        if settings.default_session:  # in a lab of several processes, only the home worker's (server/workers.py)
            self.create(DEFAULT_ID, start=settings.default_autostart)

    # ------------------------------------------------------------------ sessions
    def create(
        self,
        session_id: str | None = None,
        preset: str | None = None,
        controller: str | None = None,
        params: dict[str, Any] | None = None,
        start: bool = False,
        speed: float = 1.0,
        reading: str | None = None,
        owner: str | None = None,
    ) -> Session:
        """A new session (paused at t = 0 unless ``start``), created by the browser ``owner``
        (None: in-process, no quota); raises SessionLimitError, OwnerSessionLimitError
        (``max_sessions_per_owner`` of ``owner``'s exist), SessionError, ConfigError."""
        sim = build_simulation(preset or self.settings.default_preset, controller, params, reading)
        with self._lock:
            if len(self._sessions) >= self.settings.max_sessions:
                raise SessionLimitError(self.settings.max_sessions)
            if owner is not None and self.owned_by(owner) >= self.settings.max_sessions_per_owner:
                raise OwnerSessionLimitError(self.settings.max_sessions_per_owner)
            budget.check_reservation(
                self.settings, self._sessions.values(), sim.dt, "a new session", windowed=self.runs is not None
            )
            if session_id is None:
                session_id = new_session_id(self.settings.worker_id)  # 128 bits: not guessable (server/auth/privacy.py)
                while session_id in self._sessions:
                    session_id = new_session_id(self.settings.worker_id)
            elif session_id in self._sessions:
                raise SessionError(f"session {session_id!r} already exists")
            session = Session(session_id, sim, self.settings, self._listeners, self._clock, runs=self.runs)
            session.pacer.speed = speed
            session.running = start
            session.owner = owner  # counted by owned_by from now on (the grant follows: Access.claim)
            self._sessions[session_id] = session
        session.notify(Created())
        return session

    def adopt(self, session_id: str, sim: Simulation, setup: Callable[[Session], None]) -> Session:
        """A session ``session_id`` holding ``sim`` (a restored run: ``server/runs/restore.py``),
        prepared by ``setup`` before the loop or a request can see it; it replaces a ``default``
        session that has not stepped yet. Raises SessionLimitError, SessionError (409)."""
        with self._lock:
            old = self._sessions.get(session_id)
            fresh_default = old is not None and session_id == DEFAULT_ID and old.sim.k == 0 and not old.subscribers
            if old is not None and not fresh_default:
                raise SessionError(f"session {session_id!r} already exists")
            others = [s for s in self._sessions.values() if s is not old]
            if len(others) >= self.settings.max_sessions:
                raise SessionLimitError(self.settings.max_sessions)
            budget.check_reservation(
                self.settings, others, sim.dt, "a restored session", windowed=self.runs is not None
            )
            session = Session(session_id, sim, self.settings, self._listeners, self._clock, runs=self.runs)
            setup(session)
            self._sessions[session_id] = session
        session.notify(Created())
        return session

    def owned_by(self, owner: str) -> int:
        """How many existing sessions the browser ``owner`` created (``default`` is nobody's)."""
        with self._lock:
            return sum(1 for s in self._sessions.values() if s.owner == owner and s.id != DEFAULT_ID)

    def get(self, session_id: str) -> Session:
        """The session ``session_id``; raises :class:`UnknownSessionError`."""
        session = self._sessions.get(session_id)
        if session is None:
            raise UnknownSessionError(session_id)
        return session

    def find(self, session_id: str) -> Session | None:
        """The session ``session_id`` or None."""
        return self._sessions.get(session_id)

    def ids(self) -> list[str]:
        """Ids of every session, oldest first."""
        with self._lock:
            return list(self._sessions)

    def sessions(self) -> list[Session]:
        """Every session, oldest first."""
        with self._lock:
            return list(self._sessions.values())

    def delete(self, session_id: str, reason: str = "session deleted") -> None:
        """Delete a session and close its streams; the ``default`` session cannot be deleted."""
        if session_id == DEFAULT_ID:
            raise SessionError("the default session cannot be deleted (reset it instead)")
        with self._lock:
            session = self._sessions.pop(session_id, None)
        if session is None:
            raise UnknownSessionError(session_id)
        session.close(reason)

    def add_listener(self, listener: Listener) -> Callable[[], None]:
        """Call ``listener(session_id, message)`` on every session's events; returns a remover."""
        self._listeners.append(listener)

        def remove() -> None:
            if listener in self._listeners:
                self._listeners.remove(listener)

        return remove

    def reap(self) -> list[str]:
        """Delete sessions idle (no reading client, no request) for ``idle_timeout``; the default one is paused instead."""
        now = self._clock()
        gone = []
        for session in self.sessions():
            if session.has_live_client() or now - session.last_active < self.settings.idle_timeout:
                continue
            if session.id == DEFAULT_ID:
                session.pause(f"paused after {self.settings.idle_timeout:g} s without clients or requests")
                continue
            with contextlib.suppress(UnknownSessionError):
                self.delete(session.id, reason=f"idle for {self.settings.idle_timeout:g} s")
                gone.append(session.id)
        return gone
