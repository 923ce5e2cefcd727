"""Ghost pendulums in a session's 3D view (``server/view3d/ghosts.py``): set, read, turn off.

``POST /api/sessions/{id}/ghosts`` with ``result`` (a compare result of this session or
browser, ``POST /api/compare``) or ``run`` (a stored run of the run library this browser
may see, kept as a reference) and the asking page's id ``page``; ``GET`` lists every ghost
set of the session (any page's); ``DELETE`` turns them all off, from any page (``?page=``:
only that page's; ``?kind=``: only compare or reference ghosts).
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query, Request
from pydantic import BaseModel, ConfigDict, Field, model_validator

from server.api.compare import get_result
from server.api.deps import OwnerDep, SessionDep
from server.api.tool_models import Ghosts
from server.api.validation import exactly_one_schema
from server.sessions.errors import SessionError
from server.sessions.session import Session
from server.view3d import ghosts
from sim_core.runlib.damage import guarded, reading

router = APIRouter(prefix="/api", tags=["ghosts"])

PAGE_ID = r"^[A-Za-z0-9_-]{6,40}$"
MAX_POINTS = 20_000  # points of a reference run's trace (a longer run is decimated)


class GhostsRequest(BaseModel):
    """``POST /api/sessions/{id}/ghosts``: one of ``result`` or ``run``, and the asking page."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra=exactly_one_schema("result", "run"))
    result: str | None = Field(default=None, max_length=40, description="a POST /api/compare answer's id")
    run: str | None = Field(default=None, max_length=64, description="a stored run's id (the run library)")
    page: str | None = Field(
        default=None, pattern=PAGE_ID, description="the asking page's id: the ghosts are drawn in its 3D views only"
    )

    @model_validator(mode="after")
    def _one_source(self) -> GhostsRequest:
        if (self.result is None) == (self.run is None):
            raise ValueError("give exactly one of 'result' (a compare result) or 'run' (a stored run)")
        return self


def _not_found(message: str) -> SessionError:
    err = SessionError(message)
    err.status_code = 404
    return err


def reference_trace(request: Request, run_id: str, owner: str) -> tuple[dict[str, Any], float]:
    """(ghost trace, duration s) of stored run ``run_id`` as ``owner`` may see it (404 if not)."""
    store = getattr(request.app.state, "runs", None)
    if store is None:
        err = SessionError("the run library is off on this server (no stored runs to keep as a reference)")
        err.status_code = 409
        raise err
    store.flush(timeout=5.0)  # rows the writer thread still holds (a run archived just now)
    library = store.library
    try:
        with reading(run_id):  # a damaged run: 409 naming it (server/app.py)
            info = library.get_run(run_id, visible_to=owner)
    except KeyError:
        raise _not_found(f"unknown run {run_id!r}") from None
    steps = int(info.get("steps") or 0)
    every = max(1, -(-steps // MAX_POINTS))
    stored = guarded(run_id, library.iter_rows(run_id, columns=["t", "theta1", "theta2"]))
    parts = [rows[(-a) % every :: every] for a, rows in stored]
    t, th1, th2 = ([], [], []) if not parts else _columns(parts)
    label = str(info.get("name") or run_id)
    duration = float(t[-1]) if len(t) else 0.0
    return ghosts.trace(label, t, th1, th2), duration


def _columns(parts: list[Any]) -> tuple[Any, Any, Any]:
    import numpy as np

    rows = np.concatenate(parts)
    return rows[:, 0], rows[:, 1], rows[:, 2]


def _status(session: Session) -> dict[str, Any]:
    return ghosts.status(session.id, preset=session.sim.preset)


@router.post("/sessions/{session_id}/ghosts", response_model=Ghosts, response_model_exclude_unset=True)
def set_ghosts(req: GhostsRequest, request: Request, session: SessionDep, owner: OwnerDep) -> dict[str, Any]:
    """Draw a compare result's runs (one ghost per controller, looping) or a stored run (one
    reference ghost) faintly beside the live pendulum, at the live run's time, in the 3D
    views of ``page`` (every 3D view of the session without one). Replaces that page's
    ghosts of the same kind. 404: the result or run is not there for this session/browser."""
    preset = session.sim.preset
    if req.result is not None:
        ghosts.set_compare(session.id, get_result(req.result, session.id, owner), page=req.page, preset=preset)
    else:
        assert req.run is not None
        trace, duration = reference_trace(request, req.run, owner)
        ghosts.set_ghosts(
            session.id, [trace], kind="reference", source=req.run, duration=duration, page=req.page, preset=preset
        )
    return _status(session)


@router.get("/sessions/{session_id}/ghosts", response_model=Ghosts, response_model_exclude_unset=True)
def get_ghosts(session: SessionDep) -> dict[str, Any]:
    """Every ghost set of the session (``ghosts``: page, kind, source, labels, duration s,
    frames drawn, run time t s last drawn) and the newest compare set's ``result``,
    ``controllers``, ``duration`` (None: no compare ghosts)."""
    return _status(session)


@router.delete("/sessions/{session_id}/ghosts", response_model=Ghosts, response_model_exclude_unset=True)
def delete_ghosts(
    session: SessionDep,
    page: str | None = Query(default=None, pattern=PAGE_ID, description="only this page's ghosts"),
    kind: str | None = Query(default=None, pattern="^(compare|reference)$", description="only this kind"),
) -> dict[str, Any]:
    """Turn the session's ghosts off (idempotent): all of them, from any page, or ``page``'s."""
    ghosts.clear_ghosts(session.id, page=page, kind=kind, every_page=page is None)
    return _status(session)
