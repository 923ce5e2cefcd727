"""The run library over HTTP: list, read, download (CSV, replay JSON, .mat), rename, tag, delete;
and a session's rows over any time range, reaching back through the library.

Runs are private like sessions (``server/auth/privacy.py``): a run belongs to the browser that
created its session; runs of the shared ``default`` session (and of sessions made in-process)
are everybody's. Anybody else's run does not exist (404).

A damaged run (``sim_core/runlib/damage.py``) answers 409 naming it and the request that deletes
it (``server/app.py``); a CSV is checked whole before its first byte is sent; DELETE works on it.
"""

from __future__ import annotations

import itertools
import json
import math
import sqlite3
from collections.abc import Callable, Iterable
from functools import partial
from typing import Annotated, Any, Literal, NamedTuple

import numpy as np
from fastapi import APIRouter, Body, HTTPException, Query, Response, status
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.requests import HTTPConnection

from server.api.deps import JobsDep, OwnerDep, SessionDep, SettingsDep
from server.api.export import LostQuery
from server.api.models import ReplayDocument, Rows, RunDetail, RunInfo
from server.api.validation import validation_error
from server.jobs.heavy import offloaded
from server.jobs.pool import JobPool
from server.jobs.reads import (
    HeldStream,
    check_rows,
    iter_rows_json,
    run_csv_lines,
    run_pieces,
    session_pieces,
    take_slot,
)
from server.jobs.readwork import (
    RunSpan,
    iter_decimated,
    mat_bytes,
    run_frame,
    run_mat_bytes,
    run_replay_text,
)
from server.jobs.systemcsv import table_header, table_system
from server.runs.recorder import (
    RunStore,
    info_public,
    refuse_lost,
    refuse_missing,
    session_blocks,
    steps_between,
    verify_session_rows,
)
from server.settings import Settings
from sim_core.config.values import to_json
from sim_core.engine import budget as B
from sim_core.engine import layout as Lo
from sim_core.model.actuator import command_unit
from sim_core.runlib import RunLibrary, RunLibraryError, UnknownRunError, mat_meta
from sim_core.runlib.damage import (
    DamagedRunError,
    delete_damaged,
    is_damage,
    readable_runs,
    reading,
    verify_rows,
)

router = APIRouter(prefix="/api/runs", tags=["runs"])
session_router = APIRouter(prefix="/api/sessions", tags=["runs"])

DEFAULT_POINTS = 100_000
MAX_POINTS = 1_000_000
CSV_CHUNK_ROWS = 2000  # rows of one CSV chunk formatted in the worker process
TimeQuery = Annotated[
    float | None, Query(ge=0.0, allow_inf_nan=False, description="simulation time, s (t1 >= t0: 422 otherwise)")
]
ColumnsQuery = Annotated[
    str | None,
    Query(
        max_length=2000,
        description="comma-separated columns of layout.COLUMNS (default: all)",
        json_schema_extra={"pattern": f"^({'|'.join(Lo.COLUMNS)})(,({'|'.join(Lo.COLUMNS)}))*$"},
    ),
]
PointsQuery = Annotated[
    int,
    Query(ge=2, le=MAX_POINTS, description="most rows answered: every k-th step (k as small as fits) plus the last"),
]
FormatQuery = Annotated[Literal["json", "binary"], Query(description="json, or binary frames as the stream's")]

Blocks = Callable[[int, int | None, list[str]], Iterable[tuple[int, np.ndarray]]]

# rows and replay.json write their own bytes (a Response): their models document the JSON, FastAPI does not check it
ROWS_ANSWER: dict[int | str, dict[str, Any]] = {
    200: {"content": {"application/octet-stream": {}}, "description": "format=json (Rows) or binary (a batch frame)"}
}
MAT_ANSWER: dict[int | str, dict[str, Any]] = {200: {"content": {"application/x-matlab-data": {}}}}


def _runs(conn: HTTPConnection) -> RunStore:
    store: RunStore | None = conn.app.state.runs
    if store is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the run library is off on this server (IWIP_RUNLIB)")
    return store


def _unknown(run_id: str) -> HTTPException:
    return HTTPException(status.HTTP_404_NOT_FOUND, f"unknown run {run_id!r}")


