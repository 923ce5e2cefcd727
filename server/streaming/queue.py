"""The stream's frames and each client's bounded queue.

A batch holds a session's new rows, events and status (a :class:`StatusSnapshot`, whose
Status dict is made only for a JSON view); it is encoded once per stream view
(columns, decimation, format: ``server/streaming/view.py``) on first use and shared by every
client with that view (cached by the view's codec, ``server/streaming/codec.py``, and read
without a lock once made); only ``seq`` and ``missed`` are added per client, by one pack and
one join (:meth:`Encoded.frame`). The frames' shapes: ``server/streaming/messages.py``. Each client has its
own :class:`Subscriber` queue, bounded in batches: when a client reads too slowly the oldest
queued batch is dropped and its rows are added to the client's ``missed`` count, so a slow
or stalled client never slows the loop or the other clients. Its sender takes each item
rendered (:meth:`Subscriber.take`: popped, seq and missed stamped) and waits on a future that
an offer resolves only while it waits. A client whose queue stays
full with no frame sent for ``stalled_client_timeout`` s is *stalled* (:meth:`Subscriber.stalled_for`):
its stream is dropped and it keeps no session alive. Message format: ``docs/api.md``.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import orjson

from server.streaming.codec import ViewCodec, codec_for, write_log_frame
from server.streaming.messages import MISSED_OFFSET, SEQ_OFFSET, BatchBody, batch_frame, batch_trailer
from server.streaming.messages import dumps as dumps  # (re-exported: the stream's JSON encoder)
from server.streaming.status import StatusSnapshot, strings_trailer
from server.streaming.view import MISSED_FIELD, SEQ_FIELD, StreamView, kept_rows


def rows_json(rows: np.ndarray) -> str:
    """Rows (n x columns, float64) as a JSON array of arrays; NaN and infinities as null.

    Floats are written in their shortest round-trip form, so clients get the exact numbers of
    the log: by orjson straight from the array (about 20x the standard encoder: 3.6 against
    70 ms for 2,000 rows of 29 columns), or, for an array it refuses (not C-contiguous), by
    ``repr`` through the standard encoder.
    """
    try:
        return orjson.dumps(rows, option=orjson.OPT_SERIALIZE_NUMPY).decode()
    except TypeError:
        pass
    text = json.dumps(rows.tolist(), separators=(",", ":"))
    if "N" in text or "I" in text:
        text = text.replace("-Infinity", "null").replace("Infinity", "null").replace("NaN", "null")
    return text


FULL_VIEW = StreamView()


class Encoded:
    """A batch as one view sends it: ``n_rows`` rows kept with ``stride``, ``body`` without the
    per-client part (JSON: the frame's members except "seq" and "missed", without braces;
    binary: the frame with seq = missed = 0); :meth:`frame` adds a client's part."""

    __slots__ = ("body", "n_rows", "stride")

    def __init__(self, n_rows: int, stride: int, body: str | bytes) -> None:
        self.n_rows = n_rows
        self.stride = stride
        self.body = body

    def frame(self, seq: int, missed: int) -> str | bytes:
        """The frame one client gets: this body with its ``seq`` (mod 2^32 in binary) and ``missed``."""
        body = self.body
        if isinstance(body, bytes):
            return _stamped(body, 0, len(body), seq, missed)
        return batch_frame(seq, missed, body)


class Queued:
    """What a client's queue bounds and drops: a batch (:class:`Batch`) of ``n_rows`` steps."""

    __slots__ = ("n_rows",)

    n_rows: int  # control steps the batch covers (what a client misses if it is dropped)


def _stamped(data: bytes | memoryview, start: int, end: int, seq: int, missed: int) -> bytes:
    """The frame ``data[start:end]`` (written with seq = missed = 0) with a client's ``seq``
    (mod 2^32) and ``missed``: one join."""
    return b"".join(
        (
            data[start : start + SEQ_OFFSET],
            SEQ_FIELD.pack(seq & 0xFFFFFFFF),
            data[start + SEQ_OFFSET + 4 : start + MISSED_OFFSET],
            MISSED_FIELD.pack(missed),
            data[start + MISSED_OFFSET + MISSED_FIELD.size : end],
        )
    )


