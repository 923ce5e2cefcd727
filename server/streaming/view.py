"""What one stream client asked for: columns, decimation and frame format (``?columns=&max_rate=&format=&dtype=``).

A :class:`StreamView` turns a batch of log rows into the bytes a client gets. Decimation is
**every k-th control step plus the batch's last row**: a row is sent when its step index is
a multiple of ``k = max(1, ceil(1 / (dt max_rate)))`` (``max_rate`` in Hz of *simulation*
time, so the rows sent do not depend on the speed or on how the run is batched), and the
newest row of every batch is always sent, so a client always holds the latest sample.
Events and the status are never decimated. Binary frames are laid out in ``docs/api.md``
(``BINARY_HEADER``, from ``server/streaming/messages.py``, is that layout; ``STATUS_FIELDS`` below the status block's); every
multi-byte number is little-endian. A batch's frame is written from the log by
``server/streaming/codec.py``; ``SEQ_FIELD`` and ``MISSED_FIELD`` pack a client's seq and missed in. :func:`status_from_block`
is the one rule turning a status block back into the Status object; :func:`decode_frame`
reads a frame (for Python clients: the benches).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import orjson

from server.sessions.live_metrics import METRIC_KEYS
from server.streaming.messages import BINARY_HEADER, MAGIC  # the header's layout: its one source
from server.streaming.messages import MISSED_OFFSET as MISSED_OFFSET  # (re-exported)
from server.streaming.messages import SEQ_OFFSET as SEQ_OFFSET
from sim_core.engine import layout as Lo

FORMATS = ("json", "binary")
DTYPES = {"float64": "<f8", "float32": "<f4"}

# The status block: Status's numbers as float64 in this order, NaN standing for null (any
# non-finite value reads as null, as in the JSON frames); "metrics.x" is Status.metrics.x.
# Its strings (state, reason) are in the JSON trailer. One source: the frame writer
# (server/streaming/codec.py), the Status object (server/streaming/status.py), the hello's
# "status_block" (which the page's decoder, web/js/stream.js, reads) and docs/api.md.
STATUS_NUMBERS = (
    "t",
    "step",
    "speed",
    "rtf",
    "lag",
    "jitter",
    "resyncs",
    "saturated",
    "diverged_t",
    "fallen",
    "fallen_t",
    "clients",
)
STATUS_FIELDS = (*STATUS_NUMBERS, *(f"metrics.{k}" for k in METRIC_KEYS))
STATUS_BOOLEANS = ("saturated", "fallen")  # 0 or 1
STATUS_INTEGERS = ("step", "resyncs", "clients", "metrics.samples")
STATUS_ORDER = ("t", "step", "state", *STATUS_NUMBERS[2:8], "reason", *STATUS_NUMBERS[8:], "metrics")  # Status's keys
MAX_RATE_LIMIT = 1e9  # Hz; anything above means "every row"


class StreamQueryError(ValueError):
    """A stream query parameter that cannot be honoured; ``field`` names it."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field
        self.message = message


@dataclass(frozen=True)
class StreamView:
    """One client's choice: ``column_ids`` (positions in ``layout.COLUMNS``), ``max_rate``
    (Hz of simulation time, None: every row), ``fmt`` (json or binary), ``dtype`` (binary values)."""

    column_ids: tuple[int, ...] = tuple(range(len(Lo.COLUMNS)))
    max_rate: float | None = None
    fmt: str = "json"
    dtype: str = "float64"
    # (dt, server.streaming.codec.ViewCodec) for the last control period asked: a cache, not the view's value
    codec_cache: tuple[float, Any] | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def columns(self) -> list[str]:
        """Names of the columns sent, in the order sent."""
        return [Lo.COLUMNS[i] for i in self.column_ids]

    def stride(self, dt: float) -> int:
        """k: every k-th control step is sent (dt is the control period, s)."""
        if self.max_rate is None:
            return 1
        return max(1, math.ceil(1.0 / (dt * self.max_rate) - 1e-9))

    def cache_key(self, dt: float) -> tuple[tuple[int, ...], int, str, str]:
        """Clients with the same key get the same bytes (the encoding is shared)."""
        return (self.column_ids, self.stride(dt), self.fmt, self.dtype)

    def stream_fields(self) -> dict[str, object]:
        """The hello's ``stream``: this view's format, dtype (binary only), max_rate (Hz) and column ids."""
        return {
            "format": self.fmt,
            "dtype": self.dtype if self.fmt == "binary" else None,
            "max_rate": self.max_rate,
            "column_ids": list(self.column_ids),
        }


def status_block_fields() -> dict[str, list[str]]:
    """The hello's ``status_block``: what a client needs to read the binary frames' status block."""
    return {"fields": list(STATUS_FIELDS), "booleans": list(STATUS_BOOLEANS), "integers": list(STATUS_INTEGERS)}


