"""The stream's frames and each client's bounded queue.

A batch is encoded once per session (its rows, events and status as JSON text) and shared
by every client; only ``seq`` and ``missed`` are added per client. Each client has its own
:class:`Subscriber` queue, bounded in batches: when a client reads too slowly the oldest
queued batch is dropped and its rows are added to the client's ``missed`` count, so a slow
or stalled client never slows the loop or the other clients. Message format: ``docs/api.md``.
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


def dumps(obj: Any) -> str:
    """Compact JSON; non-finite floats become null (JSON has no NaN or infinity)."""
    return json.dumps(_finite(obj), separators=(",", ":"), allow_nan=False)


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def rows_json(rows: np.ndarray) -> str:
    """Rows (n x columns, float64) as a JSON array of arrays; NaN and infinities as null.

    Floats are written by ``repr`` (shortest round-trip form), so clients get the exact
    numbers of the log.
    """
    text = json.dumps(rows.tolist(), separators=(",", ":"))
    if "N" in text or "I" in text:
        text = text.replace("-Infinity", "null").replace("Infinity", "null").replace("NaN", "null")
    return text


@dataclass(frozen=True)
class Batch:
    """One batch of a session's stream: rows from ``first_step`` on, pre-encoded."""

    first_step: int
    n_rows: int
    body: str  # the frame's JSON members except "seq" and "missed", without braces

    @staticmethod
    def build(first_step: int, rows: np.ndarray, events: Sequence[dict[str, Any]], status: dict[str, Any]) -> Batch:
        """Encode a batch of ``rows`` (n x columns) with its ``events`` and ``status``."""
        body = f'"type":"batch","first_step":{first_step},"rows":{rows_json(rows)},"events":{dumps(list(events))},"status":{dumps(status)}'
        return Batch(first_step, int(rows.shape[0]), body)


@dataclass(frozen=True)
class Close:
    """Ask the client's sender to close the WebSocket with ``code`` after a final ``message``."""

    code: int
    reason: str
    message: str  # JSON text frame sent before closing


Item = Batch | str | Close


class Subscriber:
    """One client's bounded outgoing queue (thread-safe producers, one asyncio consumer).

    ``limit`` bounds the number of queued batches; other messages (hello, reset, closed) are
    never dropped. ``missed`` counts every row dropped for this client since it connected.
    """

    def __init__(self, limit: int, loop: asyncio.AbstractEventLoop | None = None) -> None:
        self.limit = limit
        self.missed = 0
        self.dropped_batches = 0
        self.seq = 0
        self.closed = False
        self._items: deque[Item] = deque()
        self._n_batches = 0
        self._lock = threading.Lock()
        self._loop = loop or asyncio.get_running_loop()
        self._ready = asyncio.Event()

    def _wake(self) -> None:
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is self._loop:
            self._ready.set()
        else:
            self._loop.call_soon_threadsafe(self._ready.set)

    def offer(self, item: Item) -> None:
        """Queue ``item``; if more than ``limit`` batches wait, drop the oldest and count its rows."""
        with self._lock:
            if self.closed:
                return
            self._items.append(item)
            if isinstance(item, Batch):
                self._n_batches += 1
                while self._n_batches > self.limit:
                    self._drop_oldest_batch()
            elif isinstance(item, Close):
                self.closed = True
        self._wake()

    def _drop_oldest_batch(self) -> None:
        for i, it in enumerate(self._items):
            if isinstance(it, Batch):
                del self._items[i]
                self._n_batches -= 1
                self.missed += it.n_rows
                self.dropped_batches += 1
                return

    def pending(self) -> int:
        """Number of items waiting."""
        with self._lock:
            return len(self._items)

    async def get(self) -> Item:
        """Wait for the next item."""
        while True:
            with self._lock:
                if self._items:
                    item = self._items.popleft()
                    if isinstance(item, Batch):
                        self._n_batches -= 1
                    return item
                self._ready.clear()
            await self._ready.wait()

    def render(self, item: Batch | str) -> str:
        """The text frame for ``item``: a batch gets this client's ``seq`` and ``missed``."""
        if isinstance(item, str):
            return item
        with self._lock:
            missed = self.missed
        frame = f'{{"seq":{self.seq},"missed":{missed},{item.body}}}'
        self.seq += 1
        return frame