class Batch(Queued):
    """One batch of a session's stream: log rows ``first_step ... first_step + steps - 1`` with
    their events and the status, encoded per view on first use (thread-safe: two threads
    encoding the same view at once make the same bytes, and the first stored is kept)."""

    __slots__ = ("_encoded", "_events", "_json_meta", "_rows", "_trailer", "dt", "first_step", "status", "steps")

    def __init__(
        self, first_step: int, rows: np.ndarray, events: Sequence[dict[str, Any]], status: StatusSnapshot, dt: float
    ) -> None:
        self.first_step = first_step
        self.steps = self.n_rows = int(rows.shape[0])
        self.dt = dt
        self.status = status
        self._rows = rows  # never written again (the log only grows; a reset makes a new one)
        self._events = events  # the caller's own list (never changed after)
        self._json_meta: tuple[str, str] | None = None
        self._trailer: bytes | None = None
        self._encoded: dict[ViewCodec, Encoded] = {}  # by codec: one per view key (server/streaming/codec.py)

    @staticmethod
    def build(
        first_step: int, rows: np.ndarray, events: Sequence[dict[str, Any]], status: StatusSnapshot, *, dt: float
    ) -> Batch:
        """A batch of ``rows`` (n x columns) from step ``first_step``, with ``events`` (a list
        the batch keeps: not changed after) and ``status``; dt in s."""
        return Batch(first_step, rows, events, status, dt)

    @property
    def body(self) -> str:
        """The full-rate JSON body (every column, every row)."""
        body = self.encode(FULL_VIEW).body
        assert isinstance(body, str)
        return body

    def _events_status(self) -> tuple[str, str]:
        if self._json_meta is None:
            self._json_meta = (dumps(list(self._events)) if self._events else "[]", dumps(self.status.to_dict()))
        return self._json_meta

    def binary_trailer(self) -> bytes:
        """The binary frames' trailer (:func:`server.streaming.messages.batch_trailer`)."""
        if self._trailer is None:
            status = self.status
            if not self._events:
                self._trailer = strings_trailer(status.state, status.reason)
            else:
                self._trailer = batch_trailer(list(self._events), status.state, status.reason)
        return self._trailer

    def encode(self, view: StreamView) -> Encoded:
        """This batch as ``view`` sends it (made once per view key, then shared)."""
        codec = codec_for(view, self.dt)
        done = self._encoded.get(codec)  # made once: later calls (every client's) take no lock
        if done is None:  # a race makes the same bytes twice; setdefault keeps the first (atomic)
            done = self._encoded.setdefault(codec, self._encode(codec))
        return done

    def _encode(self, codec: ViewCodec) -> Encoded:
        stride = codec.stride
        if codec.binary:
            trailer = self._trailer or self.binary_trailer()
            n_rows, frame = write_log_frame(codec, self.first_step, self._rows, trailer, self.status.block)
            return Encoded(n_rows, stride, frame)
        events, status_json = self._events_status()
        values = self._rows if stride == 1 else self._rows[kept_rows(self.first_step, self.steps, stride)]
        if codec.column_list is not None:
            values = values[:, codec.column_list]
        body = BatchBody(self.first_step, self.steps, stride, rows_json(values), events, status_json).text()
        return Encoded(codec.kept(self.first_step, self.steps), stride, body)


@dataclass(frozen=True)
class Close:
    """Ask the client's sender to close the WebSocket with ``code`` after a final ``message``."""

    code: int
    reason: str
    message: str  # JSON text frame sent before closing


Item = Queued | str | Close


def _resolve(waiter: asyncio.Future[None]) -> None:
    """Wake the consumer waiting on ``waiter`` (on its loop; a cancelled wait is left alone)."""
    if not waiter.done():
        waiter.set_result(None)


