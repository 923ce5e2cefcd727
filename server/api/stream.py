"""The WebSocket stream of a session: hello, optional history, then batches in the client's view (``docs/api.md``)."""

from __future__ import annotations

import asyncio
import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from server.api.deps import AccessDep, OwnerDep, SettingsDep
from server.auth.privacy import REVOKED_REASON
from server.jobs.heavy import gated
from server.sessions.clients import History
from server.streaming.messages import WS_GONE, WS_REVOKED, Closed, ErrorMessage, query_error
from server.streaming.queue import Batch, Subscriber
from server.streaming.stalled import abort_unread_later, drop, watch
from server.streaming.view import StreamQueryError, parse_view

router = APIRouter(prefix="/api/sessions", tags=["stream"])
log = logging.getLogger("iwip.server")

WS_UNKNOWN_SESSION = 4404
WS_BAD_QUERY = 4400


async def _send(websocket: WebSocket, sub: Subscriber, frame: str | bytes) -> None:
    """Send one frame and note the client's progress."""
    if isinstance(frame, bytes):
        await websocket.send_bytes(frame)
    else:
        await websocket.send_text(frame)
    sub.progressed()


async def _send_history(websocket: WebSocket, sub: Subscriber, past: History, chunk: int) -> None:
    """Send the past rows as ordinary batches, encoded off the event loop."""
    batches = iter(past.batches(chunk))

    def encode_next() -> Batch | None:
        batch = next(batches, None)
        if batch is not None:
            batch.encode(sub.view)  # cached: render() below only adds seq and missed
        return batch

    while True:
        batch = await asyncio.to_thread(gated, encode_next)
        if batch is None:
            return
        await _send(websocket, sub, sub.render(batch))


async def _sender(websocket: WebSocket, sub: Subscriber, hello: str, past: History | None, chunk: int) -> None:
    await _send(websocket, sub, hello)
    if past is not None:
        await _send_history(websocket, sub, past, chunk)
    sent = False  # (the frame taken last was sent: the client's progress, noted by the next take)
    while True:
        item = sub.take(sent)
        if item is None:
            sent = False
            await sub.wait()
        elif isinstance(item, bytes):
            await websocket.send_bytes(item)
            sent = True
        elif isinstance(item, str):
            await websocket.send_text(item)
            sent = True
        else:
            await websocket.send_text(item.message)
            await websocket.close(code=item.code, reason=item.reason)
            return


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
    stream rate with every new control step (``?columns=``, ``?max_rate=`` Hz, ``?format=binary``,
    ``?dtype=float32`` choose the view); ``reset`` when the log restarts; ``closed`` before
    the server closes the stream (session deleted: code 4410; this browser's access revoked: 4403;
    client stalled: 4408)."""
    session = access.find(session_id, owner)  # another browser's private session: unknown
    await websocket.accept()
    try:
        view = parse_view({k: websocket.query_params.getlist(k) for k in websocket.query_params})
    except StreamQueryError as bad:
        await websocket.send_text(query_error(bad.field, bad.message).to_json())
        await websocket.close(code=WS_BAD_QUERY, reason=f"bad query parameter {bad.field}")
        return
    if session is None:
        await websocket.send_text(ErrorMessage(f"unknown session {session_id!r}").to_json())
        await websocket.close(code=WS_UNKNOWN_SESSION, reason="unknown session")
        return
    sub, hello, past = session.subscribe(asyncio.get_running_loop(), history, view, owner=owner)
    if access.find(session_id, owner) is not session:  # deleted or revoked since the check: closed at once
        session.unsubscribe(sub)
        gone = access.manager.find(session_id) is not session
        reason, code = ("session deleted", WS_GONE) if gone else (REVOKED_REASON, WS_REVOKED)
        await websocket.send_text(Closed(reason).to_json())
        await websocket.close(code=code, reason=reason)
        return
    sender = asyncio.create_task(_sender(websocket, sub, hello, past, settings.history_chunk))
    receiver = asyncio.create_task(_receiver(websocket))
    watchdog = asyncio.create_task(watch(sub, settings.stalled_client_timeout))
    tasks = [sender, receiver, watchdog]
    try:
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        if watchdog in done and not receiver.done():
            sender.cancel()
            session.unsubscribe(sub)  # at once: a stalled client keeps no session alive
            await drop(websocket, settings.stalled_client_timeout)
        for task in done:
            exc = task.exception()
            if exc is not None and not isinstance(exc, WebSocketDisconnect | RuntimeError | OSError):
                log.warning("stream of session %s: %r", session_id, exc)
    finally:
        session.unsubscribe(sub)
        abort_unread_later(websocket)
        for task in tasks:  # no await here: the handler may itself be cancelled by now
            task.add_done_callback(_retrieve)
            task.cancel()


def _retrieve(task: asyncio.Task[None]) -> None:
    """Collect a finished task's exception so asyncio does not report it as lost."""
    if not task.cancelled() and task.exception() is not None:
        log.debug("stream task ended with %r", task.exception())
