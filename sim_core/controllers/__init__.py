"""The controllers, one module each; this registry maps names to their descriptors."""

from __future__ import annotations

from sim_core.controllers import astw, lqr, none, rise, smc, stw
from sim_core.controllers.base import ControllerInfo

CONTROLLERS: dict[str, ControllerInfo] = {
    c.name: c for c in (none.INFO, stw.INFO, astw.INFO, smc.INFO, rise.INFO, lqr.INFO)
}
CONTROLLER_NAMES: tuple[str, ...] = tuple(CONTROLLERS)

__all__ = ["CONTROLLERS", "CONTROLLER_NAMES", "ControllerInfo"]
