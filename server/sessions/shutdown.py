"""An orderly stop: on SIGTERM every stream gets ``closed`` and code 1001 before uvicorn closes connections.

uvicorn's own shutdown closes WebSockets with 1012 and only then runs the application's
lifespan shutdown. :class:`LabServer` first marks every session as stopping (a step request
in flight ends at its next chunk), ends the headless jobs (``server/jobs/pool.py``), closes every
stream as ``docs/api.md`` says (``{"type": "closed"}`` then 1001) and waits, at most
``grace`` s, until the clients' queues are drained; a client still behind then has its
queued batches dropped (counted in its ``missed``) and :data:`LATE_GRACE` s more to take its
``closed``; then uvicorn stops, waiting at most ``timeout_graceful_shutdown`` s for requests
in flight.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections.abc import Callable
from typing import cast

import uvicorn

from server.front import supervise
from server.front.handoff import Listener
from server.jobs import heavy
from server.jobs.pool import JobPool
from server.sessions.manager import WS_GOING_AWAY, SessionManager

log = logging.getLogger("iwip.server")

SEND_MARGIN = 0.1  # s after the queues are drained, for the last frames to leave
LATE_GRACE = 0.3  # s more for a client whose batches were dropped to take its closed message


async def close_streams(manager: SessionManager, grace: float = 0.5, keep_runs: bool = False) -> int:
    """Close every stream with ``closed`` and 1001, stop long requests; returns the clients
    closed. Every session's run is archived, or with ``keep_runs`` left to restore (``Session.close``)."""
    subscribers = []
    for session in manager.sessions():
        session.stopping.set()
        subscribers += list(session.subscribers)
        await asyncio.to_thread(session.close, "server shutting down", WS_GOING_AWAY, keep_runs)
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
        self.handoff: Listener | None = None

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        """uvicorn's start, then the handoff socket's listener when the settings name one."""
        await super().startup(sockets=sockets)
        path = self.manager.settings.handoff_socket
        if path is not None and not self.should_exit:
            self.handoff = Listener(path, asyncio.get_running_loop(), self.adopt)

    async def adopt(self, sock: socket.socket, head: bytes) -> bool:
        """Serve the connected ``sock`` whose request ``head`` the front read (``server/front/handoff.py``)
        as if this server had accepted it: uvicorn's protocol for it (made as uvicorn's own
        ``startup`` makes it), the head fed to it. False, with ``sock`` untouched (the front
        pipes it), while stopping or when the protocol cannot be made."""
        if self.should_exit:
            return False
        config = self.config
        make = cast(Callable[..., asyncio.Protocol], config.http_protocol_class)
        try:
            protocol = make(config=config, server_state=self.server_state, app_state=self.lifespan.state)
        except TypeError:  # (another uvicorn's signature: refused, so the front pipes the connection)
            log.exception("a handed-off connection refused: uvicorn's protocol could not be made")
            return False
        _, adopted = await asyncio.get_running_loop().connect_accepted_socket(lambda: protocol, sock)
        adopted.data_received(head)
        return True

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        """Close the streams the documented way, then let uvicorn stop."""
        if self.handoff is not None:
            self.handoff.close()
        self.jobs.shutdown()
        heavy.shutdown()
        await close_streams(self.manager, self.grace, keep_runs=supervise.ORPHANED.is_set())
        await super().shutdown(sockets=sockets)
