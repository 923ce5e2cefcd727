"""The stream's messages have one source, ``server/streaming/messages.py``: each is the bytes the
stream sent before they were typed (the dicts written out here), the binary header's layout
equals the page decoder's ``HEADER`` block and the table of docs/api.md, and docs/api.md names
every message type and every field of each."""

from __future__ import annotations

import json
import re
import struct
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from server.streaming.messages import (
    BATCH_CLIENT_FIELDS,
    BINARY_HEADER,
    HEADER_FIELDS,
    TEXT_MESSAGES,
    TRAILER_FIELDS,
    BatchBody,
    Closed,
    ErrorMessage,
    Fork,
    Hello,
    Reset,
    batch_frame,
    batch_trailer,
    dumps,
    query_error,
)
from server.streaming.queue import Batch
from server.streaming.status import strings_trailer
from server.streaming.view import StreamView
from sim_core.engine import layout as Lo

from .helpers import status_snapshot

ROOT = Path(__file__).resolve().parents[2]
API_DOC = ROOT / "docs" / "api.md"
STREAM_JS = ROOT / "web" / "js" / "stream.js"
STATUS = {"t": 0.5, "step": 500, "state": "running", "reason": None, "metrics": {"samples": 0}}
CONFIG = {"controller.name": "astw", "sim.dt": 1e-3}


def _stream_section() -> str:
    text = API_DOC.read_text(encoding="utf-8")
    start = text.index("## WebSocket stream")
    end = text.find("\n## ", start + 1)
    return text[start : end if end > 0 else len(text)]


def test_text_messages_are_the_bytes_of_the_dicts_the_stream_sent() -> None:
    stream = {"format": "binary", "dtype": "float32", "max_rate": 50.0, "column_ids": [1, 0]}
    block = {"fields": ["t", "step"], "booleans": [], "integers": ["step"]}
    cols = [Lo.COLUMNS[1], Lo.COLUMNS[0]]
    hello = Hello("s1", 7, cols, 1e-3, STATUS, CONFIG, list(Lo.COLUMNS), stream, block)
    old_hello = {
        "type": "hello",
        "session": "s1",
        "first_step": 7,
        "columns": list(Lo.COLUMNS),  # (replaced in place by the view's columns, as before)
        "dt": 1e-3,
        "status": STATUS,
        "config": CONFIG,
        **{"columns": cols, "all_columns": list(Lo.COLUMNS), "stream": stream},
        "status_block": block,
    }
    assert hello.to_json() == json.dumps(old_hello, separators=(",", ":"))
    assert Reset(STATUS, CONFIG).to_json() == json.dumps(
        {"type": "reset", "status": STATUS, "config": CONFIG}, separators=(",", ":")
    )
    fork = Fork(12, 0.012, STATUS, CONFIG).to_json()
    assert fork == json.dumps(
        {"type": "fork", "step": 12, "t": 0.012, "status": STATUS, "config": CONFIG}, separators=(",", ":")
    )
    assert Closed("session deleted").to_json() == '{"type":"closed","reason":"session deleted"}'
    assert ErrorMessage("unknown session 'x'").to_json() == '{"type":"error","detail":"unknown session \'x\'"}'
    assert query_error("max_rate", "bad").to_json() == (
        '{"type":"error","detail":[{"loc":["query","max_rate"],"msg":"bad","type":"value_error"}]}'
    )


def test_non_finite_numbers_in_a_message_are_null() -> None:
    status = {**STATUS, "diverged_t": float("nan"), "lag": float("inf")}
    assert json.loads(Reset(status, {"k": np.float64("-inf")}).to_json()) == {
        "type": "reset",
        "status": {**STATUS, "diverged_t": None, "lag": None},
        "config": {"k": None},
    }


def test_a_json_batch_is_the_text_written_by_hand_before() -> None:
    body = BatchBody(10, 3, 2, "[[1.0],[2.5]]", '[{"kind":"push"}]', '{"t":0.1}').text()
    old = (
        '"type":"batch","first_step":10,"steps":3,"stride":2,'
        '"rows":[[1.0],[2.5]],"events":[{"kind":"push"}],"status":{"t":0.1}'
    )
    assert body == old
    frame = batch_frame(4, 9, body)
    assert frame == "{" + '"seq":4,"missed":9,' + old + "}"
    assert list(json.loads(frame)) == [*BATCH_CLIENT_FIELDS, "type", *(f.name for f in fields(BatchBody))]


def test_a_real_batch_encodes_through_the_typed_body() -> None:
    rows = np.arange(3 * len(Lo.COLUMNS), dtype=np.float64).reshape(3, len(Lo.COLUMNS))
    events = [{"step": 1, "t": 0.001, "kind": "push"}]
    batch = Batch.build(0, rows, events, status_snapshot(), dt=1e-3)
    got = json.loads(batch.encode(StreamView()).frame(0, 0))
    assert got["type"] == "batch" and got["rows"] == rows.tolist() and got["events"] == events
    assert got["status"] == status_snapshot().to_dict()


