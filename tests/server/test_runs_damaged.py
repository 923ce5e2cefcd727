"""A damaged run library over HTTP: every run route of every run answers below 500, the damaged
runs a JSON 409 naming them and their delete, the intact ones as before; DELETE removes a
damaged run; the lab keeps running (tests/core/damaged.py damages a real file)."""

from __future__ import annotations

import sqlite3
from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from sim_core.runlib import RunLibrary
from sim_core.runlib.damage import check
from tests.core.damaged import Damaged, damaged_library

from .helpers import manager_of, runs_of

# every route of a stored run that reads it: (method, path after /api/runs/{id}, body); * = reads every
# column of its rows (a damaged run: 409), + = some columns (409 where SQLite sees the damage, else < 500)
READS = [
    ("GET", "", None),
    ("GET", "/replay.json", None),
    ("GET", "/rows?max_points=300*", None),  # every column of every block: a damaged one among them
    ("GET", "/rows?format=binary&t0=4.2*", None),
    ("GET", "/rows?max_points=2&t0=4.5&t1=4.55*", None),
    ("GET", "/export.csv*", None),
    ("GET", "/export.mat*", None),
    ("GET", "/recording.html+", None),
    ("POST", "/api/sessions/default/ghosts+", None),  # a stored run as the 3D view's reference
    ("PATCH", "", {"name": "renamed", "tags": ["checked"]}),
]


@pytest.fixture
def damaged(tmp_path: Path) -> Damaged:
    return damaged_library(tmp_path / "runs.sqlite")


def test_every_run_route_of_a_damaged_library_answers_below_500_and_damaged_runs_name_themselves(
    make_client: Callable[..., TestClient], damaged: Damaged
) -> None:
    lab = make_client(runlib_path=str(damaged.path))
    assert sorted(r["id"] for r in lab.get("/api/runs").json()) == sorted(damaged.csv)  # their rows read
    answers = []
    for run in sorted(damaged.csv):
        for method, route, body in READS:
            path = route.rstrip("*+")
            if path.startswith("/api/"):
                r = lab.request(method, path, json={"run": run})
            else:
                r = lab.request(method, f"/api/runs/{run}{path}", json=body)
            answers.append(r.status_code)
            meets_damage = route.endswith("*") or (route.endswith("+") and run == damaged.page)
            if run == damaged.content and route.endswith("+"):
                assert r.status_code in (200, 409), (run, route, r.status_code, r.text[:300])
            elif run in damaged.damaged and meets_damage:
                assert r.status_code == 409, (run, route, r.status_code, r.text)
                assert r.headers["content-type"] == "application/json"
                error = r.json()
                assert error["run"] == run and error["delete"] == f"DELETE /api/runs/{run}"
                assert f"run {run} is damaged" in error["detail"]
            else:
                assert r.status_code == 200, (run, route, r.status_code, r.text[:300])
            if route == "/export.csv*" and run not in damaged.damaged:
                assert r.text == damaged.csv[run]  # as stored, byte for byte
    assert max(answers) < 500 and len(answers) == len(damaged.csv) * len(READS)

    for run in sorted(damaged.damaged):
        assert lab.delete(f"/api/runs/{run}").status_code == 204
        assert lab.get(f"/api/runs/{run}").status_code == 404
    assert sorted(r["id"] for r in lab.get("/api/runs").json()) == damaged.intact
    assert check(damaged.path).clean  # deleting the damaged runs removed every damaged page
    assert lab.get("/api/health").status_code == 200
    assert lab.post("/api/sessions", json={"id": "after"}).status_code == 201  # the lab keeps running
    r = lab.post("/api/sessions/after/control", json={"action": "step", "steps": 200})
    assert r.status_code == 200