_N_TOP = len(STATUS_NUMBERS)
_N_FIELDS = len(STATUS_FIELDS)
_INT_AT = tuple(STATUS_FIELDS.index(f) for f in STATUS_INTEGERS)
_BOOL_AT = tuple(STATUS_FIELDS.index(f) for f in STATUS_BOOLEANS)
_STRINGS = ("state", "reason")  # after the numbers in status_from_block's list
_TOP_AT = tuple(
    (key, _N_FIELDS + _STRINGS.index(key) if key in _STRINGS else STATUS_FIELDS.index(key)) for key in STATUS_ORDER[:-1]
)
_METRIC_NAMES = tuple(f[len("metrics.") :] for f in STATUS_FIELDS[_N_TOP:])


def status_from_block(values: Sequence[float], state: str, reason: str | None) -> dict[str, Any]:
    """The Status object (``docs/api.md``) of a status block's ``values`` (``STATUS_FIELDS``'
    order) and its strings: non-finite -> None, booleans and integers typed, and metrics
    ``{"samples": 0}`` before the first step."""
    if len(values) != _N_FIELDS:
        raise ValueError(f"a status block holds {_N_FIELDS} values, not {len(values)}")
    vals: list[Any] = [v if math.isfinite(v) else None for v in values]
    for i in _INT_AT:
        if vals[i] is not None:
            vals[i] = int(vals[i])
    for i in _BOOL_AT:
        if vals[i] is not None:
            vals[i] = bool(vals[i])
    vals.append(state)
    vals.append(reason)
    out = {key: vals[i] for key, i in _TOP_AT}
    out["metrics"] = dict(zip(_METRIC_NAMES, vals[_N_TOP:_N_FIELDS], strict=True)) if vals[_N_TOP] else {"samples": 0}
    return out


def decode_frame(frame: bytes, names: Sequence[str] = Lo.COLUMNS) -> dict[str, Any]:
    """A binary batch frame (``docs/api.md``) as ``{"seq", "first_step", "steps", "missed",
    "stride", "n", "cols": {name: values}, "events", "status", "meta"}`` (``status``: None
    when the frame has no status block; ``meta``: the trailer). Raises ValueError on a frame
    that is not one."""
    if len(frame) < BINARY_HEADER.size:
        raise ValueError("a binary frame is at least a header long")
    magic, header_bytes, size, _, seq, n, first_step, steps, missed, stride, n_cols, n_status, meta_bytes = (
        BINARY_HEADER.unpack_from(frame, 0)
    )
    if magic != MAGIC:
        raise ValueError(f"not a stream batch frame: magic {magic!r}, not {MAGIC!r}")
    if size not in (4, 8) or len(frame) != header_bytes + n * n_cols * size + meta_bytes:
        raise ValueError("the frame's sizes do not add up")
    ids = struct.unpack_from(f"<{n_cols}H", frame, BINARY_HEADER.size)
    block = struct.unpack_from(f"<{n_status}d", frame, header_bytes - 8 * n_status)
    dtype = DTYPES["float64" if size == 8 else "float32"]
    values = np.frombuffer(frame, dtype=dtype, count=n * n_cols, offset=header_bytes).reshape(n_cols, n)
    meta = orjson.loads(frame[header_bytes + n * n_cols * size :])
    status = None
    if n_status:
        status = status_from_block(block, meta["state"], meta["reason"])
    return {
        "seq": seq,
        "first_step": first_step,
        "steps": steps,
        "missed": missed,
        "stride": stride,
        "n": n,
        "cols": {names[i] if i < len(names) else f"#{i}": values[j] for j, i in enumerate(ids)},
        "events": meta.get("events", []) if n_status else [],
        "status": status,
        "meta": meta,
    }


def kept_rows(first_step: int, n_rows: int, stride: int) -> np.ndarray:
    """Positions (0-based in the batch) of the rows sent: steps that are multiples of ``stride``, plus the last."""
    if n_rows == 0:
        return np.arange(0, dtype=np.intp)
    if stride == 1:
        return np.arange(n_rows, dtype=np.intp)
    start = (-first_step) % stride
    idx = np.arange(start, n_rows, stride, dtype=np.intp)
    if idx.size == 0 or idx[-1] != n_rows - 1:
        idx = np.append(idx, n_rows - 1)
    return idx


def kept_count(first_step: int, n_rows: int, stride: int) -> int:
    """How many rows :func:`kept_rows` keeps (without making the array)."""
    if n_rows == 0 or stride == 1:
        return n_rows
    start = (-first_step) % stride
    n = 0 if start >= n_rows else (n_rows - 1 - start) // stride + 1
    last_kept = start + (n - 1) * stride
    return n + (0 if n and last_kept == n_rows - 1 else 1)