def test_the_binary_trailer_is_the_json_of_its_three_fields() -> None:
    events: list[dict[str, Any]] = [{"step": 3, "t": 0.003, "kind": "control", "changes": {"speed": 2.0}}]
    assert batch_trailer(events, "running", None) == (
        b'{"events":[{"step":3,"t":0.003,"kind":"control","changes":{"speed":2.0}}],"state":"running","reason":null}'
    )
    assert strings_trailer("paused", "budget") == b'{"events":[],"state":"paused","reason":"budget"}'
    assert list(json.loads(batch_trailer([], "x", None))) == list(TRAILER_FIELDS)


def test_the_header_layout_is_the_packed_header() -> None:
    assert BINARY_HEADER.format == "<4sHBBIIQQQIHHI"  # the layout the stream sent before it was named
    sizes = {"char4": 4, "uint8": 1, "uint16": 2, "uint32": 4, "uint64": 8}
    at = 0
    for field in HEADER_FIELDS[:-1]:
        assert field.offset == at
        at += sizes[field.type]
    assert HEADER_FIELDS[-1] == ("column_ids", BINARY_HEADER.size, "uint16[]")
    packed = BINARY_HEADER.pack(b"IWB2", 56, 8, 0, 5, 6, 7, 8, 9, 10, 1, 0, 2)
    by_name = {f.name: f for f in HEADER_FIELDS}
    assert struct.unpack_from("<Q", packed, by_name["missed"].offset)[0] == 9
    assert struct.unpack_from("<I", packed, by_name["stride"].offset)[0] == 10


def _js_header() -> list[tuple[str, int, str]]:
    text = STREAM_JS.read_text(encoding="utf-8")
    block = re.search(r"// BEGIN HEADER\n(.*?)// END HEADER", text, re.S)
    assert block is not None, "web/js/stream.js has no // BEGIN HEADER ... // END HEADER block"
    entries = re.findall(r'^\s*(\w+): \{ at: (\d+), type: "([\w\[\]]+)" \},$', block.group(1), re.M)
    body_lines = [ln for ln in block.group(1).splitlines() if ln.strip() and not ln.strip().startswith(("const", "};"))]
    assert len(entries) == len(body_lines), 'a line of the HEADER block is not `name: { at: N, type: "T" },`'
    return [(name, int(at), kind) for name, at, kind in entries]


def test_the_pages_header_block_is_the_python_layout() -> None:
    assert _js_header() == [tuple(f) for f in HEADER_FIELDS]
    text = STREAM_JS.read_text(encoding="utf-8")
    decoder = text[text.index("export function decodeBinary") :]
    decoder = decoder[: decoder.index("\n}\n")]
    assert not re.search(r"get(?:Uint|Float)\d+\((?:\d+)", decoder), "the decoder reads an offset not from HEADER"


def test_api_md_tables_the_header_as_python_lays_it_out() -> None:
    rows = re.findall(r"^\| (\d+) \| ([\w\[\]]+) \| `(\w+)` \|", _stream_section(), re.M)
    assert [(name, int(at), kind) for at, kind, name in rows] == [tuple(f) for f in HEADER_FIELDS]


def test_api_md_names_every_stream_message_and_each_field() -> None:
    doc = " ".join(_stream_section().split())  # (a message may break across lines)
    expected: dict[str, list[str]] = {m.TYPE: [f.name for f in fields(m)] for m in TEXT_MESSAGES}
    expected[BatchBody.TYPE] = [*BATCH_CLIENT_FIELDS, *(f.name for f in fields(BatchBody))]
    for kind, names in expected.items():
        assert f'"type": "{kind}"' in doc, f"docs/api.md does not name the stream message {kind!r}"
        missing = [n for n in names if f'"{n}"' not in doc]
        assert not missing, f"docs/api.md does not name {kind}'s fields {missing}"
    missing = [n for n in TRAILER_FIELDS if f'"{n}"' not in doc]
    assert not missing, f"docs/api.md does not name the binary trailer's fields {missing}"


def test_the_hello_the_stream_sends_has_the_typed_fields_in_order(client: TestClient) -> None:
    with client.websocket_connect("/api/sessions/default/stream?format=binary&columns=t,theta1") as ws:
        hello = json.loads(ws.receive_text())
    assert list(hello) == ["type", *(f.name for f in fields(Hello))]
    assert hello["type"] == "hello" and hello["columns"] == ["t", "theta1"]
    assert hello["all_columns"] == list(Lo.COLUMNS)
    assert hello["stream"] == {
        "format": "binary",
        "dtype": "float64",
        "max_rate": None,
        "column_ids": [Lo.COLUMNS.index("t"), Lo.COLUMNS.index("theta1")],
    }
    assert dumps(hello) == Hello(**{k: v for k, v in hello.items() if k != "type"}).to_json()
