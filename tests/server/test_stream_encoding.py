"""The stream's encoding: a binary frame is gathered in one copy straight from the log and is
the same bytes as the documented layout built independently; one encoding per view is shared
by every client; the JSON fast path gives the same text as the careful one."""

from __future__ import annotations

import asyncio
import json
import math
import struct
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from server.sessions.live_metrics import RunningMetrics
from server.streaming.codec import NOGIL_BYTES, _write_frame, _write_frame_nogil, codec_for
from server.streaming.queue import Batch, Subscriber, dumps
from server.streaming.view import StreamView, kept_count, kept_rows
from sim_core.engine import layout as Lo

from .helpers import DOC_STATUS_FIELDS, reference_status, status_snapshot


def reference_frame(
    first_step: int,
    rows: np.ndarray,
    stride: int,
    ids: tuple[int, ...],
    dtype: str,
    meta: bytes,
    block: Sequence[float] = (),
    seq: int = 0,
    missed: int = 0,
) -> bytes:
    """The layout of docs/api.md written out field by field (no code shared with the server),
    with the status block ``block`` (float64 values)."""
    n = rows.shape[0]
    kept = [i for i in range(n) if (first_step + i) % stride == 0]
    if n and (not kept or kept[-1] != n - 1):
        kept.append(n - 1)
    size = 8 if dtype == "float64" else 4
    head = 4 + 2 + 1 + 1 + 4 + 4 + 8 + 8 + 8 + 4 + 2 + 2 + 4 + 2 * len(ids)
    head += (-head) % 8
    status_at = head
    head += 8 * len(block)
    out = b"IWB2" + struct.pack("<HBBII", head, size, 0, seq % 2**32, len(kept))
    out += struct.pack("<QQQIHHI", first_step, n, missed, stride, len(ids), len(block), len(meta))
    out += struct.pack(f"<{len(ids)}H", *ids)
    out += b"\0" * (status_at - len(out))
    out += struct.pack(f"<{len(block)}d", *block)
    fmt = "<d" if dtype == "float64" else "<f"
    for c in ids:
        with np.errstate(over="ignore"):  # to float32 by IEEE 754 rounding: beyond its range, infinity
            values = [float(rows[i, c]) if size == 8 else float(np.float32(rows[i, c])) for i in kept]
        out += b"".join(struct.pack(fmt, v) for v in values)
    return out + meta


def reference_meta(events: list[dict[str, Any]], state: str, reason: str | None) -> bytes:
    """The trailer: the events' JSON as the JSON frames write them, the state and the reason."""
    return f'{{"events":{dumps(events) if events else "[]"},"state":{json.dumps(state)},"reason":{dumps(reason)}}}'.encode()


def reference_block(numbers: dict[str, float], metrics: dict[str, Any]) -> list[float]:
    """The status block of docs/api.md: ``numbers`` by name, then ``metrics`` (a to_json dict);
    null and every non-finite value as NaN (the quiet one, positive)."""
    top = [numbers.get(name, 0.0) for name in DOC_STATUS_FIELDS if not name.startswith("metrics.")]
    rest = [metrics.get(name[8:]) for name in DOC_STATUS_FIELDS if name.startswith("metrics.")]
    return [math.nan if v is None or not math.isfinite(v) else float(v) for v in top + rest]


def _view(ids: tuple[int, ...], stride: int, dtype: str, fmt: str = "binary") -> StreamView:
    """The view whose stride at dt = 1 ms is ``stride`` (max_rate = 1000 / stride Hz)."""
    view = StreamView(column_ids=ids, max_rate=1000.0 / stride, fmt=fmt, dtype=dtype)
    assert view.stride(1e-3) == stride
    return view