def test_a_damaged_run_row_is_left_out_of_the_listing_and_answers_409(
    make_client: Callable[..., TestClient], damaged: Damaged
) -> None:
    hidden = damaged.intact[0]
    con = sqlite3.connect(damaged.path)
    with con:
        con.execute("UPDATE runs SET metrics = '{\"ise\": ' WHERE id = ?", (hidden,))  # its JSON cut short
    con.close()
    lab = make_client(runlib_path=str(damaged.path))
    listed = [r["id"] for r in lab.get("/api/runs").json()]
    assert sorted(listed) == sorted(set(damaged.csv) - {hidden})
    r = lab.get(f"/api/runs/{hidden}")
    assert r.status_code == 409 and r.json()["run"] == hidden
    assert lab.delete(f"/api/runs/{hidden}").status_code == 204
    assert lab.get(f"/api/runs/{hidden}").status_code == 404


def test_delete_goes_on_piece_by_piece_where_the_cascading_delete_meets_damage(
    make_client: Callable[..., TestClient], damaged: Damaged, monkeypatch: pytest.MonkeyPatch
) -> None:
    def malformed(self: RunLibrary, run_id: str) -> None:
        raise sqlite3.DatabaseError("database disk image is malformed")  # what SQLite says of a broken chain

    lab = make_client(runlib_path=str(damaged.path))
    monkeypatch.setattr(RunLibrary, "delete", malformed)
    assert lab.delete(f"/api/runs/{damaged.page}").status_code == 204
    assert lab.get(f"/api/runs/{damaged.page}").status_code == 404
    assert sorted(r["id"] for r in lab.get("/api/runs").json()) == sorted(set(damaged.csv) - {damaged.page})


def test_a_session_whose_stored_rows_are_damaged_answers_409_on_the_routes_reaching_back(
    make_client: Callable[..., TestClient], tmp_path: Path
) -> None:
    path = tmp_path / "runs.sqlite"
    lab = make_client(runlib_path=str(path), log_window=0.5, runlib_checkpoint=1e-6)
    assert lab.post("/api/sessions", json={"id": "w"}).status_code == 201
    assert lab.post("/api/sessions/w/control", json={"action": "step", "steps": 3000}).status_code == 200
    runs_of(lab).flush()
    session = manager_of(lab).get("w")
    run = session.recorder.run_id if session.recorder is not None else None
    assert run is not None and session.sim.log_start > 0  # its first rows are only in the library
    con = sqlite3.connect(path)
    with con:  # a block's bytes changed through SQLite itself: only the codec's checksum sees it
        (blob,) = con.execute("SELECT data FROM blocks WHERE run_id = ? ORDER BY first_step", (run,)).fetchone()
        bad = bytearray(blob)
        bad[len(bad) // 2] ^= 0xFF
        con.execute("UPDATE blocks SET data = ? WHERE run_id = ? AND first_step = 0", (bytes(bad), run))
    con.close()
    for route in ("rows", "rows?format=binary", "export.csv", "export.mat", "bundle.zip"):
        r = lab.get(f"/api/sessions/w/{route}")
        assert r.status_code == 409 and r.json()["run"] == run, (route, r.status_code, r.text[:200])
    assert lab.get("/api/sessions/w/rows?t0=2.9").status_code == 200  # rows still in memory read
    assert lab.get("/api/sessions/w/export.csv?t0=2.9").status_code == 200
    assert lab.post("/api/sessions/w/control", json={"action": "step", "steps": 100}).status_code == 200


def test_another_browsers_damaged_run_is_404_as_an_unknown_id(
    make_client: Callable[..., TestClient], damaged: Damaged
) -> None:
    cut = damaged.intact[0]  # its row damaged too
    con = sqlite3.connect(damaged.path)
    with con:
        con.execute("UPDATE runs SET owner = 'someone-else' WHERE id = ?", (damaged.page,))
        con.execute("UPDATE runs SET owner = 'someone-else', metrics = '{' WHERE id = ?", (cut,))
    con.close()
    lab = make_client(runlib_path=str(damaged.path))
    for run in (damaged.page, cut):
        for route in ("", "/rows", "/export.csv", "/export.mat", "/replay.json"):
            assert lab.get(f"/api/runs/{run}{route}").status_code == 404, (run, route)
        assert lab.delete(f"/api/runs/{run}").status_code == 404
    assert cut not in [r["id"] for r in lab.get("/api/runs").json()]
    assert lab.get(f"/api/runs/{damaged.content}/rows").status_code == 409  # a public one: named
