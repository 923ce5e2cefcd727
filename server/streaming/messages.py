"""Every message the stream ``WS /api/sessions/{id}/stream`` sends: the one source of its shapes.

Text frames (JSON, compact, non-finite floats as null: :func:`dumps`): :class:`Hello`,
:class:`Reset`, :class:`Fork`, :class:`Closed`, :class:`ErrorMessage`, and the JSON batch
(:class:`BatchBody` plus the client's ``seq`` and ``missed``: :func:`batch_frame`). A binary
batch frame is laid out by :data:`HEADER_FIELDS` (name, byte offset, type; every number
little-endian), then its column ids, padding, the status block, the values and the JSON
trailer :func:`batch_trailer`. ``docs/api.md`` and the page's decoder (``web/js/stream.js``,
its ``HEADER`` block) are checked against this module by ``tests/server/test_stream_messages.py``.

The Status object inside these messages is made from a status block
(``server/streaming/status.py``, ``server/streaming/view.py``); the session's in-process
listener messages (created, deleted, diverged, event, fork to listeners) are not stream
messages and are not here.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, fields
from typing import Any, ClassVar, NamedTuple

import orjson


def dumps(obj: Any) -> str:
    """Compact JSON; non-finite floats become null (JSON has no NaN or infinity).

    Fast path: orjson (about 10x the standard encoder on a status, whose floats it writes in
    their shortest round-trip form and whose non-finite ones it writes as null). Objects it
    refuses (keys that are not strings, NumPy scalars, integers beyond 64 bits) take the
    standard encoder, cleaned first only when its text holds ``NaN`` or ``Infinity`` anywhere
    (a non-finite float, or those letters inside a string)."""
    try:
        return orjson.dumps(obj).decode()
    except TypeError:
        pass
    text = json.dumps(obj, separators=(",", ":"))
    if "NaN" in text or "Infinity" in text:
        text = json.dumps(_finite(obj), separators=(",", ":"), allow_nan=False)
    return text


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


# ---------------------------------------------------------------------- text messages
@dataclass(frozen=True)
class StreamMessage:
    """A JSON text frame: ``{"type": TYPE, <the fields, in declaration order>}``."""

    TYPE: ClassVar[str]

    def to_dict(self) -> dict[str, Any]:
        """The message as the dict written on the wire (``type`` first)."""
        return {"type": self.TYPE, **{f.name: getattr(self, f.name) for f in fields(self)}}

    def to_json(self) -> str:
        """The text frame (:func:`dumps` of :meth:`to_dict`)."""
        return dumps(self.to_dict())


@dataclass(frozen=True)
class Hello(StreamMessage):
    """The first frame: the session, where the live batches start, the view and the status.

    ``first_step``: the first live batch's step; ``columns``: the view's columns in the order
    sent; ``dt``: control period, s; ``all_columns``: every log column (binary frames' column
    ids index it); ``stream``: the view (format, dtype, max_rate Hz, column_ids);
    ``status_block``: the names of the binary frames' status values."""

    TYPE: ClassVar[str] = "hello"
    session: str
    first_step: int
    columns: list[str]
    dt: float
    status: dict[str, Any]
    config: dict[str, Any]
    all_columns: list[str]
    stream: dict[str, object]
    status_block: dict[str, list[str]]


@dataclass(frozen=True)
class Reset(StreamMessage):
    """The log restarted (reset, new preset or controller): the next batch starts at step 0."""

    TYPE: ClassVar[str] = "reset"
    status: dict[str, Any]
    config: dict[str, Any]


@dataclass(frozen=True)
class Fork(StreamMessage):
    """The run resumed from ``step`` (at ``t`` s): clients drop the rows they hold from there on."""

    TYPE: ClassVar[str] = "fork"
    step: int
    t: float
    status: dict[str, Any]
    config: dict[str, Any]


# close codes of a stream (and of a 3D view), after its ``closed`` message
WS_GOING_AWAY = 1001  # the lab shuts down
WS_REVOKED = 4403  # this browser lost the session (its share key was revoked)
WS_GONE = 4410  # the session was deleted


@dataclass(frozen=True)
class Closed(StreamMessage):
    """The server closes the stream next (session deleted: 4410, this browser's access revoked: 4403,
    server stopping: 1001)."""

    TYPE: ClassVar[str] = "closed"
    reason: str


@dataclass(frozen=True)
class ErrorMessage(StreamMessage):
    """The stream cannot start: ``detail`` is a text (unknown session, 4404) or a FastAPI-shaped
    error list (bad query parameter, 4400)."""

    TYPE: ClassVar[str] = "error"
    detail: str | list[dict[str, Any]]


