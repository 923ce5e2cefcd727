"""Export: the run as CSV (streamed; a time window, one row in ``every``, chosen columns) and its replay document."""

from __future__ import annotations

import itertools
import re
import time
from collections.abc import Iterable, Iterator
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Query
from fastapi.responses import StreamingResponse

from server.api.deps import JobsDep, SessionDep, SettingsDep
from server.api.models import ReplayDocument
from server.api.validation import validation_error
from server.jobs.heavy import iter_csv_offloaded
from server.jobs.reads import HeldStream, check_rows, run_csv_lines, take_slot
from server.jobs.readwork import RunSpan
from server.jobs.systemcsv import table_header, table_name, table_names, table_rows, table_system
from server.runs.recorder import refuse_missing, session_blocks, steps_between, time_slice, verify_session_rows
from sim_core.engine import layout as Lo
from sim_core.model.actuator import command_unit

router = APIRouter(prefix="/api/sessions", tags=["export"])

TimeQuery = Annotated[
    float | None, Query(ge=0.0, allow_inf_nan=False, description="simulation time, s (t1 >= t0: 422 otherwise)")
]
LostQuery = Annotated[
    Literal["refuse", "skip"],
    Query(description="rows the run library lost: refuse (410 with their range) or skip (export the others)"),
]
EveryQuery = Annotated[
    int, Query(ge=1, le=1_000_000, description="one row in every this many (decimation), from the first")
]
ColumnsQuery = Annotated[
    str | None,
    Query(
        max_length=2000,
        description="comma-separated columns to export, in the log's order (default: all); an unknown column: 422",
    ),
]
CHUNK_ROWS = 2000
_UNSAFE = re.compile(r"[^A-Za-z0-9_-]+")


def export_columns(text: str | None, system: str | None = None) -> list[str]:
    """The columns a ``columns`` query names, in the export's order for ``system``
    (``server/jobs/systemcsv.py``): a log column of another system's names its export column
    (theta1: q1) or, without one (z1), none; 422 at ``columns`` naming an unknown one or none exported."""
    every = table_names(system)
    if text is None:
        return every
    names = [c.strip() for c in text.split(",")]
    bad = [c for c in names if c not in every and c not in Lo.COLUMNS]
    wanted = {table_name(c, system) for c in names}  # (a log column of another system's: its q name)
    kept = [c for c in every if c in wanted]
    if bad or not kept:
        msg = f"unknown column {bad[0]!r} (docs/csv.md lists them)" if bad else "name at least one exported column"
        raise validation_error([{"loc": ("columns",), "msg": msg, "type": "value_error"}], ("query",))
    return kept


def export_name(preset: str | None, controller: str, suffix: str = ".csv") -> str:
    """A download's file name: ``iwip-<preset>-<controller>-<UTC date and time>`` (safe characters only)."""
    stamp = time.strftime("%Y-%m-%d_%H%M%S", time.gmtime())
    parts = [_UNSAFE.sub("-", p).strip("-") or "x" for p in (preset or "custom", controller)]
    return f"iwip-{parts[0]}-{parts[1]}-{stamp}{suffix}"


class Shape:
    """Keeps one exported row in ``every`` (counted over the whole export) and the columns ``idx``
    (indices into the export's columns, ``server/jobs/systemcsv.py``; None: all) of row arrays and of CSV text of every column."""

    def __init__(self, every: int, idx: list[int] | None) -> None:
        self.every, self.idx, self.seen = every, idx, 0

    def rows(self, rows: np.ndarray) -> np.ndarray:
        """The kept rows and columns of ``rows`` (the export's next rows)."""
        start = (-self.seen) % self.every
        self.seen += rows.shape[0]
        kept = rows[start :: self.every]
        return kept if self.idx is None else kept[:, self.idx]

    def text(self, text: str) -> str:
        """The kept lines and fields of CSV lines of every column (the export's next rows)."""
        if self.every == 1 and self.idx is None:
            self.seen += text.count("\n")
            return text
        lines = text.splitlines()
        start = (-self.seen) % self.every
        self.seen += len(lines)
        kept = lines[start :: self.every]
        if self.idx is not None:
            idx = self.idx
            kept = [",".join(fields[i] for i in idx) for fields in (line.split(",") for line in kept)]
        return "".join(line + "\n" for line in kept)


