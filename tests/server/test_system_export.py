"""The server's CSV and .mat of a TORA run (issue 27): the CLI's columns t, q1, q1_dot, q2, q2_dot,
tau, ... in the TORA's units, from memory and from the run library, for a session and a stored run."""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from fastapi.testclient import TestClient

from sim_core.engine import layout as Lo
from sim_core.io.logcsv import read_csv

from .helpers import headless, manager_of

pytestmark = pytest.mark.integration

TORA_HEAD = "t [s],q1 [m],q1_dot [m/s],q2 [rad],q2_dot [rad/s],tau [N m]"
# the log's columns that hold the TORA's state (cart x, its rate, rotor angle, its rate)
STATE = {"t": "t", "q1": "theta1", "q1_dot": "theta1_dot", "q2": "theta2", "q2_dot": "theta2_dot", "tau": "tau"}


@pytest.fixture
def tora(make_client: Callable[..., TestClient], tmp_path: Path) -> TestClient:
    """A lab whose session runs tora-rtac, its in-memory window 0.4 s (older rows: the run library)."""
    client = make_client(default_preset="tora-rtac", log_window=0.4, runlib_path=str(tmp_path / "runs.sqlite"))
    r = client.post("/api/sessions/default/control", json={"action": "step", "steps": 1500})
    assert r.status_code == 200, r.text
    return client


def _want(names: list[str], steps: int) -> np.ndarray:
    twin = headless("tora-rtac")
    twin.step(steps)
    return twin.log[:, [Lo.L[STATE[n]] for n in names]]


def test_a_tora_session_s_csv_has_the_cli_s_columns_from_memory_and_the_library(tora: TestClient) -> None:
    r = tora.get("/api/sessions/default/export.csv")
    assert r.status_code == 200, r.text
    assert r.text.startswith(TORA_HEAD + ",")
    names, rows = read_csv(io.StringIO(r.text))
    assert "theta1" not in names and "z1" not in names and "push_force" in names
    assert rows.shape[0] == 1500
    assert np.allclose(rows[:, :6], _want(names[:6], 1500), rtol=1e-9, atol=1e-15)
    part = tora.get("/api/sessions/default/export.csv", params={"columns": "q2,t,q1", "every": 10, "t0": 0.5})
    assert part.status_code == 200 and part.text.startswith("t [s],q1 [m],q2 [rad]\n"), part.text[:80]
    names, rows = read_csv(io.StringIO(part.text))
    assert np.allclose(rows, _want(names, 1500)[500::10], rtol=1e-9, atol=1e-15)
    # the page's column list names the log's columns: theta1 is the TORA's q1, z1 (the IWIP's) none
    logs = tora.get("/api/sessions/default/export.csv", params={"columns": "t,theta1,z1"})
    assert logs.status_code == 200 and logs.text.startswith("t [s],q1 [m]\n"), logs.text[:80]
    for bad in ("z1", "t,nope"):
        r = tora.get("/api/sessions/default/export.csv", params={"columns": bad})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "columns"], r.text


def test_a_tora_session_s_and_stored_run_s_mat_and_stored_csv_have_the_same_columns(tora: TestClient) -> None:
    run_id = manager_of(tora).get("default").run_id()
    assert run_id is not None
    for path in ("/api/sessions/default/export.mat", f"/api/runs/{run_id}/export.mat"):
        r = tora.get(path)
        assert r.status_code == 200, (path, r.text)
        mat = scipy.io.loadmat(io.BytesIO(r.content))
        columns = [str(c[0]) for c in mat["columns"].ravel()]
        assert columns[:6] == list(STATE), path
        n = mat["q1"].shape[0]
        want = _want(list(STATE), n)
        assert np.allclose(np.hstack([mat[c] for c in STATE]), want, rtol=0, atol=0), path
    stored = tora.get(f"/api/runs/{run_id}/export.csv")
    assert stored.status_code == 200 and stored.text.startswith(TORA_HEAD + ","), stored.text[:120]
    names, rows = read_csv(io.StringIO(stored.text))
    assert np.allclose(rows[:, :6], _want(names[:6], rows.shape[0]), rtol=1e-9, atol=1e-15)
