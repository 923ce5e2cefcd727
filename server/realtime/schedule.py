"""The real-time loop: one asyncio task ticks every session at ``tick_hz``, one reaps idle sessions.

Simulation time advances in each session's fixed control steps (``SessionLoop.tick``); the
wall clock only paces the ticks. Each running session gets an equal share of
``step_budget`` of a tick for stepping, so a session that cannot keep up re-syncs and
reports a lower real-time factor instead of delaying the others.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable

from server.sessions.manager import SessionManager
from server.sessions.session import Session
from server.streaming.messages import WS_GOING_AWAY
from sim_core import Simulation

log = logging.getLogger("iwip.server")


def tick_all(manager: SessionManager, jitter: float = 0.0) -> None:
    """One loop pass over every session of ``manager``, each isolated from the others'
    failures: its own :meth:`Session.tick` with an equal share of ``step_budget`` of the tick
    (s) for stepping. A session whose lock a request holds skips this tick (a tick only tries
    it). ``jitter``: how late this tick started, s."""
    settings = manager.settings
    period = 1.0 / settings.tick_hz
    sessions = manager.sessions()
    share = settings.step_budget * period / (sum(1 for s in sessions if s.running) or 1)
    for session in sessions:
        try:
            session.tick(share, jitter, period)
        except Exception as exc:
            _failed(session, exc)


def _failed(session: Session, exc: Exception) -> None:
    log.exception("session %s failed", session.id, exc_info=exc)
    session.fail(exc)


class Schedule:
    """The loop and the reaper of one lab process, started and stopped by the app's lifespan."""

    def __init__(self, manager: SessionManager, clock: Callable[[], float] = time.monotonic) -> None:
        self.manager = manager
        self._clock = clock
        self._tasks: list[asyncio.Task[None]] = []

    async def _loop(self) -> None:
        period = 1.0 / self.manager.settings.tick_hz
        next_t = self._clock()
        while True:
            next_t += period
            delay = next_t - self._clock()
            if delay > 0:
                await asyncio.sleep(delay)
            else:
                if -delay > period:  # more than a tick late: start the schedule afresh
                    next_t = self._clock()
                await asyncio.sleep(0)
            tick_all(self.manager, jitter=max(0.0, self._clock() - next_t))

    async def _reaper(self) -> None:
        while True:
            await asyncio.sleep(self.manager.settings.reap_interval)
            try:
                self.manager.reap()
            except Exception:
                log.exception("reaping failed")

    async def start(self) -> None:
        """Start the loop and the reaper on the running event loop (compiles the kernel first)."""
        Simulation().step(1)  # numba: compile or load the cached kernel before the first tick
        self._tasks = [
            asyncio.create_task(self._loop(), name="iwip-loop"),
            asyncio.create_task(self._reaper(), name="iwip-reaper"),
        ]

    async def stop(self, keep_runs: bool = False) -> None:
        """Stop the loop and close every stream; every session's run is archived, or with
        ``keep_runs`` left recording with all its rows handed over (``Session.close``)."""
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks = []
        for session in self.manager.sessions():
            session.close("server shutting down", code=WS_GOING_AWAY, keep_run=keep_runs)
