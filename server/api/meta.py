"""Read-only facts: health, presets, readings, controllers and every configuration key."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException

from server import __version__
from server.api.deps import ManagerDep, OwnerDep
from server.api.models import ControllerSchema, Health, ParamSpec, PresetSummary, ReadingSummary
from server.auth import owned_presets
from sim_core import CONTROLLERS, REGISTRY, ConfigError
from sim_core.config.presets import PresetError, list_presets, load_preset
from sim_core.config.readings import load_reading, reading_names

router = APIRouter(prefix="/api", tags=["meta"])


@router.get("/health", response_model=Health, response_model_exclude_unset=True)
def health(manager: ManagerDep) -> dict[str, Any]:
    """Liveness: ``{"status": "ok", "sessions": n, "version": ..., "runlib": "ok"}``; ``runlib``
    is ``degraded`` (with the error) while the run library's writes fail, ``off`` without one."""
    runlib = manager.runs.health() if manager.runs is not None else {"runlib": "off"}
    return {"status": "ok", "sessions": len(manager.ids()), "version": __version__, **runlib}


@router.get("/presets", response_model=list[PresetSummary], response_model_exclude_unset=True)
def presets(owner: OwnerDep) -> list[dict[str, Any]]:
    """Every preset this browser may list (the shipped ones, the wizard's saves and its own
    imports, not another browser's: ``server/auth/owned_presets.py``): name, title,
    description, controller and its variants' labels."""
    out = []
    hidden = owned_presets.hidden_from(owner)
    for name in (n for n in list_presets() if n not in hidden):
        try:
            out.append(load_preset(name).summary())
        except PresetError as exc:
            raise HTTPException(500, f"preset {name}: {exc}") from None
    return out


@router.get("/readings", response_model=list[ReadingSummary], response_model_exclude_unset=True)
def readings() -> list[dict[str, Any]]:
    """Every reading of the paper: name, title, rationale, whether it is the default, and its
    rules (preset patterns, overrides with their sources)."""
    out = []
    for name in reading_names():
        try:
            out.append(load_reading(name).summary())
        except ConfigError as exc:
            raise HTTPException(500, f"reading {name}: {exc}") from None
    return out


@router.get("/controllers", response_model=list[ControllerSchema], response_model_exclude_unset=True)
def controllers() -> list[dict[str, Any]]:
    """Every controller with its parameter schema (ParamSpec of each gain)."""
    return [c.schema_json() for c in CONTROLLERS.values()]


@router.get("/params", response_model=list[ParamSpec], response_model_exclude_unset=True)
def params() -> list[dict[str, Any]]:
    """The ParamSpec of every configuration key (type, default, bounds, unit, live or not)."""
    return [s.to_json() for s in REGISTRY.specs.values()]
