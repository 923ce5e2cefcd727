"""A session's stream clients: subscribing (with the past they ask for), leaving, and closing them all."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.sessions.core import SessionCore
from server.sessions.notices import Deleted, Revoked
from server.streaming.messages import WS_GONE, WS_REVOKED, Closed, Hello
from server.streaming.queue import FULL_VIEW, Batch, Close, Subscriber
from server.streaming.status import StatusSnapshot
from server.streaming.view import StreamView, status_block_fields
from sim_core.config.values import to_json
from sim_core.engine import layout as Lo


@dataclass(frozen=True)
class History:
    """What a new client asked to see of the past: rows ``first_step...`` and their events."""

    first_step: int
    rows: np.ndarray
    events: list[dict[str, Any]]
    status: StatusSnapshot
    dt: float  # control period, s

    def groups(self, rows: int) -> Iterator[History]:
        """The history in parts of at most ``rows`` rows (a multiple of the batch size), each with
        the events its batches carry: the parts' batches are this history's."""
        n = self.rows.shape[0]
        pending = sorted(self.events, key=lambda e: int(e["step"]))
        starts = list(range(0, n, rows)) or [0]
        for i, a in enumerate(starts):
            b = min(n, a + rows)
            evs = [e for e in pending if i == len(starts) - 1 or int(e["step"]) < self.first_step + b]
            pending = pending[len(evs) :]
            yield History(self.first_step + a, self.rows[a:b], evs, self.status, dt=self.dt)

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


class SessionClients:
    """The clients' side of a session (``core``): its stream's subscribers."""

    def __init__(self, core: SessionCore) -> None:
        self.core = core

    def subscribe(
        self,
        loop: asyncio.AbstractEventLoop,
        history: bool,
        view: StreamView = FULL_VIEW,
        owner: str | None = None,
    ) -> tuple[Subscriber, str, History | None]:
        """Register a stream client of the browser ``owner``: its queue, its hello frame and (if asked) the past rows."""
        core = self.core
        with core.lock:
            sub = Subscriber(core.settings.client_queue, loop, view=view, clock=core.clock, owner=owner)
            core.subscribers.add(sub)
            core.touch()
            core.dirty = True
            snapshot = core.status_snapshot()
            hello = Hello(
                session=core.id,
                first_step=core.rows_sent,
                columns=view.columns,
                dt=core.sim.dt,
                status=snapshot.to_dict(),
                config=to_json(core.sim.config),
                all_columns=list(Lo.COLUMNS),
                stream=view.stream_fields(),
                status_block=status_block_fields(),
            ).to_json()
            past: History | None = None
            if history:
                first = max(core.sim.log_start, core.rows_sent - core.settings.history_rows)
                past = History(
                    first,
                    core.sim.log_rows(first, core.rows_sent),
                    list(core.run_events[: core.events_sent]),
                    snapshot,
                    dt=core.sim.dt,
                )
            return sub, hello, past

    def history_rows(self) -> int:
        """Rows a client asking ``?history=1`` now would get (at most ``history_rows``)."""
        core = self.core
        with core.lock:
            return core.rows_sent - max(core.sim.log_start, core.rows_sent - core.settings.history_rows)

    def unsubscribe(self, sub: Subscriber) -> None:
        """Forget a client (a stalled one was last active when it stopped reading)."""
        core = self.core
        with core.lock:
            core.subscribers.discard(sub)
            if sub.stalled_for() > 0:
                core.last_active = max(core.last_active, sub.last_progress)
            else:
                core.touch()
            core.dirty = True

    def has_live_client(self) -> bool:
        """True if a stream client is reading (stalled ones do not count: ``stalled_client_timeout``)."""
        core = self.core
        timeout = core.settings.stalled_client_timeout
        return any(sub.stalled_for() < timeout for sub in list(core.subscribers))

    def close_others(self, keep: frozenset[str], reason: str, code: int = WS_REVOKED) -> int:
        """Close the streams of every browser not in ``keep`` (members that lost the session:
        a ``closed`` message with ``reason``, then ``code``) and tell the listeners
        (a :class:`~server.sessions.notices.Revoked` notice: the 3D views close too); returns
        how many streams were closed. In-process clients (no owner) stay."""
        core = self.core
        with core.lock:
            gone = [sub for sub in core.subscribers if sub.owner is not None and sub.owner not in keep]
            msg = Closed(reason).to_json()
            for sub in gone:
                sub.offer(Close(code, reason, msg))
                core.subscribers.discard(sub)
            core.dirty = True
            core.notify(Revoked(members=keep, reason=reason))
            return len(gone)

    def close(self, reason: str, code: int = WS_GONE, keep_run: bool = False) -> None:
        """Close every client's stream (the session is going away) and archive its run, or
        with ``keep_run`` hand every row and event to the run library and leave the run
        recording, for the next lab process to restore (``server/runs/restore.py``)."""
        core = self.core
        with core.lock:
            core.flush(force=True)
            msg = Closed(reason).to_json()
            for sub in list(core.subscribers):
                sub.offer(Close(code, reason, msg))
            core.subscribers.clear()
            if not keep_run:
                core.archive("finished")
            elif core.recorder is not None:
                core.recorder.hand_over()
            core.notify(Deleted(reason=reason, code=code))
