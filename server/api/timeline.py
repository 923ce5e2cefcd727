"""The timeline: the moment a session's pages look at (``view``) and resuming the run from a past moment (``fork``)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field, model_validator

from server.api.deps import JobsDep, SessionDep
from server.api.models import ForkAnswer, ViewAnswer
from server.api.validation import STRICT_INTEGER, config_error, exactly_one_schema, validation_error
from server.sessions import timeline
from sim_core import ConfigError

router = APIRouter(prefix="/api/sessions", tags=["timeline"])


def _at_least_zero(schema: dict[str, Any]) -> None:
    """In the document: a time or step of the run is >= 0 (its upper end is the run's present)."""
    for option in schema.get("anyOf", [schema]):
        if option.get("type") in ("number", "integer"):
            option["minimum"] = 0


class ViewRequest(BaseModel):
    """``PUT /api/sessions/{id}/view``: look at the paused run at ``t`` (s), or at its present (null)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    t: float | None = Field(
        ...,
        allow_inf_nan=False,
        description="simulation time to look at, s (0 <= t <= the run's t; outside the run: 422); null: live",
    )


class ForkRequest(BaseModel):
    """``POST /api/sessions/{id}/fork``: resume the run from ``t`` (s) or control step ``step``."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra=exactly_one_schema("t", "step"))

    t: float | None = Field(
        default=None,
        allow_inf_nan=False,
        description="simulation time to resume from, s (0 <= t <= the run's t; outside the run: 422)",
        json_schema_extra=_at_least_zero,
    )
    step: int | None = Field(
        default=None,
        description="control step to resume from (instead of t; 0 <= step <= the run's step; outside the run: "
        f"422); {STRICT_INTEGER}",
        json_schema_extra=_at_least_zero,
    )
    start: bool = Field(default=True, description="run on at once (false: stay paused at the fork)")

    @model_validator(mode="after")
    def _one_of(self) -> ForkRequest:
        if (self.t is None) == (self.step is None):
            raise ValueError("give exactly one of t (s) or step")
        return self


def _outside(exc: timeline.TimeOutsideRunError) -> Exception:
    return validation_error([{"loc": (exc.field,), "msg": exc.message, "type": "value_error"}], ("body",))


@router.get("/{session_id}/view", response_model=ViewAnswer, response_model_exclude_unset=True)
def get_view(session: SessionDep) -> dict[str, Any]:
    """The moment the session's pages look at: ``{"live", "view", "t_now", "step_now"}``."""
    return timeline.view_json(session)


@router.put("/{session_id}/view", response_model=ViewAnswer, response_model_exclude_unset=True)
def put_view(req: ViewRequest, session: SessionDep) -> dict[str, Any]:
    """Look at the paused run at time ``t`` (the 3D view shows the pendulum there), or back at
    its present (``null``). 409 while the run goes on; 422 at ``t`` outside the run."""
    try:
        timeline.set_view(session, req.t)
    except timeline.TimeOutsideRunError as exc:
        raise _outside(exc) from None
    return timeline.view_json(session)


@router.post("/{session_id}/fork", response_model=ForkAnswer, response_model_exclude_unset=True)
def fork(req: ForkRequest, session: SessionDep, jobs: JobsDep) -> dict[str, Any]:
    """Resume the run from a past moment with the settings in force now; the discarded run
    goes to the library (``forked``). Runs on a worker thread: the re-simulation of the run
    up to that moment never holds the event loop or the session's lock."""
    try:
        result = timeline.fork_session(session, jobs, step=req.step, t=req.t, start=req.start)
    except timeline.TimeOutsideRunError as exc:
        raise _outside(exc) from None
    except ConfigError as exc:
        raise config_error(exc) from None
    return {**result, "session": session.info()}