def _statuses(log: np.ndarray) -> list[tuple[Any, list[float]]]:
    """(snapshot, its documented status block): metrics of some rows, of none (samples 0), of a
    diverged run's rows (NaN, infinities) with null times and a reason."""
    out = []
    bad = log[:30].copy()
    bad[20:, Lo.L["theta1"]] = math.inf
    for rows, numbers, state, reason in [
        (log[:50], {"t": 0.05, "step": 50, "speed": 2.0, "rtf": 1.98, "lag": 1.5e-3, "clients": 3}, "running", None),
        (None, {"t": 0.0, "step": 0, "speed": 1.0, "diverged_t": math.nan, "fallen_t": math.nan}, "paused", None),
        (
            bad,
            {"t": 0.03, "step": 30, "diverged_t": 0.03, "fallen": 1, "fallen_t": 0.02, "saturated": 1},
            "diverged",
            "diverged at t = 0.0300 s: théta",
        ),
    ]:
        metrics = RunningMetrics(1e-3)
        if rows is not None:
            metrics.update(rows)
        out.append((status_snapshot(state, reason, rows, **numbers), reference_block(numbers, metrics.to_json())))
    return out


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_binary_frames_are_the_documented_bytes_for_any_split_stride_and_columns(dtype: str) -> None:
    rng = np.random.default_rng(7)
    log = rng.standard_normal((400, Lo.N_L)) * 10.0 ** rng.integers(-300, 300, size=(400, Lo.N_L))
    log[3, 1], log[4, 2], log[5, 0] = math.nan, math.inf, -0.0  # carried as they are
    events = [{"kind": "push", "t": 0.25, "force": -3.5}]
    statuses = _statuses(rng.standard_normal((400, Lo.N_L)))
    cases = [(0, 0, 1), (0, 1, 1), (17, 1, 5), (10, 11, 5), (11, 10, 5), (3, 40, 1), (2**33 + 3, 30, 7)]
    cases += [(int(rng.integers(0, 300)), int(rng.integers(0, 40)), int(rng.integers(1, 9))) for _ in range(150)]
    columns = [tuple(range(Lo.N_L)), tuple(reversed(range(Lo.N_L))), (Lo.L["t"],)]
    for i, (first, n, stride) in enumerate(cases):
        if i < len(columns):
            ids = columns[i]
        else:
            ids = tuple(int(c) for c in rng.choice(Lo.N_L, size=int(rng.integers(1, 12)), replace=False))
        status, block = statuses[i % len(statuses)]
        evs = events if i % 2 else []
        meta = reference_meta(evs, status.state, status.reason)
        rows = log[first % 300 : first % 300 + n]
        batch = Batch.build(first, rows, evs, status, dt=1e-3)
        encoded = batch.encode(_view(ids, stride, dtype))
        expected = reference_frame(first, rows, stride, ids, dtype, meta, block)
        assert encoded.body == expected, (first, n, stride, ids)
        assert encoded.n_rows == kept_count(first, n, stride) == kept_rows(first, n, stride).size
        seq, missed = int(rng.integers(0, 2**40)), int(rng.integers(0, 2**40))
        assert encoded.frame(seq, missed) == reference_frame(first, rows, stride, ids, dtype, meta, block, seq, missed)
        assert reference_status(expected) == status.to_dict()  # the block read back is the Status object
    status = statuses[0][0]
    one = Batch.build(10, log[:1], [], status, dt=1e-3).encode(_view((0, 1), 5, dtype))
    assert one.n_rows == 1  # a one-row batch sends that row, kept or not by the stride
    last = Batch.build(11, log[:10], [], status, dt=1e-3).encode(_view((0,), 5, dtype))
    assert last.n_rows == 2  # steps 15 and 20, the last row once, not twice


def test_binary_frames_of_strided_rows_and_of_the_standard_encoders_trailer() -> None:
    rng = np.random.default_rng(3)
    log = rng.standard_normal((200, Lo.N_L))
    rows = log[::3][:40]  # not C-contiguous: the kernel's other signature
    status, block = _statuses(log)[0]
    events: list[dict[Any, Any]] = [{1: "a key orjson refuses", "t": 0.5}]  # the trailer from the standard encoder
    view = _view((4, 0, 7), 3, "float32")
    body = Batch.build(5, rows, events, status, dt=1e-3).encode(view).body
    assert body == reference_frame(
        5,
        rows,
        3,
        (4, 0, 7),
        "float32",
        b'{"events":[{"1":"a key orjson refuses","t":0.5}],"state":"running","reason":null}',
        block,
    )
    history = np.tile(log, (10, 1))  # 2,000 rows: a history batch ...
    big = Batch.build(7, history, [], status, dt=1e-3).encode(_view(tuple(range(Lo.N_L)), 1, "float64"))
    assert big.n_rows * Lo.N_L * 8 > NOGIL_BYTES  # ... is written without the GIL
    assert big.body == reference_frame(
        7, history, 1, tuple(range(Lo.N_L)), "float64", b'{"events":[],"state":"running","reason":null}', block
    )
    for kernel in (_write_frame, _write_frame_nogil):  # compiled at import for both layouts: no tick compiles
        assert len(kernel.overloads) == 2


