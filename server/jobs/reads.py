"""Heavy reads (rows, CSV and .mat exports, replay documents), the lab's side: a job slot, a size bound, the answer streamed from the worker process.

A read whose answer may pass :data:`HEAVY_READ_BYTES` holds a slot of the server's global job
cap (``server/jobs/pool.py``, ``IWIP_MAX_JOBS``) for as long as it is being sent; one more is
refused with 429 and a ``Retry-After``. What it answers is made by the formatting process of
``server/jobs/heavy.py`` (``server/jobs/readwork.py``: a stored run read from its library
file, decoded, decimated and formatted there; a session's in-memory rows copied there in
parts of at most 4096 rows) and streamed, so the lab process holds at most
``heavy.AHEAD + 1`` parts and their text per request (binary rows: one frame; .mat: one log
and file, bounded by the session log budget).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
from fastapi import HTTPException, status
from fastapi.responses import StreamingResponse
from starlette.types import Receive, Scope, Send

from server.jobs.heavy import iter_offloaded
from server.jobs.pool import JobPool, Slot
from server.jobs.readwork import Piece, RunSpan, history_frames, json_piece, run_csv_text, run_grid, run_piece
from server.sessions.clients import History
from server.streaming.queue import Encoded, dumps
from server.streaming.view import StreamView
from server.view3d.recording import GridPart

HEAVY_READ_BYTES = 4 * 2**20  # B: a read whose answer may be larger takes a job slot
TEXT_VALUE_BYTES = 25  # B one value may take in JSON or CSV ("-1.2345678901234567e-308,")
BINARY_VALUE_BYTES = 8  # B one value takes in a binary frame (float64)
PIECE_ROWS = 4096  # rows of a stored run one worker call reads (and, decimated, formats): about 1 MB


def answer_bytes(rows: int, columns: int, fmt: str) -> int:
    """The most bytes an answer of ``rows`` x ``columns`` values takes in ``fmt`` (json, csv, binary, mat)."""
    per_value = BINARY_VALUE_BYTES if fmt in ("binary", "mat") else TEXT_VALUE_BYTES
    return rows * columns * per_value


def take_slot(jobs: JobPool, rows: int, columns: int, fmt: str) -> Slot | None:
    """A ``read`` slot of the job cap for an answer that may pass :data:`HEAVY_READ_BYTES`
    (BusyError, 429 with Retry-After, at the cap); None for a small one (no slot needed)."""
    if answer_bytes(rows, columns, fmt) <= HEAVY_READ_BYTES:
        return None
    return jobs.acquire("read")


def check_rows(rows: int, limit: int, what: str) -> None:
    """413 naming ``IWIP_MAX_READ_ROWS`` when ``what`` holds more than ``limit`` rows."""
    if rows > limit:
        raise HTTPException(
            status.HTTP_413_CONTENT_TOO_LARGE,
            f"{what} holds {rows:,} rows, beyond the limit of {limit:,} rows of one export (IWIP_MAX_READ_ROWS); "
            "export a shorter time window (t0, t1)",
        )


class HeldStream(StreamingResponse):
    """A streamed answer that gives its job slot (None: none) back however it ends: sent whole,
    failed, or its client gone mid-answer (the slot goes back then, not when the chunks still
    in flight are collected)."""

    def __init__(self, content: Iterable[Any], jobs: JobPool, slot: Slot | None, **kwargs: Any) -> None:
        super().__init__(content, **kwargs)
        self.jobs, self.slot = jobs, slot

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            if self.slot is not None:
                self.jobs.release(self.slot)


def iter_rows_json(head: dict[str, Any], pieces: Iterable[Piece], default_first: int) -> Iterator[str]:
    """A Rows answer as text chunks: ``head``'s fields, ``"rows"`` (every piece's rows, then the
    last piece's off-grid last row), then ``first_step`` (of the first row; no row:
    ``default_first``) and ``n_rows``, known once the pieces are read."""
    yield dumps(head)[:-1] + ',"rows":['
    sep, first, n = "", None, 0
    tail: tuple[int, str] | None = None
    for piece in pieces:
        if piece.n:
            yield sep + piece.text
            sep, n = ",", n + piece.n
            first = piece.first if first is None else first
        if piece.last_step is not None:
            tail = (piece.last_step, piece.last_text)
    if tail is not None and tail[1]:
        yield sep + tail[1]
        n += 1
        first = tail[0] if first is None else first
    yield "]," + dumps({"first_step": first if first is not None else default_first, "n_rows": n})[1:]


def session_pieces(parts: Iterable[tuple[int, np.ndarray]]) -> Iterator[Piece]:
    """Decimated parts of a session's rows as pieces, formatted in the worker process."""
    return iter_offloaded(json_piece, parts)


def run_pieces(span: RunSpan, stride: int, t0: float | None, t1: float | None) -> Iterator[Piece]:
    """A stored run's rows over ``span`` as pieces, each of at most ``PIECE_ROWS`` rows read,
    decimated and formatted in the worker process."""
    return iter_offloaded(run_piece, ((s, stride, t0, t1) for s in _spans(span, PIECE_ROWS * stride)))


def run_csv_lines(
    span: RunSpan, t0: float | None = None, t1: float | None = None, system: str | None = None
) -> Iterator[str]:
    """A stored run's CSV lines (no header) with t0 <= t <= t1 s in the export's columns for
    ``system`` (``server/jobs/systemcsv.py``), ``PIECE_ROWS`` steps at a time read and formatted
    in the worker process."""
    return iter_offloaded(run_csv_text, ((s, t0, t1, system) for s in _spans(span, PIECE_ROWS)))


def run_grid_parts(span: RunSpan, first_step: int, stride: int) -> Iterator[GridPart]:
    """A stored run's rows over ``span`` on a recording's grid (``server/view3d/recording.py``),
    ``PIECE_ROWS`` grid rows read and decimated per call in the worker process."""
    return iter_offloaded(run_grid, ((s, first_step, stride) for s in _spans(span, PIECE_ROWS * stride)))


def _spans(span: RunSpan, steps: int) -> Iterator[RunSpan]:
    """``span`` in consecutive parts of ``steps`` steps (the last shorter)."""
    return (span._replace(a=a, b=min(span.b, a + steps)) for a in range(span.a, span.b, steps))


def history_slot(jobs: JobPool, rows: int, view: StreamView, dt: float) -> Slot | None:
    """A ``read`` slot for a stream client's history of ``rows`` rows in ``view`` (dt: the control
    period, s) when it may pass :data:`HEAVY_READ_BYTES` (BusyError, 429, at the cap; None: small)."""
    return take_slot(jobs, -(-rows // view.stride(dt)), len(view.column_ids), view.fmt)


def encoded_history(past: History, view: StreamView, chunk: int) -> Iterator[list[Encoded]]:
    """A stream client's history as its batches of at most ``chunk`` rows, encoded in ``view`` by
    the worker process, ``PIECE_ROWS`` rows (rounded to whole batches) per call and ``heavy.AHEAD``
    calls ahead, one list of batches per call: the lab holds the history's rows (a copy, at most
    ``history_rows`` x 29 x 8 B) and at most ``AHEAD + 1`` calls' frames. Iterate off the event
    loop (it waits for the worker)."""
    part = max(1, PIECE_ROWS // chunk) * chunk
    fields = (view.column_ids, view.max_rate, view.fmt, view.dtype)
    return iter_offloaded(history_frames, ((group, fields, chunk) for group in past.groups(part)))
