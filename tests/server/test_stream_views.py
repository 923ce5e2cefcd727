"""Stream views: column selection, every-k-th-row decimation, binary little-endian frames, shared encoding, bad queries.

Binary frames are decoded here from the layout written in docs/api.md (offsets read one by
one), and every value is compared with an independent headless twin of the run.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketTestSession
from starlette.websockets import WebSocketDisconnect

from server.streaming.queue import Batch
from server.streaming.view import StreamView, parse_view
from sim_core.engine import layout as Lo

from .helpers import DOC_STATUS_FIELDS, headless, reference_status, status_snapshot


def decode(frame: bytes) -> dict[str, Any]:
    """A binary batch frame, by the byte layout of docs/api.md."""
    assert frame[:4] == b"IWB2"
    (header_bytes,) = struct.unpack_from("<H", frame, 4)
    size = frame[6]
    seq, n_rows = struct.unpack_from("<II", frame, 8)
    first_step, steps, missed = struct.unpack_from("<QQQ", frame, 16)
    (stride,) = struct.unpack_from("<I", frame, 40)
    n_cols, n_status = struct.unpack_from("<HH", frame, 44)
    (meta_bytes,) = struct.unpack_from("<I", frame, 48)
    ids = list(struct.unpack_from(f"<{n_cols}H", frame, 52))
    assert header_bytes % 8 == 0 and header_bytes == 52 + 2 * n_cols + (-(52 + 2 * n_cols)) % 8 + 8 * n_status
    dtype = {8: "<f8", 4: "<f4"}[size]
    cols = {}
    at = header_bytes
    for i in ids:
        cols[Lo.COLUMNS[i]] = np.frombuffer(frame, dtype=dtype, count=n_rows, offset=at)
        at += n_rows * size
    meta = json.loads(frame[at : at + meta_bytes].decode())
    assert at + meta_bytes == len(frame)
    return {
        "seq": seq,
        "first_step": first_step,
        "steps": steps,
        "missed": missed,
        "stride": stride,
        "n_rows": n_rows,
        "cols": cols,
        "events": meta["events"],
        "status": reference_status(frame),
    }


def receive_binary_until(ws: WebSocketTestSession, step: int) -> list[dict[str, Any]]:
    out = []
    for _ in range(500):
        msg = ws.receive()
        if msg.get("bytes") is not None:
            b = decode(msg["bytes"])
            out.append(b)
            if b["first_step"] + b["steps"] >= step:
                return out
        else:
            assert json.loads(msg["text"])["type"] in ("batch", "reset")  # never: batches are binary
    raise AssertionError(f"no batch reached step {step}")


def receive_json_until(ws: WebSocketTestSession, step: int) -> list[dict[str, Any]]:
    out = []
    for _ in range(500):
        msg = ws.receive_json()
        if msg["type"] == "batch":
            out.append(msg)
            if msg["first_step"] + msg["steps"] >= step:
                return out
    raise AssertionError(f"no batch reached step {step}")


def test_binary_frames_carry_the_chosen_columns_exactly(client: TestClient) -> None:
    cols = ["t", "theta1", "tau", "voltage", "push_force"]
    url = f"/api/sessions/default/stream?format=binary&columns={','.join(cols)}"
    with client.websocket_connect(url) as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["columns"] == cols
        assert hello["status_block"]["fields"] == DOC_STATUS_FIELDS
        assert hello["stream"] == {
            "format": "binary",
            "dtype": "float64",
            "max_rate": None,
            "column_ids": [Lo.COLUMNS.index(c) for c in cols],
        }
        client.post("/api/sessions/default/control", json={"action": "step", "steps": 300})
        client.post("/api/sessions/default/disturbance", json={"force": 3.0})
        client.post("/api/sessions/default/control", json={"action": "step", "steps": 700})
        batches = receive_binary_until(ws, 1000)
    twin = headless()
    twin.step(300)
    twin.push(force=3.0)
    twin.step(700)
    k = 0
    for b in batches:  # contiguous, every row, nothing missed, seq counting up
        assert b["first_step"] == k and b["missed"] == 0 and b["stride"] == 1 and b["n_rows"] == b["steps"]
        k += b["steps"]
    assert k == 1000 and [b["seq"] for b in batches] == list(range(batches[0]["seq"], batches[0]["seq"] + len(batches)))
    for c in cols:  # exact float64, NaN (voltage without the motor model) as NaN
        got = np.concatenate([b["cols"][c] for b in batches])
        assert np.array_equal(got, twin.log[:, Lo.COLUMNS.index(c)], equal_nan=True), c
    assert np.isnan(batches[-1]["cols"]["voltage"]).all()
    pushes = [e for b in batches for e in b["events"] if e["kind"] == "push"]
    assert pushes == [{"step": 300, "t": 0.3, "kind": "push", "changes": {"push.t": 0.3, "push.force": 3.0}}]
    assert batches[-1]["status"]["step"] == 1000


def test_float32_on_request(client: TestClient) -> None:
    with client.websocket_connect("/api/sessions/default/stream?format=binary&dtype=float32&columns=theta1") as ws:
        assert ws.receive_json()["stream"]["dtype"] == "float32"
        client.post("/api/sessions/default/control", json={"action": "step", "steps": 200})
        batches = receive_binary_until(ws, 200)
    twin = headless()
    twin.step(200)
    got = np.concatenate([b["cols"]["theta1"] for b in batches])
    assert got.dtype == np.float32
    assert np.array_equal(got, twin.log[:, Lo.L["theta1"]].astype(np.float32))


def test_decimation_keeps_every_kth_step_the_latest_row_and_every_event(client: TestClient) -> None:
    """max_rate = 100 Hz at dt = 1 ms: k = 10; each batch also ends with its newest row."""
    url = "/api/sessions/default/stream?max_rate=100&columns=t,theta1,push_force"
    with client.websocket_connect(url) as ws:
        assert ws.receive_json()["columns"] == ["t", "theta1", "push_force"]
        plan = [37, 5, 123, 1, 334]  # odd batch sizes: batch ends fall between multiples of k
        for i, n in enumerate(plan):
            client.post("/api/sessions/default/control", json={"action": "step", "steps": n})
            if i == 2:
                client.post("/api/sessions/default/disturbance", json={"force": 2.0})
        total = sum(plan)
        batches = receive_json_until(ws, total)
    twin = headless()
    for i, n in enumerate(plan):
        twin.step(n)
        if i == 2:
            twin.push(force=2.0)
    k = 0
    sent_steps: list[int] = []
    for b in batches:
        assert b["first_step"] == k and b["stride"] == 10 and b["missed"] == 0
        a, e = b["first_step"], b["first_step"] + b["steps"]
        expect = sorted({s for s in range(a, e) if s % 10 == 0} | ({e - 1} if e > a else set()))
        ts = [row[0] for row in b["rows"]]
        assert ts == [twin.log[s, 0] for s in expect]  # exactly those rows ...
        for row, s in zip(b["rows"], expect, strict=True):  # ... with their exact values
            assert row == [twin.log[s, 0], twin.log[s, 1], twin.log[s, Lo.L["push_force"]]]
        sent_steps += expect
        k = e
    assert k == total and sent_steps[-1] == total - 1  # the newest sample is there
    assert len(sent_steps) < total / 5
    kinds = [e["kind"] for b in batches for e in b["events"]]
    assert kinds.count("push") == 1 and kinds.count("control") == len(plan)  # no event decimated


def test_a_batch_is_encoded_once_per_view_and_shared() -> None:
    rows = np.arange(40 * len(Lo.COLUMNS), dtype=float).reshape(40, len(Lo.COLUMNS))
    batch = Batch.build(5, rows, [], status_snapshot(step=45), dt=1e-3)
    a = parse_view({"format": ["binary"], "columns": ["t,tau"], "max_rate": ["250"]})
    b = parse_view({"columns": ["t,tau"], "format": ["binary"], "max_rate": ["300"]})  # also k = 4 at 1 ms
    assert a.stride(1e-3) == b.stride(1e-3) == 4
    assert batch.encode(a) is batch.encode(b)  # same bytes object: encoded once
    assert batch.encode(a) is not batch.encode(StreamView())
    frame = decode(batch.encode(a).body)  # type: ignore[arg-type]
    assert list(frame["cols"]["t"]) == [rows[s - 5, 0] for s in (8, 12, 16, 20, 24, 28, 32, 36, 40, 44)]


@pytest.mark.parametrize(
    ("query", "field", "words"),
    [
        ("columns=t,nope", "columns", "nope"),
        ("columns=t,t", "columns", "twice"),
        ("columns=", "columns", "comma-separated"),
        ("columns=t&columns=tau", "columns", "2 times"),
        ("max_rate=0", "max_rate", "> 0"),
        ("max_rate=-5", "max_rate", "> 0"),
        ("max_rate=nan", "max_rate", "finite"),
        ("max_rate=inf", "max_rate", "finite"),
        ("max_rate=fast", "max_rate", "'fast'"),
        ("format=xml", "format", "'xml'"),
        ("dtype=float32", "dtype", "binary only"),
        ("format=binary&dtype=int8", "dtype", "'int8'"),
    ],
)
def test_bad_stream_queries_are_refused_naming_the_parameter(
    client: TestClient, query: str, field: str, words: str
) -> None:
    with client.websocket_connect(f"/api/sessions/default/stream?{query}") as ws:
        msg = ws.receive_json()
        assert msg["type"] == "error"
        (err,) = msg["detail"]
        assert err["loc"] == ["query", field] and words in err["msg"]
        with pytest.raises(WebSocketDisconnect) as exc:
            ws.receive_json()
        assert exc.value.code == 4400
    assert client.get("/api/sessions/default").json()["clients"] == 0


def test_history_comes_in_the_client_s_view(client: TestClient) -> None:
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 450})
    with client.websocket_connect("/api/sessions/default/stream?history=1&format=binary&columns=tau") as ws:
        assert ws.receive_json()["type"] == "hello"
        past = receive_binary_until(ws, 450)
    twin = headless()
    twin.step(450)
    assert past[0]["first_step"] == 0
    assert np.array_equal(np.concatenate([b["cols"]["tau"] for b in past]), twin.log[:, Lo.L["tau"]])


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--columns", "t,nope"], "--columns: unknown column 'nope'"),
        (["--max-rate", "0"], "--max-rate: max_rate must be a finite number"),
        (["--format", "json", "--dtype", "float32"], "--dtype: dtype applies to format=binary only"),
        (["--speed", "0.05"], "--speed must be within 0.1-10"),
        (["--procs", "0"], "--procs must be >= 1"),
    ],
)
def test_bench_server_refuses_bad_options_before_starting(
    args: list[str], words: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from bench.__main__ import main

    assert main(["server", *args]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1