class Subscriber:
    """One client's bounded outgoing queue (thread-safe producers, one asyncio consumer).

    ``limit`` bounds the number of queued batches; other messages (hello, reset, closed) are
    never dropped. ``missed`` counts every control step dropped for this client since it
    connected. ``view`` is what the client asked to receive; ``clock`` (s) times stalls;
    ``owner`` is the browser that opened it (a member losing the session loses its stream).

    The consumer takes items with :meth:`take` (the next one rendered, or None: then
    ``await`` :meth:`wait`), or :meth:`get` and :meth:`render`. A producer wakes it only when it
    waits (its future, resolved at once on its own loop, through ``call_soon_threadsafe`` from
    another thread).
    """

    __slots__ = (
        "_clock",
        "_done",
        "_full_since",
        "_items",
        "_lock",
        "_loop",
        "_n_batches",
        "_waiter",
        "closed",
        "dropped_batches",
        "last_progress",
        "limit",
        "missed",
        "owner",
        "seq",
        "view",
    )

    def __init__(
        self,
        limit: int,
        loop: asyncio.AbstractEventLoop | None = None,
        view: StreamView = FULL_VIEW,
        clock: Callable[[], float] = time.monotonic,
        owner: str | None = None,
    ) -> None:
        self.limit = limit
        self.view = view
        self.owner = owner  # the browser identity that opened the stream (None: in-process)
        self.missed = 0
        self.dropped_batches = 0
        self.seq = 0
        self.closed = False
        self._items: deque[Item] = deque()
        self._n_batches = 0
        self._lock = threading.Lock()
        self._loop = loop or asyncio.get_running_loop()
        self._waiter: asyncio.Future[None] | None = None  # the consumer's while it waits for an item
        self._done: asyncio.Future[None] = self._loop.create_future()  # (done: what wait() gives with items queued)
        self._done.set_result(None)
        self._clock = clock
        self.last_progress = clock()  # when the client last took a frame (or connected), s
        self._full_since: float | None = None  # when the queue became full, s

    def _wake(self, waiter: asyncio.Future[None]) -> None:
        """Resolve ``waiter`` now on the consumer's loop (the tick's case), else through it."""
        try:
            here: asyncio.AbstractEventLoop | None = asyncio.get_running_loop()
        except RuntimeError:  # (a request thread: a step request's chunks)
            here = None
        if here is self._loop:
            _resolve(waiter)
        else:
            self._loop.call_soon_threadsafe(_resolve, waiter)

    def _waiter_for_items(self) -> asyncio.Future[None]:
        """(lock held, queue empty) The future the next offer resolves."""
        waiter = self._waiter
        if waiter is None or waiter.done():
            waiter = self._waiter = self._loop.create_future()
        return waiter

    def _filled(self) -> None:
        """(lock held) ``limit`` batches or more queued: drop the oldest beyond it; note when it became full."""
        while self._n_batches > self.limit:
            self._drop_oldest_batch()
        if self._full_since is None:
            self._full_since = self._clock()

    def offer(self, item: Item) -> None:
        """Queue ``item``; if more than ``limit`` batches wait, drop the oldest and count its rows."""
        with self._lock:
            if self.closed:
                return
            self._items.append(item)
            if isinstance(item, Queued):
                self._n_batches += 1
                if self._n_batches >= self.limit:
                    self._filled()
            elif isinstance(item, Close):
                self.closed = True
            waiter, self._waiter = self._waiter, None
        if waiter is not None:
            self._wake(waiter)

    def _drop_oldest_batch(self) -> None:
        for i, it in enumerate(self._items):
            if isinstance(it, Queued):
                del self._items[i]
                self._n_batches -= 1
                self.missed += it.n_rows
                self.dropped_batches += 1
                return

    def drop_batches(self) -> int:
        """Drop every queued batch, counting its rows in ``missed`` (other messages stay, in
        order); returns the rows dropped. For a client too slow to take them before the server
        stops (``server/sessions/shutdown.py``): its ``closed`` message is then next."""
        with self._lock:
            kept: deque[Item] = deque()
            dropped = 0
            for item in self._items:
                if isinstance(item, Queued):
                    dropped += item.n_rows
                    self.dropped_batches += 1
                else:
                    kept.append(item)
            self._items = kept
            self.missed += dropped
            self._n_batches = 0
            self._full_since = None
            return dropped

    def pending(self) -> int:
        """Number of items waiting."""
        with self._lock:
            return len(self._items)

    def progressed(self) -> None:
        """The client took a frame (the sender finished sending one)."""
        with self._lock:
            self.last_progress = self._clock()

    def stalled_for(self, now: float | None = None) -> float:
        """Seconds the queue has been full with no frame taken (0 while it is not full)."""
        with self._lock:
            if self._full_since is None:
                return 0.0
            now = self._clock() if now is None else now
            return max(0.0, now - max(self._full_since, self.last_progress))

    def wait(self) -> asyncio.Future[None]:
        """What to await for an item to be queued (done if one is)."""
        with self._lock:
            return self._done if self._items else self._waiter_for_items()

    async def get(self) -> Item:
        """Wait for the next item."""
        while True:
            with self._lock:
                if self._items:
                    item = self._items.popleft()
                    if isinstance(item, Queued):
                        self._took_batch()
                    return item
                waiter = self._waiter_for_items()
            await waiter

    def take(self, sent: bool = False) -> str | bytes | Close | None:
        """The next item as this client gets it (:meth:`get` and :meth:`render` in one: a batch
        with this client's ``seq`` and ``missed``, the ``missed`` of the moment it is taken), or
        None when nothing is queued; ``sent``: the item taken before was sent (:meth:`progressed`)."""
        if sent:
            self.last_progress = self._clock()  # (one store: read under the lock by stalled_for)
        if not self._items:  # (no lock: an item queued after this look is seen by wait(), under it)
            return None
        with self._lock:
            if not self._items:
                return None
            item = self._items.popleft()
            if not isinstance(item, Queued):
                return item
            self._took_batch()
            missed = self.missed
        return self._stamp(item, missed)

    def render(self, item: Queued | str) -> str | bytes:
        """The frame for ``item`` in this client's view: a batch gets this client's ``seq`` and ``missed``."""
        if isinstance(item, str):
            return item
        with self._lock:
            missed = self.missed
        return self._stamp(item, missed)

    def _took_batch(self) -> None:
        """(lock held) A batch was taken off the queue: it is no longer full."""
        self._n_batches -= 1
        if self._n_batches < self.limit:
            self._full_since = None

    def render_encoded(self, encoded: Encoded) -> str | bytes:
        """A batch already encoded in this client's view (a history's, made in the worker process:
        ``server/jobs/readwork.py``) as its next frame, with its ``seq`` and ``missed``."""
        with self._lock:
            missed = self.missed
        seq = self.seq
        self.seq = seq + 1
        return encoded.frame(seq, missed)

    def _stamp(self, item: Queued, missed: int) -> str | bytes:
        """``item`` in this client's view with the next ``seq`` and ``missed``."""
        seq = self.seq
        self.seq = seq + 1
        assert isinstance(item, Batch)
        return item.encode(self.view).frame(seq, missed)
