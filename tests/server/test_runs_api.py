"""The run library over HTTP: runs archived on reset and divergence, rows and exports reaching
back beyond the session's in-memory window (checked against headless twins), privacy, refusals."""

from __future__ import annotations

import io
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.io
from fastapi.testclient import TestClient

from server.streaming.view import BINARY_HEADER
from sim_core import replay
from sim_core.engine import layout as Lo
from sim_core.io.logcsv import write_csv

from .helpers import headless, manager_of, runs_of


def _csv(log: np.ndarray) -> str:
    buf = io.StringIO()
    write_csv(log, buf)
    return buf.getvalue()


@pytest.fixture
def lab(make_client: Callable[..., TestClient], tmp_path: Path) -> TestClient:
    """A lab whose sessions keep 0.5 s of log in memory and checkpoint at every step chunk."""
    return make_client(runlib_path=str(tmp_path / "runs.sqlite"), log_window=0.5, runlib_checkpoint=1e-6)


def _step(client: TestClient, sid: str, steps: int) -> None:
    r = client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": steps})
    assert r.status_code == 200, r.text


def test_exports_and_rows_reach_back_beyond_the_window_and_a_reset_stores_the_run(lab: TestClient) -> None:
    assert lab.post("/api/sessions", json={"id": "w"}).status_code == 201
    _step(lab, "w", 2500)
    assert lab.patch("/api/sessions/w/params", json={"controller.astw.mu": 0.02}).status_code == 200
    _step(lab, "w", 1700)
    session = manager_of(lab).get("w")
    assert session.sim.log_start > 1500 and session.sim.log.shape[0] <= 500 + 1024  # old rows left memory
    twin = headless()
    twin.step(2500)
    twin.set({"controller.astw.mu": 0.02})
    twin.step(1700)

    assert lab.get("/api/sessions/w/export.csv").text == _csv(twin.log)  # every row, byte for byte
    assert lab.get("/api/sessions/w/export.csv?t0=0.1&t1=0.2").text == _csv(twin.log[100:201])
    r = lab.get("/api/sessions/w/rows?t0=1&t1=2&columns=theta1,tau&max_points=2000").json()
    assert (r["first_step"], r["stride"], r["columns"]) == (1000, 1, ["theta1", "tau"])
    assert np.array_equal(np.array(r["rows"]), twin.log[1000:2001][:, [Lo.L_TH1, Lo.L_TAU]])
    r = lab.get("/api/sessions/w/rows?max_points=100&columns=t").json()  # decimated: every k-th step and the last
    t = np.array(r["rows"])[:, 0]
    assert r["stride"] == 43 and len(t) <= 100 and t[-1] == twin.log[-1, Lo.L_T]
    assert np.array_equal(t[:-1], twin.log[::43, Lo.L_T])

    mat = scipy.io.loadmat(io.BytesIO(lab.get("/api/sessions/w/export.mat").content))
    assert np.array_equal(mat["tau"].ravel(), twin.log[:, Lo.L_TAU]) and mat["meta"]["session"][0, 0].item() == "w"
    doc = lab.get("/api/sessions/w/config").json()
    assert lab.post("/api/sessions/w/control", json={"action": "reset"}).status_code == 200
    runs_of(lab).flush()
    runs = [r for r in lab.get("/api/runs").json() if r["session"] == "w"]
    assert [(r["state"], r["reason"], r["steps"]) for r in runs] == [("stored", "reset", 4200)]
    run = runs[0]["id"]
    info = lab.get(f"/api/runs/{run}").json()
    assert [e["kind"] for e in info["event_list"]] == ["control", "set", "control"]  # step, PATCH, step
    assert info["metrics"]["samples"] == 4200 and "owner" not in info
    assert lab.get(f"/api/runs/{run}/export.csv").text == _csv(twin.log)
    stored_doc = lab.get(f"/api/runs/{run}/replay.json").json()
    assert stored_doc == doc and _csv(replay(stored_doc).log) == _csv(twin.log)
    rows = lab.get(f"/api/runs/{run}/rows?t0=4.1&columns=t,theta1").json()
    assert np.array_equal(np.array(rows["rows"]), twin.log[4100:, [Lo.L_T, Lo.L_TH1]])
    mat = scipy.io.loadmat(io.BytesIO(lab.get(f"/api/runs/{run}/export.mat").content))
    assert np.array_equal(mat["theta1"].ravel(), twin.log[:, Lo.L_TH1]) and mat["meta"]["dt"][0, 0].item() == 1e-3
    r = lab.get(f"/api/runs/{run}/rows?format=binary&columns=theta1&t1=0.009")
    assert r.headers["content-type"] == "application/octet-stream"
    head = BINARY_HEADER.unpack_from(r.content, 0)  # the stream's binary frame layout
    magic, header_bytes, n_rows, first_step, n_cols, n_status = head[0], head[1], head[5], head[6], head[10], head[11]
    assert (magic, n_rows, first_step, n_cols, n_status) == (b"IWB2", 10, 0, 1, 0)  # no status block
    values = np.frombuffer(r.content, dtype="<f8", count=n_rows, offset=header_bytes)
    assert np.array_equal(values, twin.log[:10, Lo.L_TH1])