def test_the_frame_kernel_refuses_a_buffer_that_does_not_fit() -> None:
    codec = codec_for(_view((0, 1), 1, "float64"), 1e-3)
    rows = np.zeros((5, Lo.N_L))
    block = _statuses(rows)[1][0].block
    out = np.zeros(codec.head.size + 5 * 2 * 8 + 2, dtype=np.uint8)
    _write_frame(out, codec.head, rows, 0, 5, b"{}", block)
    assert out[codec.head.size + 5 * 2 * 8 :].tobytes() == b"{}"
    for kernel in (_write_frame, _write_frame_nogil):
        for n, size in ((6, out.size), (5, out.size - 1)):  # a row too many, a byte too few: no write past the end
            with pytest.raises(ValueError, match="does not fit"):
                kernel(np.zeros(size, dtype=np.uint8), codec.head, rows, 0, n, b"{}", block)
        with pytest.raises(ValueError, match="not a column"):  # rows narrower than the view's columns
            kernel(np.zeros(out.size, dtype=np.uint8), codec.head, np.zeros((5, 1)), 0, 5, b"{}", block)
        with pytest.raises(ValueError, match="status block"):  # a block shorter than the header's: no read past it
            kernel(np.zeros(out.size, dtype=np.uint8), codec.head, rows, 0, 5, b"{}", block[:3].copy())
        head = codec.head.copy()
        head[46] = 3  # a status block the header says is 3 values
        with pytest.raises(ValueError, match="status block"):
            kernel(np.zeros(out.size, dtype=np.uint8), head, rows, 0, 5, b"{}", block)


def test_the_status_kernels_refuse_state_vectors_of_the_wrong_size() -> None:
    from server.streaming.status import N_STATUS, numbers_block, session_block

    good_metrics = RunningMetrics(1e-3).state

    def block(out: np.ndarray, metrics: np.ndarray) -> None:
        session_block(out, metrics, 10, 1e-3, 1.0, 1.0, 0, 0.0, 0.0, True, math.nan, False, math.nan, 1, 500)

    with pytest.raises(ValueError, match="wrong size"):
        block(np.empty(N_STATUS), np.zeros(5))
    with pytest.raises(ValueError, match="wrong size"):  # a block too short to hold the status: no write past it
        block(np.empty(N_STATUS - 1), good_metrics)
    with pytest.raises(ValueError, match="numbers"):
        numbers_block(np.empty(N_STATUS), np.zeros(3), good_metrics, 1e-3, 500)


def test_json_frames_hold_the_kept_rows_exactly_in_the_documented_order() -> None:
    rng = np.random.default_rng(5)
    log = rng.standard_normal((100, Lo.N_L))
    events = [{"kind": "control", "t": 0.01}]
    status = status_snapshot("running", None, log[:20], t=0.2, lag=math.inf, diverged_t=math.nan)
    for first, n, stride, ids in [
        (0, 0, 1, (0,)),
        (7, 1, 4, (2, 0)),
        (13, 37, 4, (5, 1, 9)),
        (0, 50, 1, tuple(range(Lo.N_L))),
    ]:
        rows = log[:n]
        batch = Batch.build(first, rows, events, status, dt=1e-3)
        encoded = batch.encode(_view(ids, stride, "float64", "json"))
        frame = encoded.frame(3, 12)
        assert isinstance(frame, str)
        msg = json.loads(frame)
        assert list(msg) == ["seq", "missed", "type", "first_step", "steps", "stride", "rows", "events", "status"]
        kept = [i for i in range(n) if (first + i) % stride == 0]
        if n and (not kept or kept[-1] != n - 1):
            kept.append(n - 1)
        assert msg["rows"] == [[float(rows[i, c]) for c in ids] for i in kept]  # bit for bit (shortest round trip)
        assert (msg["seq"], msg["missed"], msg["first_step"], msg["steps"], msg["stride"]) == (3, 12, first, n, stride)
        assert msg["events"] == events
        binary = batch.encode(_view(ids, stride, "float64")).body
        assert isinstance(binary, bytes)
        assert msg["status"] == reference_status(binary)  # what a binary client of the batch reads
        assert (msg["status"]["t"], msg["status"]["lag"], msg["status"]["diverged_t"]) == (0.2, None, None)
        assert msg["status"]["metrics"]["samples"] == 20 and msg["status"]["state"] == "running"
        assert encoded.n_rows == len(kept)


