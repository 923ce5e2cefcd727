"""The standalone recording's content: every k-th row of the run and its last, exactly, with
the run's geometry and events; refusals. (Its playback is tested in tests/browser.)"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.view3d.recording import MAX_POINTS, RECORD_COLUMNS, decimate, stride_for
from sim_core.engine import layout as Lo

from .helpers import headless, runs_of


def embedded(html: str) -> dict:
    start = html.index("window.IWIP_RECORDING = ") + len("window.IWIP_RECORDING = ")
    end = html.index(";</script>", start)
    data: dict = json.loads(html[start:end])
    data["rows"] = np.stack(
        [np.frombuffer(base64.b64decode(data["data"][c]), dtype="<f8") for c in RECORD_COLUMNS], axis=1
    )
    return data


def test_decimation_keeps_every_kth_step_and_the_last() -> None:
    n = 50_003
    log = np.arange(n, dtype=float)[:, None] * np.ones((1, len(RECORD_COLUMNS)))
    blocks = [(a, log[a : a + 999]) for a in range(0, n, 999)]  # blocks not aligned with the stride
    k = stride_for(n)
    assert k == 3
    out = decimate(blocks, 0, n)
    expected = np.append(np.arange(0, n, k), n - 1)  # n - 1 = 50002 is not a multiple of 3
    assert np.array_equal(out[:, 0], expected) and out.shape[0] <= MAX_POINTS


@pytest.fixture
def lab(make_client: Callable[..., TestClient], tmp_path: Path) -> TestClient:
    return make_client(runlib_path=str(tmp_path / "runs.sqlite"))


def test_a_session_s_recording_holds_its_rows_exactly(lab: TestClient) -> None:
    assert lab.post("/api/sessions/default/control", json={"action": "step", "steps": 800}).status_code == 200
    assert lab.post("/api/sessions/default/disturbance", json={"force": 5.0, "height": 0.2}).status_code == 200
    assert lab.post("/api/sessions/default/control", json={"action": "step", "steps": 400}).status_code == 200
    r = lab.get("/api/sessions/default/recording.html")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    data = embedded(r.text)
    twin = headless()
    twin.step(800)
    twin.push(force=5.0, height=0.2)
    twin.step(400)
    ids = [Lo.L[c] for c in RECORD_COLUMNS]
    assert data["stride"] == 1 and np.array_equal(data["rows"], twin.log[:, ids], equal_nan=True)
    assert [e["kind"] for e in data["events"]] == ["push"]
    assert data["geometry"]["push_height"] == 0.2 and data["meta"]["steps"] == 1200
    part = embedded(lab.get("/api/sessions/default/recording.html?t0=0.5&t1=0.6").text)["rows"]
    assert part[0, 0] <= 0.5 and part[-1, 0] >= 0.6 and part.shape[0] < 110
    assert lab.get("/api/sessions/default/recording.html?t0=2&t1=1").status_code == 422
    assert lab.get("/api/sessions/default/recording.html?t0=-1").status_code == 422


def test_a_stored_run_s_recording(lab: TestClient) -> None:
    assert lab.post("/api/sessions/default/control", json={"action": "step", "steps": 300}).status_code == 200
    assert lab.post("/api/sessions/default/control", json={"action": "reset"}).status_code == 200
    runs_of(lab).flush()
    run = next(r for r in lab.get("/api/runs").json() if r["session"] == "default")
    data = embedded(lab.get(f"/api/runs/{run['id']}/recording.html").text)
    twin = headless()
    twin.step(300)
    assert np.array_equal(data["rows"][:, 1], twin.log[:, Lo.L_TH1])
    assert lab.get("/api/runs/nope/recording.html").status_code == 404