def window(log: np.ndarray, t0: float | None, t1: float | None) -> np.ndarray:
    """Rows with t0 <= t <= t1 (s; either bound optional); a view, never a copy."""
    a, b = time_slice(log, Lo.L_T, t0, t1)
    return log[a:b]


@router.get(
    "/{session_id}/export.csv", response_class=StreamingResponse, responses={200: {"content": {"text/csv": {}}}}
)
def export_csv(
    session: SessionDep,
    settings: SettingsDep,
    jobs: JobsDep,
    t0: TimeQuery = None,
    t1: TimeQuery = None,
    lost: LostQuery = "refuse",
    every: EveryQuery = 1,
    columns: ColumnsQuery = None,
) -> StreamingResponse:
    """Every control step since the last reset (or those with t0 <= t <= t1; one row in
    ``every``; the ``columns`` named), columns of ``sim_core.engine.layout.COLUMNS`` with their
    units in the header (``docs/csv.md``), the same bytes as ``iwip-lab simulate --out``; streamed in
    chunks of 2000 rows from a snapshot of the log (the run goes on meanwhile; rows older than
    the session's in-memory window come from the run library), formatted in
    a worker process (``server/jobs/heavy.py``), so exports never hold the server's GIL. A long
    export holds a job slot (429 at ``IWIP_MAX_JOBS``); 413 beyond ``IWIP_MAX_READ_ROWS`` rows.
    Rows the library does not have: 410 (lost; ``lost=skip`` leaves them out) or 409 (not written
    yet, its writes failing), with their range; a damaged stored part: 409 naming the run."""
    if t0 is not None and t1 is not None and t1 < t0:
        raise validation_error(
            [{"loc": ("t1",), "msg": f"t1 = {t1} is before t0 = {t0}", "type": "value_error"}], ("query",)
        )
    with session.lock:
        dt, k, in_memory, rec = session.sim.dt, session.sim.k, session.sim.log_start, session.recorder
        cfg = session.sim.config
        unit, preset, controller = command_unit(cfg), session.sim.preset, str(cfg["controller.name"])
    system = table_system(cfg)
    names, every_name = export_columns(columns, system), table_names(system)
    shape = Shape(every, None if names == every_name else [every_name.index(c) for c in names])
    a, b = steps_between(dt, t0, t1, k)
    check_rows(b - a, settings.max_read_rows, f"session {session.id}'s export")
    refuse_missing(session, a, b, lost)
    verify_session_rows(session, a, b)  # a damaged stored part answers 409 before the stream begins
    split = min(max(a, in_memory), b)
    older: Iterable[str] = ()
    if rec is not None and rec.run_id is not None and split > a:  # rows that left memory: read by the worker
        rec.store.flush()
        span = RunSpan(str(rec.store.library.path), rec.run_id, a, split, Lo.COLUMNS)
        older = run_csv_lines(span, t0, t1, system)
    newer = session_blocks(session, split, b)  # a snapshot of the in-memory rows
    slot = take_slot(jobs, b - a, Lo.N_L, "csv")

    def chunks() -> Iterator[bytes]:
        yield table_header(system, unit, names).encode("ascii")
        for text in older:
            yield shape.text(text).encode("ascii")
        for _step, rows in newer:
            kept = shape.rows(table_rows(window(rows, t0, t1), system))
            for text in itertools.islice(iter_csv_offloaded(kept, chunk_rows=CHUNK_ROWS), 1, None):
                yield text.encode("ascii")

    name = export_name(preset, controller)
    return HeldStream(
        chunks(),
        jobs,
        slot,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="{name}"'},
    )


@router.get("/{session_id}/config", response_model=ReplayDocument, response_model_exclude_unset=True)
def config(session: SessionDep) -> dict[str, Any]:
    """The replay document: configuration at the last reset, every live change with its step,
    and the number of steps; ``iwip-lab simulate --replay run.json`` repeats the run exactly."""
    return session.replay_document()
