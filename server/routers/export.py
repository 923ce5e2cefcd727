"""Export: the run as CSV (streamed, optionally a time window) and its replay document."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Query
from fastapi.responses import StreamingResponse

from sim_core import layout as Lo

from ..deps import SessionDep
from ..heavy import iter_csv_offloaded
from ..validation import validation_error

router = APIRouter(prefix="/api/sessions", tags=["export"])

TimeQuery = Annotated[float | None, Query(ge=0.0, allow_inf_nan=False, description="simulation time, s")]
CHUNK_ROWS = 2000


def window(log: np.ndarray, t0: float | None, t1: float | None) -> np.ndarray:
    """Rows with t0 <= t <= t1 (s; either bound optional); a view, never a copy."""
    if log.shape[0] == 0 or (t0 is None and t1 is None):
        return log
    t = log[:, Lo.L_T]
    a = 0 if t0 is None else int(np.searchsorted(t, t0 - 1e-12, side="left"))
    b = log.shape[0] if t1 is None else int(np.searchsorted(t, t1 + 1e-12, side="right"))
    return log[a:b]


@router.get(
    "/{session_id}/export.csv", response_class=StreamingResponse, responses={200: {"content": {"text/csv": {}}}}
)
def export_csv(session: SessionDep, t0: TimeQuery = None, t1: TimeQuery = None) -> StreamingResponse:
    """Every control step since the last reset (or those with t0 <= t <= t1), columns of
    ``sim_core.layout.COLUMNS``, the same bytes as ``iwip-lab simulate --out``; streamed in
    chunks of 2000 rows from a snapshot of the log (the run goes on meanwhile), formatted in
    a worker process (``server/heavy.py``), so exports never hold the server's GIL."""
    if t0 is not None and t1 is not None and t1 < t0:
        raise validation_error(
            [{"loc": ("t1",), "msg": f"t1 = {t1} is before t0 = {t0}", "type": "value_error"}], ("query",)
        )
    log, _dt = session.log_snapshot()
    rows = window(log, t0, t1)

    def chunks() -> Iterator[bytes]:
        for text in iter_csv_offloaded(rows, chunk_rows=CHUNK_ROWS):
            yield text.encode("ascii")

    name = f"iwip-{session.id}.csv"
    return StreamingResponse(
        chunks(), media_type="text/csv", headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )


@router.get("/{session_id}/config")
def config(session: SessionDep) -> dict[str, Any]:
    """The replay document: configuration at the last reset, every live change with its step,
    and the number of steps; ``iwip-lab simulate --replay run.json`` repeats the run exactly."""
    return session.replay_document()
