"""A full disk under the run library (issue 28): the session says recording stopped and why, the
health says degraded, the log says it once, the rows wait in memory and are written when space
comes back (the same run, no gap); past the budget the run records exactly which rows it lost,
and an export of rows the library does not have is a 409/410 naming them, never an empty CSV.

The disk fills for real and without root: ``RunLibrary.limit_pages`` lowers SQLite's
``max_page_count`` to the file's size (the writer's next page gets SQLite's own "database or
disk is full") and raises it again.
"""

from __future__ import annotations

import contextlib
import errno
import io
import logging
import re
import sqlite3
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from iwip_lab.cli.main import main as cli_main
from server.app import create_app
from server.realtime.schedule import tick_all
from server.runs.recorder import RECORDING, RunStore
from server.sessions.manager import SessionManager
from server.sessions.session import Session
from sim_core.runlib import CheckpointWriter, RunLibrary
from sim_core.runlib.losses import merged

from .helpers import headless, lab_settings, wait_for
from .test_units import FakeClock

FULL = "database or disk is full"  # SQLite's own words for SQLITE_FULL


@dataclass
class Lab:
    """A lab on a fake clock (ticked by the test) with its run library and an HTTP client."""

    runs: RunStore
    manager: SessionManager
    clock: FakeClock
    session: Session
    client: TestClient

    def run_for(self, seconds: float) -> None:
        """Tick the loop at 60 Hz through ``seconds`` of the fake clock (1 ms steps: 1000 rows a second)."""
        for _ in range(round(seconds * 60)):
            self.clock.now += 1 / 60
            tick_all(self.manager)

    def fill_disk(self) -> None:
        """No page more for the library: its next write fails as on a full disk."""
        self.runs.library.limit_pages(self.runs.library.page_count())


@pytest.fixture
def make_lab(tmp_path: Path) -> Iterator[Any]:
    labs: list[Lab] = []

    def make(**overrides: Any) -> Lab:
        settings = lab_settings(
            tick_hz=60.0,
            log_window=1.0,  # 1000 rows in memory: most of the run is only in the library
            runlib_checkpoint=0.5,
            runlib_retry=0.02,
            runlib_path=str(tmp_path / "runs.sqlite"),
            **overrides,
        )
        runs = RunStore(settings)
        clock = FakeClock()
        manager = SessionManager(settings, clock=clock, runs=runs)
        session = manager.get("default")  # public: the client reaches it without a cookie
        session.control("start")
        lab = Lab(runs, manager, clock, session, TestClient(create_app(settings, manager)))
        labs.append(lab)
        return lab

    yield make
    for lab in labs:
        lab.runs.library.limit_pages(None)
        lab.runs.close()


def stored_steps(runs: RunStore, run_id: str) -> tuple[list[int], np.ndarray]:
    """(the steps the library has for the run, their rows)."""
    steps: list[int] = []
    parts = []
    for first, rows in runs.library.iter_rows(run_id):
        steps.extend(range(first, first + rows.shape[0]))
        parts.append(rows)
    return steps, np.concatenate(parts)


