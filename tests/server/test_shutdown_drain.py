"""A client too slow to take its last batches before the server stops still gets its
``closed`` message (``server/sessions/shutdown.py``'s ``close_streams``): the batches left after the
grace are dropped and counted in its ``missed``, so ``closed`` is next in its queue before
uvicorn closes the connection. Before, it waited behind them and the socket was closed under
it (seen under load in ``test_shutdown``)."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from server.sessions.manager import SessionManager
from server.sessions.shutdown import LATE_GRACE, close_streams
from server.streaming.queue import Batch, Close
from sim_core.engine import layout as Lo

from .helpers import lab_settings, status_snapshot

ROWS = 17  # control steps per queued batch
SEND = 0.2  # s the slow client takes per frame


def test_a_slow_client_gets_closed_before_the_server_stops_its_batches_counted_missed() -> None:
    manager = SessionManager(lab_settings(default_session=False, client_queue=16))

    async def main() -> tuple[float | None, int, float]:
        session = manager.create("slow", preset="sim-s1-case1")
        sub = session.subscribe(asyncio.get_running_loop(), False)[0]
        while sub.pending():  # (the hello's batch, if any)
            await sub.get()
        for i in range(8):  # 8 x 0.2 s to send: more than the grace
            rows = np.zeros((ROWS, len(Lo.COLUMNS)))
            sub.offer(Batch.build(ROWS * i, rows, [], status_snapshot(step=ROWS * i), dt=1e-3))
        t0 = time.monotonic()
        closed_at: list[float] = []

        async def sender() -> None:
            while True:
                item = await sub.get()
                if isinstance(item, Close):
                    closed_at.append(time.monotonic() - t0)
                    return
                await asyncio.sleep(SEND)

        task = asyncio.create_task(sender())
        await close_streams(manager, grace=0.3)
        returned = time.monotonic() - t0
        await asyncio.sleep(0)  # (the sender's last step, had it been woken)
        task.cancel()
        return (closed_at[0] if closed_at else None), sub.missed, returned

    closed, missed, returned = asyncio.run(main())
    assert closed is not None and closed <= returned, "the closed message was still queued when the server stopped"
    # the grace took 2 or 3 of the 8 batches (0.2 s each); the ones still queued were dropped and counted
    assert missed % ROWS == 0 and ROWS <= missed <= 7 * ROWS, missed
    assert returned < 0.3 + LATE_GRACE + 0.2 + 0.5  # (grace, late grace, the send margin, slack)
