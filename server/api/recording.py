"""Standalone HTML recordings (``server/view3d/recording.py``): a session's run or a stored run.

``GET /api/sessions/{id}/recording.html?t0=&t1=`` and ``GET /api/runs/{id}/recording.html``
answer one self-contained HTML file (3D and plots with a time slider, offline), as a
download. Rows older than a session's in-memory window, and a stored run's, are read from the
run library and decimated in the worker process (``server/jobs/reads.py``): the lab process
holds at most the recording's ``MAX_POINTS`` rows.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

import numpy as np
from fastapi import APIRouter, HTTPException, status
from fastapi.responses import HTMLResponse
from starlette.requests import HTTPConnection

from server.api.deps import OwnerDep, SessionDep
from server.api.export import LostQuery, TimeQuery
from server.api.validation import validation_error
from server.jobs.reads import run_grid_parts
from server.jobs.readwork import RunSpan
from server.runs.recorder import RunStore, refuse_lost, refuse_missing, session_blocks, steps_between
from server.sessions.session import Session
from server.view3d.recording import RECORD_COLUMNS, GridPart, RecordingError, build_html, joined, on_grid, stride_for
from sim_core.config.values import resolve
from sim_core.runlib import UnknownRunError
from sim_core.runlib.damage import reading

router = APIRouter(tags=["recording"])


def _answer(doc: str, filename: str) -> HTMLResponse:
    return HTMLResponse(doc, headers={"Content-Disposition": f'attachment; filename="{filename}"'})


def _make(rows: np.ndarray, **kw: Any) -> str:
    try:
        return build_html(rows, **kw)
    except RecordingError as exc:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(exc)) from None


def _session_rows(session: Session, a: int, b: int) -> np.ndarray:
    """The session's steps ``a..b-1`` on the recording's grid: the rows that left memory read and
    decimated in the worker process (``server/jobs/readwork.py``), the in-memory ones here."""
    with session.lock:
        in_memory, rec = session.sim.log_start, session.recorder
    stride = stride_for(b - a)
    split = min(max(a, in_memory), b)
    older: Iterable[GridPart] = ()
    if rec is not None and rec.run_id is not None and split > a:
        rec.store.flush()
        older = run_grid_parts(RunSpan(str(rec.store.library.path), rec.run_id, a, split, RECORD_COLUMNS), a, stride)
    newer = on_grid(session_blocks(session, split, b, list(RECORD_COLUMNS)), a, stride)
    return joined([*older, newer], a, stride)


def _stamp() -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())


@router.get("/api/sessions/{session_id}/recording.html", response_class=HTMLResponse)
def session_recording(
    session: SessionDep, t0: TimeQuery = None, t1: TimeQuery = None, lost: LostQuery = "refuse"
) -> HTMLResponse:
    """The session's run since its last reset (``t0``..``t1`` s, default all of it) as one
    standalone HTML file that plays the 3D and the plots back offline with a time slider; rows
    the run library does not have: 410 (lost; ``lost=skip`` leaves them out) or 409 (not written
    yet) naming them, as ``export.csv``'s."""
    with session.lock:
        sim = session.sim
        k, dt = sim.k, sim.dt
        config = dict(sim.config)
        events = [e.to_json() for e in sim.events]
        meta = {"preset": sim.preset, "controller": config["controller.name"], "session": session.id}
    if t0 is not None and t1 is not None and t1 < t0:
        raise validation_error(
            [{"loc": ("t1",), "msg": f"t1 = {t1} is before t0 = {t0}", "type": "value_error"}], ("query",)
        )
    a, b = steps_between(dt, t0, t1, k)
    refuse_missing(session, a, b, lost)
    doc = _make(
        _session_rows(session, a, b),
        config=config,
        title=f"IWIP Lab recording: session {session.id}",
        meta={**meta, "steps": b - a, "exported": _stamp()},
        events=events,
        dt=dt,
    )
    return _answer(doc, f"iwip-{session.id}-recording.html")


@router.get("/api/runs/{run_id}/recording.html", response_class=HTMLResponse)
def run_recording(run_id: str, conn: HTTPConnection, owner: OwnerDep, lost: LostQuery = "refuse") -> HTMLResponse:
    """A stored run (the run library) as one standalone HTML file (see the session's); a run
    that lost rows: 410 naming them (``lost=skip``: the others)."""
    store: RunStore | None = conn.app.state.runs
    if store is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the run library is off on this server (IWIP_RUNLIB)")
    store.flush()
    library = store.library
    try:
        with reading(run_id):  # a damaged run: 409 naming it (server/app.py)
            info = library.get_run(run_id, visible_to=owner)
            events = library.events(run_id)
    except UnknownRunError:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"unknown run {run_id!r}") from None
    first, steps = int(info["first_step"]), int(info["steps"])
    refuse_lost(info, first, steps, lost)
    stride = stride_for(steps - first)
    span = RunSpan(str(library.path), run_id, first, steps, RECORD_COLUMNS)
    rows = joined(run_grid_parts(span, first, stride), first, stride)  # read in the worker process
    name = str(info.get("name") or run_id)
    doc = _make(
        rows,
        config=resolve(info["config"]),
        title=f"IWIP Lab recording: {name}",
        meta={
            "preset": info.get("preset"),
            "controller": info.get("controller"),
            "run": run_id,
            "steps": steps - first,
            "exported": _stamp(),
        },
        events=events,
        dt=float(info["dt"]),
    )
    return _answer(doc, f"iwip-run-{run_id}-recording.html")
