"""A client too slow to take its last batches before the server stops still gets its
``closed`` message (``server/sessions/shutdown.py``'s ``close_streams``): the batches left after the
grace are dropped and counted in its ``missed``, so ``closed`` is next in its queue before
uvicorn closes the connection. Before, it waited behind them and the socket was closed under
it (seen under load in ``test_shutdown``)."""

from __future__ import annotations

import asyncio

import numpy as np

from server.sessions.manager import SessionManager
from server.sessions.shutdown import close_streams
from server.streaming.queue import Batch, Close
from sim_core.engine import layout as Lo

from .helpers import lab_settings, status_snapshot

ROWS = 17  # control steps per queued batch
SEND = 0.2  # s the slow client takes per frame


def test_a_slow_client_gets_closed_before_the_server_stops_its_batches_counted_missed() -> None:
    manager = SessionManager(lab_settings(default_session=False, client_queue=16))

    async def main() -> tuple[bool, int, int]:
        session = manager.create("slow", preset="sim-s1-case1")
        sub = session.subscribe(asyncio.get_running_loop(), False)[0]
        while sub.pending():  # (the hello's batch, if any)
            await sub.get()
        for i in range(8):  # 8 x 0.2 s to send: more than the grace
            rows = np.zeros((ROWS, len(Lo.COLUMNS)))
            sub.offer(Batch.build(ROWS * i, rows, [], status_snapshot(step=ROWS * i), dt=1e-3))
        sent: list[object] = []  # what the client took before the close
        closed = asyncio.Event()

        async def sender() -> None:
            while True:
                item = await sub.get()
                if isinstance(item, Close):
                    closed.set()
                    return
                sent.append(item)
                await asyncio.sleep(SEND)

        task = asyncio.create_task(sender())
        await close_streams(manager, grace=0.3)
        closed_on_return = closed.is_set()
        taken = len(sent)
        await asyncio.sleep(0)  # (the sender's last step, had it been woken)
        task.cancel()
        return closed_on_return, sub.missed, taken

    closed, missed, taken = asyncio.run(main())
    assert closed, "the closed message was still queued when the server stopped"
    # the client took some of the 8 batches during the grace (2 or 3 of them, 0.2 s each, on an
    # idle machine); the ones still queued were dropped and counted, not waited for
    assert 1 <= taken < 8 and missed == (8 - taken) * ROWS, (taken, missed)