@pytest.mark.integration  # a writer thread, an app, about 8 s of fake clock
def test_a_run_on_a_disk_that_fills_and_empties_again_loses_no_row(
    make_lab: Any, caplog: pytest.LogCaptureFixture
) -> None:
    lab = make_lab()
    s, runs = lab.session, lab.runs
    lab.run_for(2.0)
    assert runs.flush(timeout=30)
    with caplog.at_level(logging.WARNING, logger="iwip.runlib"):
        lab.fill_disk()
        lab.run_for(4.0)
        assert wait_for(lambda: runs.writer.refusals >= 10, timeout=30)  # tried again and again
        # shown at once: the session's reason (its status, its info), the health
        assert s.state == "running" and s.reason is not None
        assert s.reason.startswith(f"{RECORDING}stopped: ") and FULL in s.reason
        assert lab.client.get("/api/sessions/default").json()["reason"] == s.reason
        health = lab.client.get("/api/health").json()
        assert (health["status"], health["runlib"], health["runlib_error"]) == ("ok", "degraded", FULL)
        assert health["runlib_held_bytes"] > 0
        # the rows older than the window are not in the library yet: 409 naming them, not a header-only CSV
        answer = lab.client.get("/api/sessions/default/export.csv")
        assert answer.status_code == 409, answer.text
        missing = answer.json()["missing"]
        assert missing["lost"] is False and 0 < missing["first_step"] < missing["stop_step"] <= s.sim.log_start
        bundle = lab.client.get("/api/sessions/default/bundle.zip")  # whole or refused, as the CSV
        assert bundle.status_code == 409 and bundle.json()["missing"]["lost"] is False, bundle.text
        for read in ("rows?max_points=1000000", "rows?format=binary", "recording.html", "export.mat"):  # no gap
            answer = lab.client.get(f"/api/sessions/default/{read}")
            assert answer.status_code == 409 and answer.json()["missing"] == missing, (read, answer.text)
        newest = lab.client.get("/api/sessions/default/rows", params={"t0": s.sim.t - 0.5})  # in memory: served
        assert newest.status_code == 200 and newest.json()["n_rows"] > 0
        failing = [r for r in caplog.records if FULL in r.getMessage()]
        assert len(failing) == 1, [r.getMessage() for r in caplog.records]  # one line for the episode
        lab.runs.library.limit_pages(None)  # space comes back
        assert wait_for(lambda: runs.writer.failure is None, timeout=30)
        assert runs.flush(timeout=30)
    assert len(caplog.records) == 2 and "work again" in caplog.records[1].getMessage()
    assert s.reason is None and lab.client.get("/api/health").json()["runlib"] == "ok"
    lab.run_for(1.0)
    answer = lab.client.get("/api/sessions/default/export.csv")
    assert answer.status_code == 200 and answer.text.count("\n") == s.sim.k + 1  # the header and every step

    run_id = s.archive("finished")
    assert run_id is not None and runs.flush(timeout=30)
    run = runs.library.get_run(run_id)
    assert (run["steps"], run["lost_rows"], run["lost_ranges"]) == (s.sim.k, 0, [])
    twin = headless()
    twin.step(s.sim.k)
    steps, rows = stored_steps(runs, run_id)
    assert steps == list(range(s.sim.k)) and np.array_equal(rows, twin.log, equal_nan=True)


