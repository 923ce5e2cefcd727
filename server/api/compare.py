"""Compare controllers: run several controllers headless on the same scenario and push.

``POST /api/compare`` runs each controller on one preset (or a live session's current
configuration), for ``duration`` s of simulated time, with the same optional push, and
answers each one's metrics (``sim_core.metrics.compute`` over the whole run) and a trace
decimated for the response only (min/max preserving, at most ``MAX_POINTS`` points per
series; the metrics are computed from the full-rate log). The runs are headless (about
10^4 x real time) and happen in the server's bounded process pool (``server/jobs/pool.py``:
429 with ``Retry-After`` beyond its cap, 409 for a second compare of the same session), so
the event loop and the live sessions never stall. Results are kept in memory (the newest
``KEEP`` of them) under a random 128-bit id, so a session's 3D view can show them as ghost
pendulums (``server/view3d/ghosts.py``); a result is reachable only through its own session (or,
without one, the browser that asked for it), see ``server/auth/privacy.py``.

Times in s, q1 and q2 and the metrics in the system's units (the answer's ``system``: its
coordinates and metric units, as ``GET /api/systems``), torques in N m, forces in N.
"""

from __future__ import annotations

import asyncio
import threading
from collections import OrderedDict
from typing import Annotated, Any

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field, field_validator

from server.api.deps import AccessDep, JobsDep, OwnerDep, SettingsDep
from server.api.systems import system_frame
from server.api.tool_models import CompareResult
from server.api.validation import (
    SESSION_ID_SCHEMA,
    ReadingName,
    _preset_name,
    config_error,
    names_schema,
    params_schema,
    parse_params,
    validation_error,
)
from server.auth.privacy import new_secret
from server.jobs.compare import MAX_POINTS, TRACE, decimate, run_all, run_one
from server.sessions import budget
from server.sessions.errors import SessionError
from sim_core import CONTROLLERS, ConfigError, Simulation
from sim_core.config.presets import PresetError, list_presets
from sim_core.config.scenario import scenario_overrides
from sim_core.config.values import resolve
from sim_core.model.actuator import command_unit

router = APIRouter(prefix="/api", tags=["compare"])

MAX_CONTROLLERS = 6
MAX_DURATION = 120.0  # s of simulated time per controller
KEEP = 32  # results kept for the ghosts
__all__ = ["MAX_POINTS", "TRACE", "decimate", "router", "run_one"]

_lock = threading.Lock()
_results: OrderedDict[str, dict[str, Any]] = OrderedDict()
_scopes: dict[str, str] = {}  # result id -> "session:<id>" or "browser:<owner>"


class PushSpec(BaseModel):
    """The punctual push of every run: at ``t`` s, peak ``force`` N, for ``duration`` s."""

    model_config = ConfigDict(extra="forbid")
    t: float = Field(..., ge=0.0, allow_inf_nan=False, description="time of the push, s")
    force: float | None = Field(default=None, ge=-1e4, le=1e4, allow_inf_nan=False, description="peak force, N")
    duration: float | None = Field(default=None, ge=1e-4, le=5.0, allow_inf_nan=False, description="contact, s")


def _scenario_schema(schema: dict[str, Any]) -> None:
    """The document's form of the rules of :func:`_base_configs`: a preset or a session, and a
    reading only with a preset."""
    given = [{"required": [f], "properties": {f: {"not": {"type": "null"}}}} for f in ("preset", "session")]
    schema["anyOf"] = given
    schema["not"] = {
        "required": ["session", "reading"],
        "properties": {"session": {"not": {"type": "null"}}, "reading": {"not": {"type": "null"}}},
    }


def _controllers_schema(schema: dict[str, Any]) -> None:
    names_schema(lambda: list(CONTROLLERS))(schema)
    schema["uniqueItems"] = True