def _visible(conn: HTTPConnection, run_id: str, owner: str) -> tuple[RunLibrary, dict[str, Any]]:
    library = _runs(conn).library
    try:
        with reading(run_id):
            return library, library.get_run(run_id, visible_to=owner)
    except UnknownRunError:
        raise _unknown(run_id) from None
    except DamagedRunError:
        if not _may_see_damaged(library, run_id, owner):
            raise _unknown(run_id) from None
        raise


def _may_see_damaged(library: RunLibrary, run_id: str, owner: str) -> bool:
    """Whether ``owner`` may see run ``run_id``, whose row is damaged: its owner read alone (a run
    whose owner does not read either is everybody's: its 409 says no more than its id)."""
    try:
        with reading(run_id):
            run_owner = library.owner(run_id)
    except UnknownRunError:
        return False
    except DamagedRunError:
        return True
    return run_owner is None or run_owner == owner


def _library_error(exc: RunLibraryError, where: str = "body") -> Exception:
    return validation_error([{"loc": (exc.field,), "msg": exc.message, "type": "value_error"}], (where,))


def parse_columns(text: str | None) -> list[str]:
    """The columns a ``?columns=`` asks for (422 naming ``columns`` on an unknown or repeated one)."""
    if text is None or text == "":
        return list(Lo.COLUMNS)
    names = [c.strip() for c in text.split(",")]
    for c in names:
        if c not in Lo.L:
            raise validation_error(
                [{"loc": ("columns",), "msg": f"unknown column {c!r}; see layout.COLUMNS", "type": "value_error"}],
                ("query",),
            )
    if len(set(names)) != len(names):
        raise validation_error(
            [{"loc": ("columns",), "msg": "a column is repeated", "type": "value_error"}], ("query",)
        )
    return names


def _check_times(t0: float | None, t1: float | None) -> None:
    if t0 is not None and t1 is not None and t1 < t0:
        raise validation_error(
            [{"loc": ("t1",), "msg": f"t1 = {t1} is before t0 = {t0}", "type": "value_error"}], ("query",)
        )


class RowsQuery(NamedTuple):
    """What a rows request asks for: t0, t1 (s), columns, max_points, format."""

    t0: float | None
    t1: float | None
    columns: str | None
    max_points: int
    fmt: str


