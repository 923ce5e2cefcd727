"""What every frame of one stream view shares, and the binary frame written in one compiled call.

- :class:`ViewCodec`: what depends only on a view and the control period (the stride, the
  columns, the binary header's fixed part), made once and shared by every equal view, so a
  batch caches its encodings by codec identity and no column tuple is hashed per call.
- :func:`write_log_frame`: a binary batch frame (layout: ``server/streaming/messages.py``, ``docs/api.md``)
  from a batch's log rows: header, the status block (``server/streaming/status.py``), the kept
  values gathered and converted, and the JSON trailer written into one buffer by one compiled pass (compiled at import or loaded from
  numba's cache, so the first tick compiles nothing; a large frame's without the GIL), then
  one copy into ``bytes``.
"""

from __future__ import annotations

import threading
import weakref
from typing import Any

import numpy as np
from numba import njit, types

from server.streaming.messages import BINARY_HEADER, HEADER_OFFSETS, MAGIC
from server.streaming.view import STATUS_FIELDS, StreamView, kept_count
from sim_core.engine import layout as Lo

# Every platform numba compiles for is little-endian, so the kernel's native floats are the
# frame's little-endian ones; the integers it writes byte by byte.
_SIG = types.void(
    types.uint8[::1],  # out: the whole frame
    types.uint8[::1],  # head: the view's header (H bytes, the per-batch fields zero)
    types.float64[:, :],  # rows: the batch's log rows (steps x every column)
    types.int64,  # first_step
    types.int64,  # n: rows kept
    types.Bytes(types.uint8, 1, "C", readonly=True),  # meta: the JSON trailer
    types.float64[::1],  # status: the status block (server/streaming/status.py)
)
_SIGS = [_SIG, types.void(*_SIG.args[:2], types.float64[:, ::1], *_SIG.args[3:])]  # any 2-D view; C-contiguous
N_STATUS = len(STATUS_FIELDS)
# the header's offsets the compiled writer reads and writes (server/streaming/messages.py; frozen at compile)
_VALUE_BYTES = HEADER_OFFSETS["value_bytes"]
_N_ROWS = HEADER_OFFSETS["n_rows"]
_FIRST_STEP = HEADER_OFFSETS["first_step"]
_STEPS = HEADER_OFFSETS["steps"]
_STRIDE = HEADER_OFFSETS["stride"]
_N_COLS = HEADER_OFFSETS["n_cols"]
_N_STATUS = HEADER_OFFSETS["n_status"]
_META_BYTES = HEADER_OFFSETS["meta_bytes"]
_IDS = HEADER_OFFSETS["column_ids"]
NOGIL_BYTES = 1 << 16  # frames with more value bytes are written without the GIL (history batches)


@njit(cache=True, nogil=True, inline="always")
def head_layout(head: Any) -> tuple[Any, Any, Any, Any]:
    """(value bytes, stride, columns, status values) read from a view's header ``head`` (uint8)."""
    size = np.int64(head[_VALUE_BYTES])
    stride = (
        np.int64(head[_STRIDE])
        | np.int64(head[_STRIDE + 1]) << 8
        | np.int64(head[_STRIDE + 2]) << 16
        | np.int64(head[_STRIDE + 3]) << 24
    )
    n_cols = np.int64(head[_N_COLS]) | np.int64(head[_N_COLS + 1]) << 8
    n_status = np.int64(head[_N_STATUS]) | np.int64(head[_N_STATUS + 1]) << 8
    return size, stride, n_cols, n_status


@njit(cache=True, nogil=True, inline="always")
def kept_of(first_step: int, steps: int, stride: int) -> int:
    """Rows a batch of ``steps`` rows from ``first_step`` keeps with ``stride`` (``kept_count``,
    in compiled code): the steps that are multiples of ``stride``, and the batch's last row."""
    start = (stride - first_step % stride) % stride
    regular = 0 if start >= steps else (steps - 1 - start) // stride + 1
    return regular + (0 if steps == 0 or (regular and start + (regular - 1) * stride == steps - 1) else 1)


@njit(cache=True, nogil=True, inline="always")
def _fill(out: Any, head: Any, rows: Any, first_step: int, n: int, meta: Any, status: Any) -> None:
    """Fill ``out`` (exactly the frame's size) with ``head``, then this batch's per-batch header
    fields, its status block ``status``, the kept rows' values of the header's columns
    (column-major) and ``meta``."""
    h = head.shape[0]
    steps = rows.shape[0]
    size, stride, n_cols, n_status = head_layout(head)
    if (n_status and n_status != status.shape[0]) or h % 8 or h < _IDS + 2 * n_cols + 8 * n_status:
        raise ValueError("the header's status block is not the status's")
    m = len(meta)
    start = (stride - first_step % stride) % stride  # the first kept row: its step is a multiple of stride
    end = h + n * n_cols * size
    if n != kept_of(first_step, steps, stride) or out.shape[0] != end + m:  # goes out of bounds
        raise ValueError("the frame's buffer does not fit its rows")
    for j in range(n_cols):
        if (np.int64(head[_IDS + 2 * j]) | np.int64(head[_IDS + 1 + 2 * j]) << 8) >= rows.shape[1]:
            raise ValueError("a column id is not a column of the rows")
    out[:h] = head
    for i in range(4):
        out[_N_ROWS + i] = (n >> (8 * i)) & 0xFF
        out[_META_BYTES + i] = (m >> (8 * i)) & 0xFF
    for i in range(8):
        out[_FIRST_STEP + i] = (first_step >> (8 * i)) & 0xFF
        out[_STEPS + i] = (steps >> (8 * i)) & 0xFF
    if n_status:
        out[h - 8 * n_status : h].view(np.float64)[:] = status
    if n > 0:  # rows start, start + stride, ... and the batch's last row, last (kept_rows)
        if size == 8:
            _gather(out[h:end].view(np.float64), head, rows, start, stride, steps, n, n_cols)
        else:
            _gather(out[h:end].view(np.float32), head, rows, start, stride, steps, n, n_cols)
    out[end:] = np.frombuffer(meta, np.uint8)


