"""Sessions: create, list, read, delete; live parameter changes, run control and the push."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Query, Response, status

from server.api.deps import AccessDep, ManagerDep, OwnerDep, SessionDep
from server.api.models import Event, ParamsAnswer, PushAnswer, SessionInfo
from server.api.validation import (
    ControlRequest,
    CreateSessionRequest,
    DisturbanceRequest,
    ParamsPatch,
    config_error,
    parse_params,
)
from server.sessions import budget
from server.sessions.manager import build_simulation
from server.sessions.scenario import switch_controller
from sim_core import ConfigError, Simulation
from sim_core.config.presets import PresetError

router = APIRouter(prefix="/api/sessions", tags=["sessions"])
MAX_PAST_EVENTS = 1000  # events one request may ask for (a run may hold up to IWIP_MAX_RUN_EVENTS)

_PARAMS_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {
                "schema": {
                    **ParamsPatch.model_json_schema(ref_template="#/components/schemas/{model}"),
                    "minProperties": 1,  # at least one key (parse_params)
                }
            }
        },
    }
}


@router.get("", response_model=list[SessionInfo], response_model_exclude_unset=True)
def list_sessions(access: AccessDep, owner: OwnerDep) -> list[dict[str, Any]]:
    """SessionInfo of ``default`` and of this browser's private sessions (its own and those it joined)."""
    return [s.info() for s in access.visible(owner)]


@router.post("", status_code=status.HTTP_201_CREATED, response_model=SessionInfo, response_model_exclude_unset=True)
def create_session(
    req: CreateSessionRequest, manager: ManagerDep, access: AccessDep, owner: OwnerDep
) -> dict[str, Any]:
    """A new private session (this browser's) of a preset (default: the server's), optional
    controller and overrides."""
    params = parse_params(req.params, ("body", "params")) if req.params is not None else None
    try:
        session = manager.create(
            req.id,
            req.preset,
            req.controller,
            params,
            start=req.start,
            speed=req.speed,
            reading=req.reading,
            owner=owner,
        )
    except PresetError as exc:
        raise config_error(ConfigError("preset", exc.message)) from None
    except ConfigError as exc:
        raise config_error(exc, ("body", "params")) from None
    access.claim(session.id, owner)
    return session.info()


@router.get("/{session_id}", response_model=SessionInfo, response_model_exclude_unset=True)
def get_session(session: SessionDep) -> dict[str, Any]:
    """One session's SessionInfo."""
    return session.info()


@router.get("/{session_id}/events", response_model=list[Event], response_model_exclude_unset=True)
def past_events(
    session: SessionDep,
    limit: Annotated[int, Query(ge=1, le=MAX_PAST_EVENTS, description="the newest events to give")] = 500,
) -> list[dict[str, Any]]:
    """The run's newest ``limit`` published events (every kind, oldest first): a page that
    joins late marks them on its plots."""
    return session.past_events(limit)


@router.delete("/{session_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_session(session: SessionDep, manager: ManagerDep) -> Response:
    """Delete a session; its stream clients get a ``closed`` message (the ``default`` session stays)."""
    manager.delete(session.id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.patch(
    "/{session_id}/params", openapi_extra=_PARAMS_BODY, response_model=ParamsAnswer, response_model_exclude_unset=True
)
def patch_params(session: SessionDep, manager: ManagerDep, body: Any = Body(...)) -> dict[str, Any]:  # noqa: B008
    """Change configuration keys live (dotted keys, e.g. ``{"controller.astw.mu": 0.01}``).

    Applied from the next control step and recorded as an event; keys that only make sense
    at t = 0 (``sim.dt``, ``init.*``...) come back under ``pending`` and apply at the next
    reset. Any bad key or value: 422 naming it, and nothing changes.
    """
    changes = parse_params(body)
    budget.check_params(manager.settings, manager.sessions(), session, changes)
    try:
        return session.set_params(changes)
    except ConfigError as exc:
        raise config_error(exc) from None


@router.post("/{session_id}/control", response_model=SessionInfo, response_model_exclude_unset=True)
def control(req: ControlRequest, session: SessionDep, manager: ManagerDep) -> dict[str, Any]:
    """Start, pause, reset or single-step (``steps``); set the speed factor (0.1-10); load a
    preset, a reading, a preset's variant or switch controller (all restart the log, clients
    get a ``reset`` message). A switch keeps every other key as it is and loads the new
    controller's gains for the scenario (the preset's, else the schema's defaults:
    ``gains`` in the answer says which)."""
    new_sim: Simulation | None = None
    variant = session.variant
    if req.preset is not None or req.reading is not None or req.variant is not None or req.controller is not None:
        try:
            with session.lock:
                sim = session.sim
                current = str(sim.config["controller.name"])
                cfg = {**sim.config, **sim.pending}
            if req.preset is not None or req.reading is not None or req.variant is not None:
                preset = req.preset or sim.preset or manager.settings.default_preset
                # a variant alone keeps the controller; a new preset or reading brings the preset's own
                same = req.preset is None and req.reading is None
                controller = req.controller or (current if same else None)
                variant = req.variant if req.variant is not None else (session.variant if same else None)
                new_sim = build_simulation(preset, controller, reading=req.reading or sim.reading, variant=variant)
            else:
                assert req.controller is not None
                cfg = switch_controller(cfg, req.controller, sim.preset, sim.reading, session.variant)
                new_sim = Simulation(cfg, preset=sim.preset, reading=sim.reading)
        except PresetError as exc:
            key = exc.key if exc.key in ("variant", "preset") else "preset"
            raise config_error(ConfigError(key, exc.message)) from None
        except ConfigError as exc:
            raise config_error(exc) from None
    if new_sim is not None:
        others = [s for s in manager.sessions() if s is not session]
        budget.check_reservation(manager.settings, others, new_sim.dt, "the new configuration")
    elif req.action == "step":
        budget.check_steps(manager.settings, session, req.steps or 1)
    changes = req.model_dump(exclude_none=True)
    session.control(req.action, speed=req.speed, new_sim=new_sim, steps=req.steps, changes=changes, variant=variant)
    return session.info()


@router.post("/{session_id}/disturbance", response_model=PushAnswer, response_model_exclude_unset=True)
def disturbance(session: SessionDep, req: DisturbanceRequest | None = None) -> dict[str, Any]:
    """Trigger the punctual push now (optional peak ``force`` in N, ``duration`` in s and
    ``height`` above the pivot in m); it shows in the log (``push_force``), the events and the stream."""
    req = req or DisturbanceRequest()
    return session.push(force=req.force, duration=req.duration, height=req.height)
