"""A worker process's part of heavy reads: rows decimated, a stored run read from its library file and formatted (JSON, CSV, binary, .mat).

Every function here runs in the formatting process of ``server/jobs/heavy.py`` (submitted with
picklable arguments), so that neither the decoding of a stored run's blocks nor the formatting
of its text holds the lab process's GIL. A stored run is read straight from the library file
(SQLite in WAL mode: readers never block the lab's writer), one connection per worker process.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterable, Iterator, Sequence
from typing import Any, NamedTuple

import numpy as np

from server.jobs.libfiles import library
from server.jobs.systemcsv import table_names, table_rows
from server.runs.recorder import time_slice
from server.sessions.clients import History
from server.streaming.queue import Encoded, dumps, rows_json
from server.streaming.view import StreamView, binary_frame
from server.view3d.recording import GridPart, on_grid
from sim_core.engine import layout as Lo
from sim_core.io.logcsv import rows_to_csv
from sim_core.io.matio import save_log
from sim_core.runlib.damage import reading


class Decimator:
    """The rows with t0 <= t <= t1 (s) whose step is a multiple of ``stride``, fed block by block;
    remembers the last such row (a decimated answer ends with it even off the grid)."""

    def __init__(self, stride: int, t_col: int, t0: float | None, t1: float | None) -> None:
        self.stride, self.t_col, self.t0, self.t1 = stride, t_col, t0, t1
        self.last: tuple[int, np.ndarray] | None = None  # (step, 1 x columns) of the last row fed
        self.last_taken = False  # ... and whether it is on the grid (answered already)

    def feed(self, block_step: int, block: np.ndarray) -> tuple[int, np.ndarray] | None:
        """(first step, rows on the grid) of one block (None: none of them)."""
        lo, hi = time_slice(block, self.t_col, self.t0, self.t1)
        rows, step = block[lo:hi], block_step + lo
        if rows.shape[0] == 0:
            return None
        idx = np.arange((-step) % self.stride, rows.shape[0], self.stride)
        self.last = (step + rows.shape[0] - 1, rows[-1:].copy())
        self.last_taken = idx.size > 0 and idx[-1] == rows.shape[0] - 1
        return (step + int(idx[0]), rows[idx]) if idx.size else None

    def tail(self) -> tuple[int, np.ndarray] | None:
        """The last row fed when it is off the grid (None: on it, or no row)."""
        return None if self.last is None or self.last_taken else self.last


def iter_decimated(
    blocks: Iterable[tuple[int, np.ndarray]], stride: int, t_col: int, t0: float | None, t1: float | None
) -> Iterator[tuple[int, np.ndarray]]:
    """``(first step, rows)`` parts of ``blocks`` on the grid of :class:`Decimator`, then the last row."""
    decimator = Decimator(stride, t_col, t0, t1)
    for block_step, block in blocks:
        part = decimator.feed(block_step, block)
        if part is not None:
            yield part
    tail = decimator.tail()
    if tail is not None:
        yield tail


def decimated(
    blocks: Iterable[tuple[int, np.ndarray]], stride: int, t_col: int, t0: float | None, t1: float | None
) -> tuple[int | None, np.ndarray]:
    """(first step answered, rows) of :func:`iter_decimated` as one array."""
    parts = list(iter_decimated(blocks, stride, t_col, t0, t1))
    width = parts[0][1].shape[1] if parts else 0
    first = parts[0][0] if parts else None
    return first, (np.concatenate([rows for _s, rows in parts]) if parts else np.empty((0, width)))


def json_items(rows: np.ndarray) -> str:
    """Rows as the items of a JSON array of arrays, without its brackets ("" for no rows)."""
    return rows_json(np.ascontiguousarray(rows))[1:-1]


class Piece(NamedTuple):
    """Formatted rows of a rows answer: their JSON items, first step and count, and the step and
    JSON of the last row read when it is off the grid (None, "": on it or no row)."""

    text: str
    first: int | None
    n: int
    last_step: int | None = None
    last_text: str = ""


def json_piece(step: int, rows: np.ndarray) -> Piece:
    """One part of rows (from ``step``) as a :class:`Piece`."""
    return Piece(json_items(rows), step, rows.shape[0], step)  # (later rows: no earlier tail is the last)


class RunSpan(NamedTuple):
    """Steps ``a..b-1`` of the stored run ``run_id`` in the library file ``path``: ``names``
    (``t`` first when ``drop_t``: read for the time window, not answered)."""

    path: str
    run_id: str
    a: int
    b: int
    names: Sequence[str]
    drop_t: bool = False


def _blocks(span: RunSpan) -> Iterator[tuple[int, np.ndarray]]:
    return library(span.path).iter_rows(span.run_id, span.a, span.b, list(span.names))


def run_piece(span: RunSpan, stride: int, t0: float | None, t1: float | None) -> Piece:
    """A stored run's rows of ``span`` decimated on the grid of ``stride``, as a :class:`Piece`."""
    decimator = Decimator(stride, 0, t0, t1)
    parts = [p for block in _blocks(span) if (p := decimator.feed(*block)) is not None]
    cut = slice(1 if span.drop_t else 0, None)
    rows = np.concatenate([r for _s, r in parts])[:, cut] if parts else np.empty((0, 0))
    tail = decimator.tail()
    last_step = decimator.last[0] if decimator.last is not None else None
    return Piece(
        json_items(rows) if parts else "",
        parts[0][0] if parts else None,
        rows.shape[0] if parts else 0,
        last_step,
        json_items(tail[1][:, cut]) if tail is not None else "",
    )


