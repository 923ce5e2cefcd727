"""An orderly stop: on SIGTERM every stream gets ``closed`` and code 1001 before uvicorn closes connections.

uvicorn's own shutdown closes WebSockets with 1012 and only then runs the application's
lifespan shutdown. :class:`LabServer` first marks every session as stopping (a step request
in flight ends at its next chunk), ends the headless jobs (``server/jobs/pool.py``), closes every
stream as ``docs/api.md`` says (``{"type": "closed"}`` then 1001) and waits, at most
``grace`` s, until the clients' queues are drained; a client still behind then has its
queued batches dropped (counted in its ``missed``) and :data:`LATE_GRACE` s more to take its
``closed``; then uvicorn stops, waiting at most ``timeout_graceful_shutdown`` s for requests
in flight. A stop never archives a run: every recording run is left restorable, its rows
all written (``server/runs/restore.py`` gives the sessions back on the next start).
"""

from __future__ import annotations

import asyncio
import socket
import time

import uvicorn

from server.jobs import heavy
from server.jobs.pool import JobPool
from server.sessions.manager import SessionManager
from server.streaming.messages import WS_GOING_AWAY

SEND_MARGIN = 0.1  # s after the queues are drained, for the last frames to leave
LATE_GRACE = 0.3  # s more for a client whose batches were dropped to take its closed message


async def close_streams(manager: SessionManager, grace: float = 0.5) -> int:
    """Close every stream with ``closed`` and 1001, stop long requests, hand every session's run
    to the run library still recording (``Session.close(keep_run=True)``: the next lab process
    gives the sessions back, as after a crash, with every row); returns the clients closed.
    ``grace``: s for their queues to drain."""
    subscribers = []
    for session in manager.sessions():
        session.stopping.set()
        subscribers += list(session.subscribers)
        await asyncio.to_thread(session.close, "server shutting down", WS_GOING_AWAY, keep_run=True)
    end = time.monotonic() + grace
    while any(sub.pending() for sub in subscribers) and time.monotonic() < end:
        await asyncio.sleep(0.01)
    late = [sub for sub in subscribers if sub.pending()]
    for sub in late:  # too slow to take its last batches: dropped (counted missed), its closed next
        sub.drop_batches()
    end = time.monotonic() + LATE_GRACE
    while any(sub.pending() for sub in late) and time.monotonic() < end:
        await asyncio.sleep(0.01)
    if subscribers:
        await asyncio.sleep(SEND_MARGIN)
    return len(subscribers)


class LabServer(uvicorn.Server):
    """uvicorn's server with the lab's orderly stop (see the module docstring)."""

    def __init__(self, config: uvicorn.Config, manager: SessionManager, jobs: JobPool, grace: float = 0.5) -> None:
        super().__init__(config)
        self.manager = manager
        self.jobs = jobs
        self.grace = grace

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        """Close the streams the documented way, then let uvicorn stop."""
        self.jobs.shutdown()
        heavy.shutdown()
        await close_streams(self.manager, self.grace)
        await super().shutdown(sockets=sockets)