@pytest.mark.integration  # a writer thread, an app, about 6 s of fake clock
def test_past_the_budget_the_run_records_exactly_which_rows_it_lost(make_lab: Any, tmp_path: Path) -> None:
    lab = make_lab(runlib_queue_bytes=200_000)  # about 860 rows held for the library
    s, runs = lab.session, lab.runs
    lab.run_for(2.0)
    assert runs.flush(timeout=30)
    lab.fill_disk()
    lab.run_for(0.5)
    assert wait_for(lambda: runs.writer.failure is not None, timeout=30)
    lab.run_for(4.0)
    rec = s.recorder
    assert rec is not None and rec.lost_ranges  # 4,000 rows, 860 held: the rest are lost
    assert s.state == "running" and s.reason is not None and "lost past that budget: steps" in s.reason
    first_lost = rec.lost_ranges[0][0]
    answer = lab.client.get("/api/sessions/default/export.csv")
    assert answer.status_code == 410, answer.text
    assert answer.json()["missing"]["first_step"] == first_lost and answer.json()["missing"]["lost"] is True
    bundle = lab.client.get("/api/sessions/default/bundle.zip")
    assert bundle.status_code == 410 and bundle.json()["missing"]["first_step"] == first_lost, bundle.text
    runs.library.limit_pages(None)
    assert wait_for(lambda: runs.writer.failure is None, timeout=30)
    lab.run_for(1.0)
    assert s.reason is not None and s.reason.startswith(f"{RECORDING}lost steps {first_lost}-")
    start = s.sim.log_start  # (rows the library lost that are still in memory are served from there)
    n_lost = sum(max(0, min(b, start) - a) for a, b in merged(rec.lost_ranges))
    for read in ("rows?max_points=1000000", "rows?format=binary", "recording.html", "export.mat"):  # 410
        answer = lab.client.get(f"/api/sessions/default/{read}")
        assert answer.status_code == 410 and answer.json()["missing"]["first_step"] == first_lost, (read, answer.text)
    kept = lab.client.get("/api/sessions/default/rows", params={"max_points": 1_000_000, "lost": "skip"}).json()
    assert n_lost > 0 and kept["n_rows"] == s.sim.k - n_lost  # the others, every one
    run_id = s.archive("finished")
    assert run_id is not None and runs.flush(timeout=30)

    # what the library kept and what it says it lost cover every step exactly once
    run = runs.library.get_run(run_id)
    lost = [step for a, b in run["lost_ranges"] for step in range(a, b)]
    steps, rows = stored_steps(runs, run_id)
    assert run["steps"] == s.sim.k and run["lost_rows"] == len(lost) > 0
    assert sorted(steps + lost) == list(range(s.sim.k)) and not set(steps) & set(lost)
    assert run["lost_ranges"] == merged(rec.lost_ranges)  # what the session said
    twin = headless()
    twin.step(s.sim.k)
    assert np.array_equal(rows, twin.log[steps], equal_nan=True)  # the rows it kept are the run's

    # the range in the API, in `runs show`, and the exports of the stored run
    assert lab.client.get(f"/api/runs/{run_id}").json()["lost_ranges"] == run["lost_ranges"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli_main(["runs", "--db", str(tmp_path / "runs.sqlite"), "show", run_id]) == 0
    a, b = run["lost_ranges"][0]
    assert re.search(rf"lost steps {a}\.\.{b - 1} ", out.getvalue()), out.getvalue()
    answer = lab.client.get(f"/api/runs/{run_id}/export.csv")
    assert answer.status_code == 410 and answer.json()["missing"]["first_step"] == a, answer.text
    answer = lab.client.get(f"/api/runs/{run_id}/export.csv", params={"lost": "skip"})
    assert answer.status_code == 200 and answer.text.count("\n") == len(steps) + 1
    for read in ("rows", "rows?format=binary", "recording.html", "export.mat"):  # the stored run's: 410, the range
        answer = lab.client.get(f"/api/runs/{run_id}/{read}")
        assert answer.status_code == 410 and answer.json()["missing"]["first_step"] == a, (read, answer.text)
    answer = lab.client.get(f"/api/runs/{run_id}/rows", params={"max_points": 1_000_000, "lost": "skip"})
    assert answer.status_code == 200 and answer.json()["n_rows"] == len(steps)
    assert lab.client.get(f"/api/runs/{run_id}/recording.html", params={"lost": "skip"}).status_code == 200
    before = lab.client.get(f"/api/runs/{run_id}/rows", params={"t1": (a - 2) * s.sim.dt, "columns": "t"})
    assert before.status_code == 200 and before.json()["n_rows"] == a - 1  # a window before the loss: served
    assert lab.client.get(f"/api/runs/{run_id}/export.csv", params={"lost": "maybe"}).status_code == 422


@pytest.mark.unit
def test_the_writer_holds_a_refused_write_in_order_and_gives_it_up_only_at_close(tmp_path: Path) -> None:
    library = RunLibrary(tmp_path / "runs.sqlite")
    writer = CheckpointWriter(library, max_queue_bytes=2**20, retry_interval=0.01)
    rows = headless_rows(3 * 4096)
    run_id = library.begin_run(dt=1e-3, config={})
    assert writer.submit_rows(run_id, 0, rows[:4096]) and writer.flush(timeout=10)
    library.limit_pages(library.page_count())
    assert writer.submit_rows(run_id, 4096, rows[4096:8192])
    writer.add_events(run_id, [{"step": 5000, "kind": "set", "changes": {}}])
    assert wait_for(lambda: writer.refusals >= 3, timeout=10)
    assert writer.failure is not None and FULL in writer.failure.error
    assert writer.flush(timeout=10) is False  # at once: a reader does not wait for a full disk
    assert library.get_run(run_id)["events"] == 0  # the event waits behind the refused rows
    library.limit_pages(None)
    # flush() answers False at once until the writer's next retry has cleared the failure (on a busy machine, later)
    assert wait_for(lambda: writer.failure is None, timeout=30)
    assert writer.flush(timeout=10) and writer.failure is None and writer.failures == 1
    info = library.get_run(run_id)
    assert (info["steps"], info["events"], writer.errors) == (8192, 1, 0)
    assert np.array_equal(library.rows(run_id), rows[:8192], equal_nan=True)
    library.limit_pages(library.page_count())  # full again, and the lab stops: the rows are given up, counted
    assert writer.submit_rows(run_id, 8192, rows[8192:])
    assert wait_for(lambda: writer.failure is not None, timeout=10)
    writer.close(timeout=10)
    assert writer.dropped_rows == 4096 and writer.queued_bytes == 0 and writer.failures == 2
    library.limit_pages(None)
    library.close()


@pytest.mark.unit
@pytest.mark.parametrize(
    "error",
    [
        sqlite3.OperationalError("disk I/O error"),  # SQLITE_IOERR
        sqlite3.DatabaseError("database disk image is malformed"),  # a damaged file
        OSError(errno.EIO, "Input/output error"),
    ],
    ids=["io-error", "damaged-file", "os-eio"],
)
def test_an_io_error_or_a_damaged_file_is_held_said_once_and_written_when_it_works_again(
    tmp_path: Path, error: Exception, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Not only a full disk: any refusal of the disk holds the rows in order, sets the failure
    (what the session's reason and the health show) and logs one line for the episode."""
    library = RunLibrary(tmp_path / "runs.sqlite")
    writer = CheckpointWriter(library, max_queue_bytes=2**22, retry_interval=0.01)  # 4 MiB: both checkpoints
    rows = headless_rows(2 * 4096)
    run_id = library.begin_run(dt=1e-3, config={})
    append_blocks, broken = library.append_blocks, threading.Event()
    broken.set()

    def refusing(*args: Any, **kwargs: Any) -> Any:
        if broken.is_set():
            raise error
        return append_blocks(*args, **kwargs)

    monkeypatch.setattr(library, "append_blocks", refusing)
    with caplog.at_level(logging.WARNING, logger="iwip.runlib"):
        assert writer.submit_rows(run_id, 0, rows[:4096]) and writer.submit_rows(run_id, 4096, rows[4096:])
        assert wait_for(lambda: writer.refusals >= 5, timeout=10)
        assert writer.failure is not None and writer.failure.error == str(error)
        assert writer.queued_bytes == rows.nbytes and writer.flush(timeout=1) is False  # both held
        broken.clear()
        assert wait_for(
            lambda: writer.failure is None, timeout=30
        )  # the writer's next retry (flush answers False before it)
        assert writer.flush(timeout=10) and writer.failure is None
    levels = [r.levelno for r in caplog.records]
    assert levels == [logging.ERROR, logging.WARNING], [r.getMessage() for r in caplog.records]  # fails, works again
    assert (writer.errors, writer.failures, writer.dropped_rows) == (0, 1, 0)
    assert np.array_equal(library.rows(run_id), rows, equal_nan=True)
    writer.close(timeout=10)
    library.close()


def headless_rows(n: int) -> np.ndarray:
    """``n`` rows of a headless run (what the writer stores)."""
    sim = headless()
    sim.step(n)
    return np.array(sim.log)


@pytest.mark.unit
def test_the_page_knows_how_a_reason_about_recording_begins() -> None:
    page = Path(__file__).resolve().parents[2] / "web" / "js" / "main.js"
    assert f'const RECORDING = "{RECORDING}";' in page.read_text()  # the banner's test (server/runs/recorder.py)