@lru_cache(maxsize=256)
def _layout(column_ids: tuple[int, ...], dtype: str) -> tuple[bytes, int, int]:
    """(the column ids as the header writes them, header bytes with its padding, bytes per value)."""
    ids = np.asarray(column_ids, dtype="<u2").tobytes()
    header_bytes = BINARY_HEADER.size + len(ids)
    return ids, header_bytes + (-header_bytes) % 8, 8 if dtype == "float64" else 4


def _frame(
    first_step: int, steps: int, stride: int, n_rows: int, column_ids: Sequence[int], dtype: str, meta: bytes
) -> tuple[bytearray, np.ndarray]:
    """A frame's buffer with its header, ids and meta written, and a view of its values (columns x rows)."""
    n_cols = len(column_ids)
    ids, header_bytes, size = _layout(tuple(column_ids), dtype)
    data_bytes = n_rows * n_cols * size
    out = bytearray(header_bytes + data_bytes + len(meta))
    BINARY_HEADER.pack_into(
        out, 0, MAGIC, header_bytes, size, 0, 0, n_rows, first_step, steps, 0, stride, n_cols, 0, len(meta)
    )
    out[BINARY_HEADER.size : BINARY_HEADER.size + len(ids)] = ids
    out[header_bytes + data_bytes :] = meta
    values = np.frombuffer(out, dtype=DTYPES[dtype], count=n_rows * n_cols, offset=header_bytes)
    return out, values.reshape(n_cols, n_rows)


def binary_frame(
    first_step: int, steps: int, stride: int, values: np.ndarray, column_ids: Sequence[int], dtype: str, meta: bytes
) -> bytes:
    """A binary batch frame with seq = missed = 0 (see :func:`stamp`); ``values`` is the rows
    sent x ``column_ids`` (copied once, transposed, into the frame)."""
    out, cols = _frame(first_step, steps, stride, values.shape[0], column_ids, dtype, meta)
    cols[:] = values.T
    return bytes(out)


# a frame's per-client fields: seq at SEQ_OFFSET, missed at MISSED_OFFSET (the last of the header's first 40 bytes)
SEQ_FIELD = struct.Struct("<I")
MISSED_FIELD = struct.Struct("<Q")


def _single(params: Mapping[str, list[str]], name: str) -> str | None:
    values = params.get(name) or []
    if len(values) > 1:
        raise StreamQueryError(name, f"{name} is given {len(values)} times; give it once")
    return values[0] if values else None


def parse_view(params: Mapping[str, list[str]]) -> StreamView:
    """The view a stream URL's query asks for (``params``: name -> every value given).

    Raises :class:`StreamQueryError` naming the parameter: an unknown or repeated column, a
    rate that is not a finite number > 0, an unknown format or dtype, a dtype without binary.
    """
    cols_text = _single(params, "columns")
    ids: tuple[int, ...] = tuple(range(len(Lo.COLUMNS)))
    if cols_text is not None:
        names = [c.strip() for c in cols_text.split(",")]
        if not names or any(not c for c in names):
            raise StreamQueryError("columns", "columns must be a comma-separated list of column names")
        chosen: list[int] = []
        for name in names:
            if name not in Lo.L:
                raise StreamQueryError(
                    "columns", f"unknown column {name[:40]!r}; the columns are {', '.join(Lo.COLUMNS)}"
                )
            if Lo.L[name] in chosen:
                raise StreamQueryError("columns", f"column {name!r} is listed twice")
            chosen.append(Lo.L[name])
        ids = tuple(chosen)
    rate_text = _single(params, "max_rate")
    max_rate: float | None = None
    if rate_text is not None:
        try:
            max_rate = float(rate_text)
        except ValueError:
            raise StreamQueryError("max_rate", f"max_rate must be a number of Hz, not {rate_text[:40]!r}") from None
        if not math.isfinite(max_rate) or max_rate <= 0:
            raise StreamQueryError("max_rate", f"max_rate must be a finite number of Hz > 0, not {rate_text[:40]!r}")
        if max_rate >= MAX_RATE_LIMIT:
            max_rate = None
    fmt = _single(params, "format") or "json"
    if fmt not in FORMATS:
        raise StreamQueryError("format", f"format must be one of {', '.join(FORMATS)}, not {fmt[:40]!r}")
    dtype_text = _single(params, "dtype")
    if dtype_text is not None and fmt != "binary":
        raise StreamQueryError("dtype", "dtype applies to format=binary only")
    dtype = dtype_text or "float64"
    if dtype not in DTYPES:
        raise StreamQueryError("dtype", f"dtype must be one of {', '.join(DTYPES)}, not {dtype[:40]!r}")
    return StreamView(column_ids=ids, max_rate=max_rate, fmt=fmt, dtype=dtype)