@njit(cache=True, inline="always")
def _gather(values: Any, head: Any, rows: Any, start: Any, stride: Any, steps: int, n: int, n_cols: Any) -> None:
    """The kept rows of the header's columns into ``values`` (float64 or float32), column by column."""
    for j in range(n_cols):
        col = np.int64(head[_IDS + 2 * j]) | np.int64(head[_IDS + 1 + 2 * j]) << 8
        for i in range(n - 1):
            values[j * n + i] = rows[start + i * stride, col]
        values[j * n + n - 1] = rows[steps - 1, col]


# eager (compiled, or loaded from the cache, at import): no tick compiles. A live batch's frame
# (a few kB, under a microsecond) keeps the GIL: releasing it would only let another thread
# take it for up to the switch interval; a history batch's releases it.
@njit(_SIGS, cache=True)
def _write_frame(out: Any, head: Any, rows: Any, first_step: int, n: int, meta: Any, status: Any) -> None:
    """:func:`_fill`, holding the GIL."""
    _fill(out, head, rows, first_step, n, meta, status)


@njit(_SIGS, cache=True, nogil=True)
def _write_frame_nogil(out: Any, head: Any, rows: Any, first_step: int, n: int, meta: Any, status: Any) -> None:
    """:func:`_fill`, without the GIL."""
    _fill(out, head, rows, first_step, n, meta, status)


class ViewCodec:
    """What the frames of views with the same ``key`` (column ids, stride, format, dtype) share.

    ``stride`` is k (rows kept: ``server/streaming/view.py``); ``column_list`` the column ids as a
    list (None: every column, in order); for binary, ``head`` is the header (``header_bytes``
    long, its status block included; at ``head_address``) with its per-batch and per-client fields zero, ``value_bytes``
    8 (float64) or 4 (float32).
    """

    __slots__ = (
        "__weakref__",
        "binary",
        "column_ids",
        "column_list",
        "head",
        "header_bytes",
        "key",
        "row_bytes",
        "stride",
        "value_bytes",
    )

    def __init__(self, key: tuple[tuple[int, ...], int, str, str], n_all_columns: int) -> None:
        column_ids, stride, fmt, dtype = key
        self.key = key
        self.column_ids = column_ids
        self.stride = stride
        self.binary = fmt == "binary"
        self.column_list: list[int] | None = (
            None if column_ids == tuple(range(n_all_columns)) else [int(i) for i in column_ids]
        )
        self.value_bytes = 8 if dtype == "float64" else 4
        ids = np.asarray(column_ids, dtype="<u2").tobytes()
        header_bytes = BINARY_HEADER.size + len(ids)
        header_bytes += (-header_bytes) % 8 + 8 * N_STATUS  # the ids, padded, then the status block
        head = bytearray(header_bytes)
        BINARY_HEADER.pack_into(
            head, 0, MAGIC, header_bytes, self.value_bytes, 0, 0, 0, 0, 0, 0, stride, len(column_ids), N_STATUS, 0
        )
        head[BINARY_HEADER.size : BINARY_HEADER.size + len(ids)] = ids
        self.head = np.frombuffer(bytes(head), dtype=np.uint8).copy()
        self.header_bytes = header_bytes
        self.row_bytes = len(column_ids) * self.value_bytes  # bytes of one kept row's values

    def kept(self, first_step: int, steps: int) -> int:
        """Rows a batch of ``steps`` rows from ``first_step`` sends in this view."""
        return steps if self.stride == 1 else kept_count(first_step, steps, self.stride)


_FLOAT64 = np.dtype(np.float64)
_UINT8 = np.dtype(np.uint8)
_codecs: weakref.WeakValueDictionary[tuple[tuple[int, ...], int, str, str], ViewCodec] = weakref.WeakValueDictionary()
_codecs_lock = threading.Lock()


def codec_for(view: StreamView, dt: float) -> ViewCodec:
    """The codec of ``view`` for control period ``dt`` (s): kept on the view for its last dt,
    and the same object for every equal view while one holds it (bounded by the live views)."""
    cached = view.codec_cache
    if cached is not None and cached[0] == dt:
        return cached[1]
    key = view.cache_key(dt)
    with _codecs_lock:
        codec = _codecs.get(key)
        if codec is None:
            codec = ViewCodec(key, len(Lo.COLUMNS))
            _codecs[key] = codec
    object.__setattr__(view, "codec_cache", (dt, codec))  # a cache, not part of the (frozen) view's value
    return codec


def write_log_frame(
    codec: ViewCodec,
    first_step: int,
    rows: np.ndarray,
    meta: bytes,
    status: np.ndarray,
) -> tuple[int, bytes]:
    """(rows kept, the binary batch frame with seq = missed = 0) of log ``rows`` (steps x every
    column, from step ``first_step``) in ``codec``'s view, with the JSON trailer ``meta`` and the
    status block ``status`` (``server/streaming/status.py``)."""
    if rows.dtype != _FLOAT64:
        rows = rows.astype(_FLOAT64)
    steps = rows.shape[0]
    n = steps if codec.stride == 1 else kept_count(first_step, steps, codec.stride)
    out = np.empty(codec.header_bytes + n * codec.row_bytes + len(meta), _UINT8)
    (_write_frame if n * codec.row_bytes <= NOGIL_BYTES else _write_frame_nogil)(
        out, codec.head, rows, first_step, n, meta, status
    )
    return n, out.tobytes()