class CompareRequest(BaseModel):
    """``POST /api/compare``: the scenario and the controllers to run on it."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_scenario_schema)
    preset: str | None = Field(
        default=None,
        description="preset (GET /api/presets); default: the session's",
        json_schema_extra=names_schema(list_presets),
    )
    session: str | None = Field(
        default=None,
        description="start from this live session's current configuration",
        json_schema_extra=SESSION_ID_SCHEMA,
    )
    reading: ReadingName = Field(
        default=None,
        description="with preset: the reading of the paper (GET /api/readings); default: the lab's default",
    )
    controllers: Annotated[
        list[str],
        Field(
            min_length=1,
            max_length=MAX_CONTROLLERS,
            description="controllers to run, each at most once",
            json_schema_extra=_controllers_schema,
        ),
    ]
    duration: float = Field(default=30.0, gt=0.0, le=MAX_DURATION, allow_inf_nan=False, description="s per run")
    push: PushSpec | None = None
    params: dict[str, Any] | None = Field(
        default=None, description="configuration overrides, dotted keys", json_schema_extra=params_schema
    )

    @field_validator("preset")
    @classmethod
    def _preset(cls, v: str | None) -> str | None:
        return _preset_name(v)

    @field_validator("controllers")
    @classmethod
    def _controllers(cls, v: list[str]) -> list[str]:
        for name in v:
            if name not in CONTROLLERS:
                raise ValueError(f"unknown controller {name!r}; expected some of {list(CONTROLLERS)}")
        if len(set(v)) != len(v):
            raise ValueError("each controller at most once")
        return v


def _base_configs(req: CompareRequest, manager: Any) -> tuple[str, dict[str, dict[str, Any]]]:
    """(preset, each controller's overrides): the session's configuration (its reading and the
    user's values included) with the controller switched, or the preset's scenario for each
    controller under ``req.reading`` (default: the lab's default reading), the controller's
    gains of the preset loaded as a switch on the page loads them (sim_core.config.scenario)."""
    if req.session is not None and req.reading is not None:
        raise validation_error(
            [{"loc": ("reading",), "msg": "a session's scenario carries its own reading", "type": "value_error"}]
        )
    if req.session is not None:
        session = manager.get(req.session)
        if req.preset is not None and req.preset != session.sim.preset:
            raise validation_error(
                [{"loc": ("preset",), "msg": "differs from the session's preset", "type": "value_error"}]
            )
        with session.lock:
            cfg = {**session.sim.config, **session.sim.pending}
            preset = session.sim.preset
        return str(preset), {name: {**cfg, "controller.name": name} for name in req.controllers}
    if req.preset is None:
        raise validation_error([{"loc": ("preset",), "msg": "give a preset or a session", "type": "missing"}])
    try:
        return req.preset, {
            name: scenario_overrides(req.preset, controller=name, reading=req.reading) for name in req.controllers
        }
    except PresetError as exc:
        raise config_error(ConfigError("preset", exc.message)) from None


def _scenario(
    req: CompareRequest, manager: Any, settings: Any
) -> tuple[str, dict[str, dict[str, Any]], dict[str, Any]]:
    """(preset, each controller's configuration, the system's names and units:
    :func:`server.api.systems.system_frame`) of the runs, each checked (422), and the runs'
    budget (409 with the estimate)."""
    preset, configs = _base_configs(req, manager)
    extra: dict[str, Any] = parse_params(req.params, ("body", "params")) if req.params else {}
    if req.push is not None:
        extra["push.t"] = req.push.t
        if req.push.force is not None:
            extra["push.force"] = req.push.force
        if req.push.duration is not None:
            extra["push.duration"] = req.push.duration
    configs = {name: {**cfg, **extra} for name, cfg in configs.items()}
    for cfg in configs.values():
        try:
            resolved = resolve(cfg)
            Simulation(cfg, preset=preset)
        except ConfigError as exc:
            raise config_error(exc, ("body", "params")) from None
        budget.check_run(settings, resolved, req.duration, f"each run ({len(req.controllers)} controllers)")
    return preset, configs, system_frame(str(resolved["system.name"]), command_unit(resolved))


@router.post("/compare", response_model=CompareResult, response_model_exclude_unset=True)
async def compare(
    req: CompareRequest, access: AccessDep, owner: OwnerDep, settings: SettingsDep, jobs: JobsDep
) -> dict[str, Any]:
    """Run each controller on the same scenario and push; metrics and decimated traces.

    The checks run in a thread, the runs in the server's process pool (429 with
    ``Retry-After`` when it is full, 409 while this session has a compare running).
    """
    preset, configs, system = await asyncio.to_thread(_scenario, req, access.scoped(owner), settings)
    slot = jobs.acquire("compare", req.session)
    answer = await jobs.run(slot, run_all, preset, configs, req.duration)
    if "error" in answer:
        key, message = answer["error"]
        raise config_error(ConfigError(key, message), ("body", "params"))
    runs = answer["runs"]
    with _lock:
        rid = new_secret()
        _scopes[rid] = f"session:{req.session}" if req.session is not None else f"browser:{owner}"
        result = {
            "id": rid,
            "preset": preset,
            "system": system,
            "duration": req.duration,
            "max_points": MAX_POINTS,
            "push": req.push.model_dump() if req.push else None,
            "runs": runs,
        }
        _results[rid] = result
        while len(_results) > KEEP:
            gone, _ = _results.popitem(last=False)
            _scopes.pop(gone, None)
    return result


def get_result(rid: str, session_id: str, owner: str) -> dict[str, Any]:
    """A kept compare result of session ``session_id`` (or asked for without a session by the
    browser ``owner``); SessionError with 404 if gone or another's (the same answer)."""
    with _lock:
        result = _results.get(rid)
        scope = _scopes.get(rid)
    if result is None or scope not in (f"session:{session_id}", f"browser:{owner}"):
        err = SessionError(f"unknown compare result {rid!r} (only the newest {KEEP} are kept)")
        err.status_code = 404
        raise err
    return result