def test_a_diverged_run_is_stored_and_runs_are_private(lab: TestClient) -> None:
    assert lab.post("/api/sessions", json={"id": "falls", "controller": "none"}).status_code == 201
    lab.patch("/api/sessions/falls/params", json={"sim.theta1_limit": 2.0})
    _step(lab, "falls", 20_000)
    session = manager_of(lab).get("falls")
    assert session.state == "diverged"
    runs_of(lab).flush()
    [run] = [r for r in lab.get("/api/runs").json() if r["session"] == "falls"]
    assert (run["reason"], run["steps"]) == ("diverged", session.sim.k)
    # the reset after a divergence stores nothing more
    lab.post("/api/sessions/falls/control", json={"action": "reset"})
    runs_of(lab).flush()
    assert len([r for r in lab.get("/api/runs").json() if r["session"] == "falls"]) == 1

    other = TestClient(lab.app)  # another browser: its own identity cookie
    assert run["id"] not in {r["id"] for r in other.get("/api/runs").json()}
    for method, path in (("GET", ""), ("GET", "/rows"), ("GET", "/export.csv"), ("DELETE", ""), ("PATCH", "")):
        r = other.request(method, f"/api/runs/{run['id']}{path}", json={"name": "x"} if method == "PATCH" else None)
        assert r.status_code == 404, (method, path, r.text)
    assert lab.delete(f"/api/runs/{run['id']}").status_code == 204
    assert lab.get(f"/api/runs/{run['id']}").status_code == 404


def test_bad_requests_are_refused_naming_the_field(lab: TestClient) -> None:
    lab.post("/api/sessions", json={"id": "b"})
    _step(lab, "b", 100)
    run = manager_of(lab).get("b").run_id()
    assert run is not None
    cases: list[tuple[str, str, Any, str]] = [
        ("GET", "/api/sessions/b/rows?columns=t,bogus", None, "columns"),
        ("GET", "/api/sessions/b/rows?columns=t,t", None, "columns"),
        ("GET", "/api/sessions/b/rows?t0=2&t1=1", None, "t1"),
        ("GET", "/api/sessions/b/rows?max_points=1", None, "max_points"),
        ("GET", "/api/sessions/b/rows?format=xml", None, "format"),
        ("GET", f"/api/runs/{run}/rows?t0=nan", None, "t0"),
        ("PATCH", f"/api/runs/{run}", {"name": ""}, "name"),
        ("PATCH", f"/api/runs/{run}", {"tags": ["no spaces"]}, "tags"),
        ("PATCH", f"/api/runs/{run}", {"colour": "red"}, "colour"),
    ]
    for method, url, body, field in cases:
        r = lab.request(method, url, json=body)
        assert r.status_code == 422, (url, body, r.text)
        assert field in str(r.json()["detail"]), (url, r.text)
    runs_of(lab).flush()
    r = lab.delete(f"/api/runs/{run}")
    assert r.status_code == 409 and "recorded" in r.json()["detail"]
    r = lab.patch(f"/api/runs/{run}", json={"name": "kept", "tags": ["ref", "mu-0.02"]})
    assert r.status_code == 200 and (r.json()["name"], r.json()["tags"]) == ("kept", ["ref", "mu-0.02"])
    assert lab.get("/api/runs/unknown-run").status_code == 404


def test_times_far_beyond_the_run_answer_empty_ranges(lab: TestClient) -> None:
    lab.post("/api/sessions", json={"id": "far"})
    _step(lab, "far", 50)
    for query in ("t0=1e308", "t1=1e308&t0=1e300", "t0=0.01&t1=1e308&format=binary"):
        r = lab.get(f"/api/sessions/far/rows?{query}&columns=t")
        assert r.status_code == 200, (query, r.text)
    assert lab.get("/api/sessions/far/rows?t0=1e308").json()["n_rows"] == 0
    assert lab.get("/api/sessions/far/rows?t0=0.01&t1=1e308").json()["n_rows"] == 40
    assert lab.get("/api/sessions/far/export.csv?t0=1e308").text.count("\n") == 1  # the header alone


def test_a_run_is_named_after_its_preset_controller_and_time_and_the_shared_default_s_is_marked(
    lab: TestClient,
) -> None:
    """Issue 30 point 10: not "exp2-stw stw" but the preset, the controller's title and the
    start time; the default session's runs are everybody's, so every browser's list marks them."""
    assert lab.post("/api/sessions", json={"id": "mine", "preset": "exp2-stw"}).status_code == 201
    for sid in ("mine", "default"):
        _step(lab, sid, 50)
        assert lab.post(f"/api/sessions/{sid}/control", json={"action": "reset"}).status_code == 200
    runs_of(lab).flush()
    runs = {r["session"]: r for r in lab.get("/api/runs").json() if r["state"] == "stored"}
    mine, shared = runs["mine"], runs["default"]
    title, when = mine["name"].removeprefix("exp2-stw · Super-twisting (STW) · "), mine["created"]
    assert title in {time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(t)) for t in (when - 1.0, when)}, mine["name"]
    assert shared["name"].startswith(f"{shared['preset']} · Adaptive super-twisting (ASTW, the paper's) · ")
    assert (mine["shared"], shared["shared"]) == (False, True)
    other = {r["id"]: r for r in TestClient(lab.app).get("/api/runs").json()}  # another browser
    assert mine["id"] not in other and other[shared["id"]]["shared"] is True