def frame_of(
    first: int | None, rows: np.ndarray, *, a: int, b: int, stride: int, names: Sequence[str], meta: dict[str, Any]
) -> bytes:
    """The binary frame of a rows answer (``docs/api.md``, "Binary frames")."""
    ids = [Lo.L[c] for c in names]
    values = rows.reshape(-1, len(names))
    return binary_frame(
        first if first is not None else a, max(0, b - a), stride, values, ids, "float64", dumps(meta).encode()
    )


def run_frame(
    span: RunSpan | None,
    stride: int,
    t0: float | None,
    t1: float | None,
    meta: dict[str, Any],
    newer: Sequence[tuple[int, np.ndarray]] = (),
    *,
    a: int | None = None,
    b: int | None = None,
    names: Sequence[str] | None = None,
) -> bytes:
    """One binary frame of steps ``a..b-1`` (default: ``span``'s): a stored run's rows of ``span``
    (None: none) read, checked (a damaged run: ``DamagedRunError``) and decimated on the grid of
    ``stride`` here, followed by ``newer``, a session's in-memory rows after them already decimated
    on that grid (``iter_decimated``: with their own last row); ``names``: the frame's columns
    (default: ``span``'s answered ones)."""
    parts: list[tuple[int, np.ndarray]] = []
    if span is not None:
        decimator = Decimator(stride, 0, t0, t1)
        with reading(span.run_id):
            parts = [p for block in _blocks(span) if (p := decimator.feed(*block)) is not None]
        tail = decimator.tail()
        if tail is not None and not newer:  # (the last row of all is in ``newer`` when it has rows)
            parts.append(tail)
        if span.drop_t:
            parts = [(step, rows[:, 1:]) for step, rows in parts]
    parts.extend(newer)
    if names is None:
        assert span is not None
        names = list(span.names)[1:] if span.drop_t else list(span.names)
    first = parts[0][0] if parts else None
    rows = np.concatenate([r for _s, r in parts]) if parts else np.empty((0, len(names)))
    a = span.a if a is None and span is not None else a
    b = span.b if b is None and span is not None else b
    assert a is not None and b is not None
    return frame_of(first, rows, a=a, b=b, stride=stride, names=names, meta=meta)


def run_grid(span: RunSpan, first_step: int, stride: int) -> GridPart:
    """A stored run's rows of ``span`` on a recording's grid (``server/view3d/recording.py``),
    read and checked here (a damaged run: ``DamagedRunError``)."""
    with reading(span.run_id):
        return on_grid(_blocks(span), first_step, stride)


def run_csv_text(span: RunSpan, t0: float | None = None, t1: float | None = None, system: str | None = None) -> str:
    """A stored run's rows of ``span`` (every column) with t0 <= t <= t1 s as CSV lines without
    header, in the export's columns for ``system`` (``server/jobs/systemcsv.py``; None: the IWIP's)."""
    parts = [rows[slice(*time_slice(rows, Lo.L_T, t0, t1))] for _s, rows in _blocks(span)]
    return rows_to_csv(table_rows(np.concatenate(parts), system)) if parts else ""


def run_replay_text(path: str, run_id: str) -> str:
    """A stored run's replay document as the download's JSON text (indented); a damaged run
    raises :class:`~sim_core.runlib.damage.DamagedRunError` (409 in the lab)."""
    with reading(run_id):
        return json.dumps(library(path).replay_document(run_id), indent=1)


def mat_bytes(log: np.ndarray, meta: dict[str, Any], system: str | None = None) -> bytes:
    """The .mat file of ``log`` (rows of every log column) with ``meta``, one variable per export
    column for ``system`` (``server/jobs/systemcsv.py``: the CSV's columns; None: the IWIP's)."""
    buf = io.BytesIO()
    save_log(buf, table_rows(log, system), table_names(system), meta)
    return buf.getvalue()


def run_mat_bytes(
    path: str,
    run_id: str,
    meta: dict[str, Any],
    newer: np.ndarray | None = None,
    stop_step: int | None = None,
    system: str | None = None,
) -> bytes:
    """A stored run's .mat file (its stored rows before ``stop_step``, default all, then ``newer``:
    a session's in-memory rows after them, every column; ``system``: :func:`mat_bytes`'s), the
    stored rows decoded here; a damaged run raises :class:`~sim_core.runlib.damage.DamagedRunError`
    (409 in the lab)."""
    with reading(run_id):
        log = library(path).rows(run_id, 0, stop_step)
    return mat_bytes(log if newer is None else np.concatenate([log, newer]), meta, system)


def history_frames(past: History, view: tuple[tuple[int, ...], float | None, str, str], chunk: int) -> list[Encoded]:
    """A part of a stream client's history (``History.groups``) as its batches of at most ``chunk``
    rows encoded in ``view`` (its column ids, max rate in Hz, format, dtype): the bodies, without
    the client's ``seq`` and ``missed`` (``Subscriber.render_encoded`` adds them)."""
    stream_view = StreamView(*view)
    return [batch.encode(stream_view) for batch in past.batches(chunk)]
