"""The stream's encoding: a binary frame is gathered in one copy straight from the log and is
the same bytes as the documented layout built independently; one encoding per view is shared
by every client; the JSON fast path gives the same text as the careful one."""

from __future__ import annotations

import asyncio
import json
import math
import struct

import numpy as np
import pytest

from server.stream import Batch, Subscriber, dumps
from server.stream_view import StreamView, kept_count, kept_rows, log_frame
from sim_core import layout as Lo


def reference_frame(
    first_step: int, rows: np.ndarray, stride: int, ids: tuple[int, ...], dtype: str, meta: bytes
) -> bytes:
    """The layout of docs/api.md written out field by field (no code shared with the server)."""
    n = rows.shape[0]
    kept = [i for i in range(n) if (first_step + i) % stride == 0]
    if n and (not kept or kept[-1] != n - 1):
        kept.append(n - 1)
    size = 8 if dtype == "float64" else 4
    head = 4 + 2 + 1 + 1 + 4 + 4 + 8 + 8 + 8 + 4 + 2 + 2 + 4 + 2 * len(ids)
    head += (-head) % 8
    out = b"IWB1" + struct.pack("<HBBII", head, size, 0, 0, len(kept))
    out += struct.pack("<QQQIHHI", first_step, n, 0, stride, len(ids), 0, len(meta))
    out += struct.pack(f"<{len(ids)}H", *ids)
    out += b"\0" * (head - len(out))
    fmt = "<d" if dtype == "float64" else "<f"
    for c in ids:
        out += b"".join(struct.pack(fmt, rows[i, c]) for i in kept)
    return out + meta


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_log_frames_are_the_documented_bytes_for_any_split_stride_and_columns(dtype: str) -> None:
    rng = np.random.default_rng(7)
    log = rng.standard_normal((400, Lo.N_L))
    for _ in range(150):
        stride = int(rng.integers(1, 9))
        first = int(rng.integers(0, 300))
        n = int(rng.integers(0, 40))
        ids = tuple(int(i) for i in rng.choice(Lo.N_L, size=int(rng.integers(1, 12)), replace=False))
        rows = log[first : first + n]
        assert kept_count(first, n, stride) == kept_rows(first, n, stride).size
        assert log_frame(first, n, stride, rows, ids, dtype, b'{"m":1}') == reference_frame(
            first, rows, stride, ids, dtype, b'{"m":1}'
        )


def test_one_encoding_per_view_is_shared_by_every_client() -> None:
    async def run() -> None:
        loop = asyncio.get_running_loop()
        view = StreamView(column_ids=(Lo.L["t"], Lo.L["theta1"]), max_rate=250.0, fmt="binary")
        subs = [Subscriber(4, loop, view=view) for _ in range(5)]
        rows = np.arange(40 * Lo.N_L, dtype=float).reshape(40, Lo.N_L)
        batch = Batch.build(100, rows, [], {"t": 0.14}, dt=0.001)
        frames = []
        for i, sub in enumerate(subs):
            sub.missed = i
            sub.offer(batch)
            frames.append(sub.render(await sub.get()))
        assert len(batch._encoded) == 1  # encoded once for the five clients
        shared = batch.encode(view).body
        assert isinstance(shared, bytes)
        for i, frame in enumerate(frames):
            assert isinstance(frame, bytes)
            assert struct.unpack_from("<Q", frame, 32)[0] == i  # each client's own missed count
            assert frame[:8] + frame[12:32] + frame[40:] == shared[:8] + shared[12:32] + shared[40:]

    asyncio.run(run())


def test_the_json_fast_path_matches_the_careful_one() -> None:
    cases = [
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
