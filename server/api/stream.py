"""The WebSocket stream of a session: hello, optional history, then batches in the client's view (``docs/api.md``)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterator
from functools import partial

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse

from server.api.deps import AccessDep, JobsDep, OwnerDep, SettingsDep
from server.auth.privacy import REVOKED_REASON
from server.jobs.heavy import gated
from server.jobs.pool import BusyError
from server.jobs.reads import encoded_history, history_slot
from server.sessions.clients import History
from server.streaming.messages import WS_GONE, WS_REVOKED, Closed, ErrorMessage, query_error
from server.streaming.queue import Batch, Encoded, Subscriber
from server.streaming.stalled import abort_unread_later, drop, watch
from server.streaming.view import StreamQueryError, StreamView, parse_view

router = APIRouter(prefix="/api/sessions", tags=["stream"])
log = logging.getLogger("iwip.server")

WS_UNKNOWN_SESSION = 4404
WS_BAD_QUERY = 4400
PROGRESS_WHILE_WAITING = 0.1  # s between a waiting history's notes that its client keeps up (< the stalled timeout)
WS_TRY_AGAIN = 1013  # RFC 6455 "try again later": a history beyond the job cap (no denial response)


async def _send(websocket: WebSocket, sub: Subscriber, frame: str | bytes) -> None:
    """Send one frame and note the client's progress."""
    if isinstance(frame, bytes):
        await websocket.send_bytes(frame)
    else:
        await websocket.send_text(frame)
    sub.progressed()


async def _send_history(websocket: WebSocket, sub: Subscriber, past: History, chunk: int, heavy: bool) -> None:
    """Send the past rows as ordinary batches: a heavy history (it holds a job slot) encoded in
    the worker process (``server/jobs/reads.py``), a small one in a thread through the gate."""
    if heavy:
        parts = encoded_history(past, sub.view, chunk)
        while (part := await _worker_part(sub, parts)) is not None:
            for encoded in part:
                await _send(websocket, sub, sub.render_encoded(encoded))
        return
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


async def _worker_part(sub: Subscriber, parts: Iterator[list[Encoded]]) -> list[Encoded] | None:
    """The next part of a history from the worker process (None: no more), one thread hop; while
    it is awaited (the worker busy with other reads), the client is noted as keeping up: the
    server is the one behind, so it is never dropped as stalled for it."""
    pending = asyncio.ensure_future(asyncio.to_thread(next, parts, None))
    while not pending.done():
        await asyncio.wait({pending}, timeout=PROGRESS_WHILE_WAITING)
        sub.progressed()
    return pending.result()


async def _sender(
    websocket: WebSocket, sub: Subscriber, hello: str, past: History | None, chunk: int, release: Callable[[], None]
) -> None:
    await _send(websocket, sub, hello)
    if past is not None:
        try:
            await _send_history(websocket, sub, past, chunk, heavy=release is not _nothing)
        finally:
            release()  # (the history's job slot, if it took one)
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


def _nothing() -> None:
    """No job slot to give back."""


async def _refuse_busy(websocket: WebSocket, busy: BusyError) -> None:
    """A history beyond the job cap: HTTP 429 with ``Retry-After`` instead of the upgrade (the
    WebSocket denial response; a server without it: an ``error`` message, then close 1013)."""
    if "websocket.http.response" in websocket.scope.get("extensions", {}):
        await websocket.send_denial_response(JSONResponse({"detail": str(busy)}, 429, headers=busy.headers))
        return
    await websocket.accept()
    await websocket.send_text(ErrorMessage(str(busy)).to_json())
    await websocket.close(code=WS_TRY_AGAIN, reason=f"busy, retry in {busy.retry_after} s")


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
    jobs: JobsDep,
    history: bool = False,
) -> None:
    """Stream a session: ``hello``, the past rows if ``?history=1``, then a ``batch`` at the
    stream rate with every new control step (``?columns=``, ``?max_rate=`` Hz, ``?format=binary``,
    ``?dtype=float32`` choose the view); ``reset`` when the log restarts; ``closed`` before
    the server closes the stream (session deleted: code 4410; this browser's access revoked: 4403;
    client stalled: 4408). A history that may pass a few MB (``server/jobs/reads.py``) is encoded
    in the worker process and holds a job slot while it is sent: at ``IWIP_MAX_JOBS``, HTTP 429
    with ``Retry-After`` instead of the upgrade."""
    session = access.find(session_id, owner)  # another browser's private session: unknown
    try:
        view: StreamView | StreamQueryError = parse_view(
            {k: websocket.query_params.getlist(k) for k in websocket.query_params}
        )
    except StreamQueryError as bad:
        view = bad
    release = _nothing
    if session is not None and history and isinstance(view, StreamView):
        try:  # a heavy history holds a job slot while it is sent (429 beyond the cap)
            slot = history_slot(jobs, session.clients.history_rows(), view, session.sim.dt)
        except BusyError as busy:
            await _refuse_busy(websocket, busy)
            return
        if slot is not None:
            release = partial(jobs.release, slot)
    try:
        await websocket.accept()
        if isinstance(view, StreamQueryError):
            await websocket.send_text(query_error(view.field, view.message).to_json())
            await websocket.close(code=WS_BAD_QUERY, reason=f"bad query parameter {view.field}")
            return
        if session is None:
            await websocket.send_text(ErrorMessage(f"unknown session {session_id!r}").to_json())
            await websocket.close(code=WS_UNKNOWN_SESSION, reason="unknown session")
            return
        sub, hello, past = session.subscribe(asyncio.get_running_loop(), history, view, owner=owner)
        if access.find(session_id, owner) is not session:  # deleted or revoked since the check: closed at once
            session.unsubscribe(sub)
            release()
            gone = access.manager.find(session_id) is not session
            reason, code = ("session deleted", WS_GONE) if gone else (REVOKED_REASON, WS_REVOKED)
            await websocket.send_text(Closed(reason).to_json())
            await websocket.close(code=code, reason=reason)
            return
    except BaseException:
        release()
        raise
    sender = asyncio.create_task(_sender(websocket, sub, hello, past, settings.history_chunk, release))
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
        release()  # (idempotent: the sender gives it back once the history is sent)
        abort_unread_later(websocket)
        for task in tasks:  # no await here: the handler may itself be cancelled by now
            task.add_done_callback(_retrieve)
            task.cancel()


def _retrieve(task: asyncio.Task[None]) -> None:
    """Collect a finished task's exception so asyncio does not report it as lost."""
    if not task.cancelled() and task.exception() is not None:
        log.debug("stream task ended with %r", task.exception())