def range_answer(
    source: Blocks | tuple[str, str],
    query: RowsQuery,
    *,
    k: int,
    dt: float,
    start: int,
    jobs: JobPool,
    older: tuple[str, str, int] | None = None,
) -> Response:
    """The rows over [t0, t1] s of a session (``source``: its blocks) or of a stored run
    (``source``: library path and run id), decimated to at most ``max_points`` rows; a large
    answer holds a job slot (``server/jobs/reads.py``). Made in the worker process: JSON
    streamed piece by piece, binary one frame (at most ``max_points`` x columns x 8 B).
    ``older``: (library path, run id, step) of a session whose steps before ``step`` are
    read from the library file (JSON: by the worker process; the lab's writer flushed first)."""
    t0, t1, columns, max_points, fmt = query
    _check_times(t0, t1)
    names = parse_columns(columns)
    with_t = names if "t" in names else ["t", *names]
    a, b = steps_between(dt, t0, t1, k)
    a = max(a, start)
    b = max(a, b)
    stride = max(1, math.ceil((b - a) / (max_points - 1))) if b > a else 1
    slot = take_slot(jobs, min(max_points, (b - a) // stride + 2), len(names), fmt)
    span = RunSpan(source[0], source[1], a, b, with_t, "t" not in names) if isinstance(source, tuple) else None
    newer: Iterable[tuple[int, np.ndarray]] = ()  # a session's in-memory rows, decimated (numpy slices)
    if not isinstance(source, tuple):  # a session: its steps before older's from the library file
        split = a if older is None else min(max(a, older[2]), b)
        parts = iter_decimated(source(split, b, with_t), stride, 0, t0, t1)
        newer = ((step, rows if "t" in names else rows[:, 1:]) for step, rows in parts)
        if older is not None and split > a:
            span = RunSpan(older[0], older[1], a, split, with_t, "t" not in names)
    if fmt == "binary":  # one frame: the stored rows decoded and the frame made in the worker
        meta = {"dt": dt, "columns": names, "available_from": start * dt}
        try:
            frame = offloaded(partial(run_frame, a=a, b=b, names=names), span, stride, t0, t1, meta, list(newer))
        finally:
            if slot is not None:
                jobs.release(slot)
        return Response(frame, media_type="application/octet-stream")
    head = {"stride": stride, "dt": dt, "columns": names, "available_from": start * dt}
    pieces = session_pieces(newer)
    if span is not None:
        pieces = itertools.chain(run_pieces(span, stride, t0, t1), pieces)
    return HeldStream(iter_rows_json(head, pieces, a), jobs, slot, media_type="application/json")


# ---------------------------------------------------------------------------------- runs
@router.get("", response_model=list[RunInfo], response_model_exclude_unset=True)
def list_runs(conn: HTTPConnection, owner: OwnerDep) -> list[dict[str, Any]]:
    """The runs this browser may see, newest first (RunInfo in ``docs/api.md``; no config)."""
    runs, _damaged = readable_runs(_runs(conn).library, visible_to=owner)  # a damaged row: left out
    return [info_public(i) for i in runs]


@router.get("/{run_id}", response_model=RunDetail, response_model_exclude_unset=True)
def get_run(run_id: str, conn: HTTPConnection, owner: OwnerDep) -> dict[str, Any]:
    """One run: its RunInfo with its configuration at the start and its events."""
    library, info = _visible(conn, run_id, owner)
    with reading(run_id):
        return {**info_public(info), "event_list": library.events(run_id)}


@router.get("/{run_id}/rows", response_model=Rows, responses=ROWS_ANSWER)
def run_rows(
    run_id: str,
    conn: HTTPConnection,
    owner: OwnerDep,
    t0: TimeQuery = None,
    t1: TimeQuery = None,
    columns: ColumnsQuery = None,
    max_points: PointsQuery = DEFAULT_POINTS,
    format: FormatQuery = "json",
    lost: LostQuery = "refuse",
    *,
    jobs: JobsDep,
) -> Response:
    """A stored run's rows with t0 <= t <= t1 s, ``columns``, at most ``max_points`` rows; 410
    naming the range if it lost rows of the window (``lost=skip``: the others, as CSV's)."""
    library, info = _visible(conn, run_id, owner)
    _check_times(t0, t1)
    a, b = steps_between(info["dt"], t0, t1, info["steps"])
    refuse_lost(info, max(a, info["first_step"]), b, lost)
    verify_rows(library, run_id)  # a damaged stored block answers 409 before the first byte
    query = RowsQuery(t0, t1, columns, max_points, format)
    source = (str(library.path), run_id)
    return range_answer(source, query, k=info["steps"], dt=info["dt"], start=info["first_step"], jobs=jobs)


@router.get("/{run_id}/export.csv", response_class=StreamingResponse, responses={200: {"content": {"text/csv": {}}}})
def run_csv(
    run_id: str,
    conn: HTTPConnection,
    owner: OwnerDep,
    settings: SettingsDep,
    jobs: JobsDep,
    lost: LostQuery = "refuse",
) -> StreamingResponse:
    """The run's stored rows as the lab's CSV (the bytes of ``iwip-lab simulate --out`` for the
    same steps), streamed block by block, formatted in the worker process; 413 beyond
    ``IWIP_MAX_READ_ROWS`` rows; 410 naming the range if it lost rows (``lost=skip``: the
    others); 409 naming the run if a stored block is damaged (checked before the first byte)."""
    library, info, rows = _whole_run(conn, run_id, owner, lost)
    check_rows(rows, settings.max_read_rows, f"run {run_id}")
    verify_rows(library, run_id)  # (streamed: a damage met once it began could only cut it)
    slot = take_slot(jobs, rows, Lo.N_L, "csv")
    span = RunSpan(str(library.path), run_id, info["first_step"], info["steps"], Lo.COLUMNS)
    cfg = info.get("config") or {}
    system = table_system(cfg)
    texts = itertools.chain([table_header(system, command_unit(cfg))], run_csv_lines(span, system=system))
    return HeldStream(
        (text.encode("ascii") for text in texts),
        jobs,
        slot,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="iwip-run-{run_id}.csv"'},
    )


def _whole_run(conn: HTTPConnection, run_id: str, owner: str, lost: str) -> tuple[RunLibrary, dict[str, Any], int]:
    """A stored run to export whole: (its library, its info, its rows), visible to ``owner``
    (404 otherwise); 410 (:func:`refuse_lost`) if it lost rows, unless ``lost`` is skip."""
    library, info = _visible(conn, run_id, owner)
    refuse_lost(info, info["first_step"], info["steps"], lost)
    return library, info, info["steps"] - info["first_step"]


@router.get("/{run_id}/replay.json", response_model=ReplayDocument)
def run_replay(run_id: str, conn: HTTPConnection, owner: OwnerDep) -> Response:
    """The run's replay document: ``iwip-lab simulate --replay`` repeats it exactly."""
    library, _info = _visible(conn, run_id, owner)
    return Response(  # (a damaged run: the worker's DamagedRunError, 409)
        offloaded(run_replay_text, str(library.path), run_id),  # (its size: IWIP_MAX_RUN_EVENTS changes at most)
        media_type="application/json",
        headers={"Content-Disposition": f'attachment; filename="iwip-run-{run_id}.json"'},
    )


@router.get("/{run_id}/export.mat", response_class=Response, responses=MAT_ANSWER)
def run_mat(
    run_id: str,
    conn: HTTPConnection,
    owner: OwnerDep,
    settings: SettingsDep,
    jobs: JobsDep,
    lost: LostQuery = "refuse",
) -> Response:
    """The run as a MATLAB .mat file (one vector per column, ``meta``; ``sim_core/io/matio.py``),
    built in the worker process from the rows in memory: refused (413) beyond the session log
    budget (``IWIP_SESSION_LOG_BUDGET``); 410 if it lost rows (as CSV's); 409 if damaged."""
    library, info, rows = _whole_run(conn, run_id, owner, lost)
    _check_mat_size(rows, settings)
    slot = take_slot(jobs, rows, Lo.N_L, "mat")  # (a damaged run: the worker's DamagedRunError, 409)
    try:
        system = table_system(info.get("config") or {})
        data = offloaded(run_mat_bytes, str(library.path), run_id, mat_meta(run_id, info), None, None, system)
        return _mat_response(data, f"iwip-run-{run_id}.mat")
    finally:
        if slot is not None:
            jobs.release(slot)


class RunPatch(BaseModel):
    """A new name and/or tags for a run."""

    model_config = ConfigDict(extra="forbid")
    name: str | None = Field(default=None, max_length=200, description="1-200 characters")
    tags: list[str] | None = Field(default=None, max_length=32, description="at most 32 tags of letters, digits, -_.:")


@router.patch("/{run_id}", response_model=RunInfo, response_model_exclude_unset=True)
def patch_run(run_id: str, conn: HTTPConnection, owner: OwnerDep, req: RunPatch = Body(...)) -> dict[str, Any]:  # noqa: B008
    """Rename and/or re-tag a run; answers its RunInfo."""
    library, _info = _visible(conn, run_id, owner)
    try:
        with reading(run_id):
            if req.name is not None:
                library.rename(run_id, req.name)
            if req.tags is not None:
                library.tag(run_id, req.tags)
            return info_public(library.get_run(run_id))
    except DamagedRunError:
        raise
    except RunLibraryError as exc:
        raise _library_error(exc) from None


@router.delete("/{run_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_run(run_id: str, conn: HTTPConnection, owner: OwnerDep) -> Response:
    """Delete a stored run (409 while it is still being recorded); a damaged one too, as far as
    its damage lets SQLite (409 naming it when its row cannot go)."""
    library = _deletable(conn, run_id, owner)
    try:
        try:
            library.delete(run_id)
        except (sqlite3.DatabaseError, ValueError) as exc:
            if isinstance(exc, RunLibraryError | UnknownRunError) or not is_damage(exc):
                raise
            delete_damaged(library.path, run_id)
    except UnknownRunError:
        raise _unknown(run_id) from None
    except DamagedRunError:
        raise
    except RunLibraryError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, exc.message) from None
    return Response(status_code=status.HTTP_204_NO_CONTENT)


def _deletable(conn: HTTPConnection, run_id: str, owner: str) -> RunLibrary:
    """The library, if run ``run_id`` is visible to ``owner`` (404 otherwise), damaged or not."""
    try:
        return _visible(conn, run_id, owner)[0]
    except DamagedRunError:
        return _runs(conn).library  # (_visible answered 404 for another's)


def _mat_response(data: bytes, name: str) -> Response:
    return Response(
        data,
        media_type="application/x-matlab-data",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


def _check_mat_size(rows: int, settings: Settings) -> None:
    if B.log_bytes(rows) > settings.session_log_budget:
        raise HTTPException(
            status.HTTP_413_CONTENT_TOO_LARGE,
            f"{B.describe(rows)} exceed the session log budget of {B.human(settings.session_log_budget)} "
            "(IWIP_SESSION_LOG_BUDGET) for a .mat export (built in memory); download the CSV (streamed)",
        )


# ---------------------------------------------------------------------------------- sessions
@session_router.get("/{session_id}/rows", response_model=Rows, responses=ROWS_ANSWER)
def session_rows(
    session: SessionDep,
    t0: TimeQuery = None,
    t1: TimeQuery = None,
    columns: ColumnsQuery = None,
    max_points: PointsQuery = DEFAULT_POINTS,
    format: FormatQuery = "json",
    lost: LostQuery = "refuse",
    *,
    jobs: JobsDep,
) -> Response:
    """The session's rows since its last reset with t0 <= t <= t1 s (older than its in-memory
    window: from the run library), ``columns``, at most ``max_points`` rows; rows of the window
    the library does not have: 410 or 409 naming them, as the CSV's (``lost=skip``: the others)."""
    with session.lock:
        k, dt, in_memory, rec = session.sim.k, session.sim.dt, session.sim.log_start, session.recorder
        start = 0 if rec is not None else in_memory
    _check_times(t0, t1)
    a, b = steps_between(dt, t0, t1, k)
    refuse_missing(session, a, b, lost)
    verify_session_rows(session, a, b)  # a damaged stored part of the range: 409 before the first byte
    older = None
    if rec is not None and rec.run_id is not None and in_memory > 0:
        rec.store.flush()  # (the worker reads the library file: every row handed over written)
        older = (str(rec.store.library.path), rec.run_id, in_memory)

    def blocks(a: int, b: int | None, names: list[str]) -> Iterable[tuple[int, np.ndarray]]:
        return session_blocks(session, a, b, names)

    query = RowsQuery(t0, t1, columns, max_points, format)
    return range_answer(blocks, query, k=k, dt=dt, start=start, jobs=jobs, older=older)


@session_router.get("/{session_id}/export.mat", response_class=Response, responses=MAT_ANSWER)
def session_mat(session: SessionDep, settings: SettingsDep, jobs: JobsDep, lost: LostQuery = "refuse") -> Response:
    """The session's run since its last reset as a MATLAB .mat file (rows older than its window
    from the run library), built in the worker process; refused (413) beyond the session log
    budget (``IWIP_SESSION_LOG_BUDGET``, built in memory); rows the library does not have: 410
    or 409 as the CSV's."""
    with session.lock:
        _check_mat_size(session.sim.k, settings)
        k = session.sim.k
    refuse_missing(session, 0, k, lost)
    with session.lock:
        dt, sim, rec = session.sim.dt, session.sim, session.recorder
        split = min(sim.log_start, k) if rec is not None and rec.run_id is not None else 0
        newer = session_blocks(session, split, k)  # the in-memory rows (the older: read by the worker)
        meta = {
            "session": session.id,
            "preset": sim.preset or "",
            "reading": sim.reading or "",
            "controller": str(sim.config["controller.name"]),
            "dt": dt,
            "config_json": json.dumps(to_json(sim.reset_config)),
        }
        system = table_system(sim.config)
    slot = take_slot(jobs, k, Lo.N_L, "mat")
    try:
        parts = [rows for _step, rows in newer]
        log = np.concatenate(parts) if parts else np.empty((0, Lo.N_L))
        if split > 0:
            assert rec is not None and rec.run_id is not None
            rec.store.flush()  # (the worker reads the library file: every row handed over written)
            data = offloaded(run_mat_bytes, str(rec.store.library.path), rec.run_id, meta, log, split, system)
        else:
            data = offloaded(mat_bytes, log, meta, system)
        return _mat_response(data, f"iwip-{session.id}.mat")
    finally:
        if slot is not None:
            jobs.release(slot)
