"""Can this configuration be simulated? The one check of zero inertias and singular controller designs.

``config.pack`` calls :func:`plants` and :func:`controller_gains`, so every run (CLI, sweeps,
the server's sessions, compare) refuses an unsimulatable configuration with a
:class:`~sim_core.config.schema.ConfigError` naming the key and the reason, before any state changes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from sim_core.config.schema import ConfigError
from sim_core.controllers.base import ControllerInfo
from sim_core.model.plant import PlantParams, derive_plant, true_plant

_DESIGN_ERRORS = (np.linalg.LinAlgError, ValueError, ZeroDivisionError, FloatingPointError, OverflowError)


def _inertia_key(cfg: Mapping[str, Any]) -> str:
    return "plant.I" if cfg["plant.I"] is not None else "plant.i1"


def _check_plant(pp: PlantParams, cfg: Mapping[str, Any], which: str) -> None:
    """``pp`` has a positive, finite I and i2 (kg m^2) and a finite m0 (kg m)."""
    if not (math.isfinite(pp.I) and pp.I > 0.0):
        raise ConfigError(
            _inertia_key(cfg),
            f"the {which} pendulum inertia I = m l^2 + M L1^2 + i1 is {pp.I:g} kg m^2: "
            "a pendulum without inertia cannot be simulated (make plant.i1, plant.l or plant.L1 non-zero)",
        )
    if not (math.isfinite(pp.i2) and pp.i2 > 0.0):
        key = "plant.i2" if cfg["plant.i2"] is not None else "plant.wheel_r_outer"
        raise ConfigError(key, f"the {which} wheel inertia i2 is {pp.i2:g} kg m^2: it must be positive")
    if not math.isfinite(pp.m0):
        raise ConfigError("plant.m0", f"the {which} m0 = m l + M L1 is not finite")


def plants(cfg: Mapping[str, Any]) -> tuple[PlantParams, PlantParams]:
    """(simulated plant, controller's model) of a resolved configuration; raises ConfigError
    if either has a zero or non-finite inertia."""
    c = dict(cfg)
    model = derive_plant(c)
    _check_plant(model, cfg, "model's")
    plant = true_plant(c)
    _check_plant(plant, cfg, "simulated")
    return plant, model


def controller_gains(
    info: ControllerInfo, cfg: Mapping[str, Any], model: PlantParams
) -> tuple[list[float], float, float]:
    """The controller's packed gains, Theta (kg m^2) and Upsilon gain (N m); raises
    ConfigError when the design fails (e.g. singular LQR weights) or gives non-finite numbers."""
    key = f"controller.{info.name}"
    try:
        gains, theta, ups = info.pack(dict(cfg), model, cfg["sim.dt"])
    except ConfigError:
        raise
    except _DESIGN_ERRORS as exc:
        raise ConfigError(key, f"the {info.title} design fails for these values: {exc}") from None
    values = [*gains, theta, ups]
    if not all(math.isfinite(float(v)) for v in values):
        raise ConfigError(key, f"the {info.title} design gives non-finite gains for these values")
    return gains, theta, ups