def query_error(field: str, message: str) -> ErrorMessage:
    """The error for a bad query parameter ``field`` (as FastAPI's validation errors)."""
    return ErrorMessage([{"loc": ["query", field], "msg": message, "type": "value_error"}])


# ---------------------------------------------------------------------- the batch
@dataclass(frozen=True)
class BatchBody:
    """A JSON batch without its per-client fields (:data:`BATCH_CLIENT_FIELDS`): ``rows``,
    ``events`` and ``status`` are JSON texts already encoded (rows of the view's columns,
    Events, the Status object); ``stride`` is k (rows kept: ``server/streaming/view.py``)."""

    TYPE: ClassVar[str] = "batch"
    first_step: int
    steps: int
    stride: int
    rows: str
    events: str
    status: str

    def text(self) -> str:
        """The frame's members after ``seq`` and ``missed``, without braces (:func:`batch_frame` adds them)."""
        return (
            f'"type":"batch","first_step":{self.first_step},"steps":{self.steps},"stride":{self.stride},'
            f'"rows":{self.rows},"events":{self.events},"status":{self.status}'
        )


BATCH_CLIENT_FIELDS = ("seq", "missed")  # written per client, before the shared body


def batch_frame(seq: int, missed: int, body: str) -> str:
    """The JSON batch one client gets: its ``seq`` and ``missed`` (control steps), then ``body`` (:meth:`BatchBody.text`)."""
    return f'{{"seq":{seq},"missed":{missed},{body}}}'


TRAILER_FIELDS = ("events", "state", "reason")  # a binary batch's JSON trailer


def batch_trailer(events: list[dict[str, Any]], state: str, reason: str | None) -> bytes:
    """A binary batch's trailer ``{"events": [Event], "state": ..., "reason": ...}`` (UTF-8 JSON)."""
    try:
        return orjson.dumps({"events": events, "state": state, "reason": reason})
    except TypeError:  # (what orjson refuses: the standard encoder, as dumps does)
        return f'{{"events":{dumps(list(events))},"state":{dumps(state)},"reason":{dumps(reason)}}}'.encode()


# ---------------------------------------------------------------------- the binary header
class HeaderField(NamedTuple):
    """One field of a binary batch frame's header: ``name``, byte ``offset``, ``type``."""

    name: str
    offset: int
    type: str


_STRUCT_CODES = {"char4": "4s", "uint8": "B", "uint16": "H", "uint32": "I", "uint64": "Q"}
# (name, type) in header order; the column ids (uint16 each) follow at the header's end
_HEADER = (
    ("magic", "char4"),  # b"IWB2"
    ("header_bytes", "uint16"),  # H: where the value arrays start (a multiple of 8)
    ("value_bytes", "uint8"),  # 8 (float64) or 4 (float32)
    ("flags", "uint8"),  # 0
    ("seq", "uint32"),  # per client, modulo 2^32
    ("n_rows", "uint32"),  # rows in this frame
    ("first_step", "uint64"),
    ("steps", "uint64"),  # control steps covered
    ("missed", "uint64"),  # per client
    ("stride", "uint32"),  # k
    ("n_cols", "uint16"),  # c
    ("n_status", "uint16"),  # S: float64 values of the status block (0: none)
    ("meta_bytes", "uint32"),  # M: bytes of the JSON trailer
)
BINARY_HEADER = struct.Struct("<" + "".join(_STRUCT_CODES[t] for _, t in _HEADER))


def _layout() -> tuple[HeaderField, ...]:
    out, at = [], 0
    for name, kind in _HEADER:
        out.append(HeaderField(name, at, kind))
        at += struct.calcsize("<" + _STRUCT_CODES[kind])
    out.append(HeaderField("column_ids", at, "uint16[]"))
    return tuple(out)


HEADER_FIELDS = _layout()  # every field of the header, in order, with the column ids' start last
HEADER_OFFSETS = {f.name: f.offset for f in HEADER_FIELDS}
MAGIC = b"IWB2"  # IWB1 had no status block: its status was JSON in the trailer
SEQ_OFFSET = HEADER_OFFSETS["seq"]
MISSED_OFFSET = HEADER_OFFSETS["missed"]
STATUS_COUNT_OFFSET = HEADER_OFFSETS["n_status"]
assert HEADER_OFFSETS["column_ids"] == BINARY_HEADER.size

TEXT_MESSAGES: tuple[type[StreamMessage], ...] = (Hello, Reset, Fork, Closed, ErrorMessage)
