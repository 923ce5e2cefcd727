"""The Class-I systems the lab simulates (``system.name``): their coordinates and the preset that starts each."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, Field

from server.api.deps import SettingsDep
from sim_core.systems import SYSTEM_NAMES, get_system
from sim_core.tuning.units import metric_units

router = APIRouter(prefix="/api", tags=["meta"])

# the shipped preset each system starts from (issue 27); the IWIP's: the server's default preset
SYSTEM_PRESETS = {"tora": "tora-rtac", "acrobot": "acrobot-spong"}


class CoordinateInfo(BaseModel):
    """A generalised coordinate of a system: q1 (unactuated) or q2 (actuated)."""

    name: str = Field(description="its name in the system's own terms (theta1, x, q1, ...)")
    unit: str = Field(description="its SI unit (m or rad); its rate's is this unit per s")
    meaning: str


class SystemFrame(BaseModel):
    """A system's names and units: its coordinates and the units of a run's metrics."""

    name: str = Field(description="the value of system.name")
    coordinates: list[CoordinateInfo] = Field(description="q1 then q2 (the log's theta1, theta2 columns hold them)")
    metric_units: dict[str, str] = Field(
        description="the unit of each metric of a run (ise, iae, ...; q1's figures in q1's unit: the TORA's ISE in m^2 s)"
    )


class SystemInfo(SystemFrame):
    """One system of ``system.name``."""

    preset: str = Field(description="the shipped preset that starts it (the IWIP: the server's default preset)")


@router.get("/systems", response_model=list[SystemInfo])
def systems(settings: SettingsDep) -> list[dict[str, Any]]:
    """Every system the lab simulates, in ``iwip-lab systems``' order, with its coordinates and preset."""
    return [
        {**system_frame(name), "preset": SYSTEM_PRESETS.get(name, settings.default_preset)} for name in SYSTEM_NAMES
    ]


def system_frame(name: str, command_unit: str = "N m") -> dict[str, Any]:
    """:class:`SystemFrame` of system ``name``: its module's coordinates and its metrics' units
    (``command_unit``: u_cmd's, "N m" or "V", for chattering_cmd's)."""
    return {
        "name": name,
        "coordinates": [{"name": c.name, "unit": c.unit, "meaning": c.meaning} for c in get_system(name).coordinates],
        "metric_units": metric_units(name, command_unit),
    }
