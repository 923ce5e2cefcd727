"""The WebSocket stream of a session: hello, optional history, then batches (``docs/api.md``)."""

from __future__ import annotations

import asyncio
import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from ..deps import AccessDep, OwnerDep, SettingsDep
from ..heavy import gated
from ..session import History
from ..stream import Batch, Close, Subscriber, dumps

router = APIRouter(prefix="/api/sessions", tags=["stream"])
log = logging.getLogger("iwip.server")

WS_UNKNOWN_SESSION = 4404


async def _send_history(websocket: WebSocket, sub: Subscriber, past: History, chunk: int) -> None:
    """Send the past rows as ordinary batches, encoded off the event loop."""
    batches = iter(past.batches(chunk))
    while True:
        batch: Batch | None = await asyncio.to_thread(gated, next, batches, None)
        if batch is None:
            return
        await websocket.send_text(sub.render(batch))


async def _sender(websocket: WebSocket, sub: Subscriber, hello: str, past: History | None, chunk: int) -> None:
    await websocket.send_text(hello)
    if past is not None:
        await _send_history(websocket, sub, past, chunk)
    while True:
        item = await sub.get()
        if isinstance(item, Close):
            await websocket.send_text(item.message)
            await websocket.close(code=item.code, reason=item.reason)
            return
        await websocket.send_text(sub.render(item))


async def _receiver(websocket: WebSocket) -> None:
    """Read (and ignore) what the client sends, to notice when it goes away."""
    while True:
        message = await websocket.receive()
        if message["type"] == "websocket.disconnect":
            return


@router.websocket("/{session_id}/stream")
async def stream(
    websocket: WebSocket,
    session_id: str,
    access: AccessDep,
    owner: OwnerDep,
    settings: SettingsDep,
    history: bool = False,
) -> None:
    """Stream a session: ``hello``, the past rows if ``?history=1``, then a ``batch`` at the
    stream rate with every new control step; ``reset`` when the log restarts; ``closed``
    before the server closes the stream (session deleted: code 4410)."""
    session = access.find(session_id, owner)  # another browser's private session: unknown
    await websocket.accept()
    if session is None:
        await websocket.send_text(dumps({"type": "error", "detail": f"unknown session {session_id!r}"}))
        await websocket.close(code=WS_UNKNOWN_SESSION, reason="unknown session")
        return
    sub, hello, past = session.subscribe(asyncio.get_running_loop(), history)
    tasks = [
        asyncio.create_task(_sender(websocket, sub, hello, past, settings.history_chunk)),
        asyncio.create_task(_receiver(websocket)),
    ]
    try:
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for task in done:
            exc = task.exception()
            if exc is not None and not isinstance(exc, WebSocketDisconnect | RuntimeError | OSError):
                log.warning("stream of session %s: %r", session_id, exc)
    finally:
        session.unsubscribe(sub)
        for task in tasks:  # no await here: the handler may itself be cancelled by now
            task.add_done_callback(_retrieve)
            task.cancel()


def _retrieve(task: asyncio.Task[None]) -> None:
    """Collect a finished task's exception so asyncio does not report it as lost."""
    if not task.cancelled() and task.exception() is not None:
        log.debug("stream task ended with %r", task.exception())