def test_one_encoding_per_view_is_shared_by_every_client() -> None:
    async def run() -> None:
        loop = asyncio.get_running_loop()
        view = StreamView(column_ids=(Lo.L["t"], Lo.L["theta1"]), max_rate=250.0, fmt="binary")
        subs = [Subscriber(4, loop, view=view) for _ in range(5)]
        rows = np.arange(40 * Lo.N_L, dtype=float).reshape(40, Lo.N_L)
        batch = Batch.build(100, rows, [], status_snapshot(t=0.14), dt=0.001)
        frames = []
        for i, sub in enumerate(subs):
            sub.missed = i
            sub.offer(batch)
            item = await sub.get()
            assert isinstance(item, Batch)
            frames.append(sub.render(item))
        assert len(batch._encoded) == 1  # encoded once for the five clients
        shared = batch.encode(view).body
        assert isinstance(shared, bytes)
        for i, frame in enumerate(frames):
            assert isinstance(frame, bytes)
            assert struct.unpack_from("<Q", frame, 32)[0] == i  # each client's own missed count
            assert frame[:8] + frame[12:32] + frame[40:] == shared[:8] + shared[12:32] + shared[40:]

    asyncio.run(run())


def test_the_json_fast_path_matches_the_careful_one() -> None:
    cases: list[dict[str, Any]] = [
        {"t": 0.1, "reason": None, "metrics": {"ise": 1.5e-9, "k": [1, 2.5]}},
        {"t": math.nan, "lag": math.inf, "x": [-math.inf, 1.0]},
        {"reason": "theta1 is NaN at t = 2 (Infinity ahead)", "v": 2.0},
    ]
    for obj in cases:
        text = dumps(obj)
        assert "NaN" not in text.replace("is NaN", "").replace("(Infinity", "")
        assert json.loads(text) == json.loads(
            json.dumps(
                {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in obj.items()}
                | ({"x": [None, 1.0]} if "x" in obj else {})
            )
        )


def test_the_python_decoder_reads_back_every_field_and_refuses_what_is_not_a_frame() -> None:
    from server.streaming.view import decode_frame

    rng = np.random.default_rng(11)
    log = rng.standard_normal((60, Lo.N_L))
    events = [{"kind": "push", "t": 0.25}]
    for status, _ in _statuses(log):
        batch = Batch.build(40, log[:20], events, status, dt=1e-3)
        frame = batch.encode(_view((0, 3), 3, "float32")).frame(7, 9)
        assert isinstance(frame, bytes)
        got = decode_frame(frame)
        assert got["status"] == reference_status(frame) == status.to_dict()
        assert (got["seq"], got["missed"], got["first_step"], got["steps"], got["stride"]) == (7, 9, 40, 20, 3)
        assert got["events"] == events and list(got["cols"]) == [Lo.COLUMNS[0], Lo.COLUMNS[3]]
        assert np.array_equal(got["cols"][Lo.COLUMNS[3]], log[[2, 5, 8, 11, 14, 17, 19], 3].astype(np.float32))
        for bad in (frame[:20], frame[:-1], b"IWB1" + frame[4:]):
            with pytest.raises(ValueError):
                decode_frame(bad)
