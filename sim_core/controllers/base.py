"""The descriptor every controller module exports, and the kernel's law for an id it does not know."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from sim_core.config.schema import ParamSpec
from sim_core.engine import layout as Lo
from sim_core.model.plant import PlantParams


@dataclass(frozen=True)
class ControllerInfo:
    """A controller: its id in the kernel, its parameter schema and how to pack it.

    ``pack(cfg, model, dt)`` returns the gains for slots ``P_C0...`` plus (Theta,
    Upsilon amplitude) of the change of control; ``initial_state(cfg)`` returns the
    controller's internal state at t = 0 (length ``layout.N_C``).
    """

    name: str
    id: int
    title: str
    description: str
    specs: tuple[ParamSpec, ...]
    pack: Callable[[dict[str, Any], PlantParams, float], tuple[list[float], float, float]]
    initial_state: Callable[[dict[str, Any]], np.ndarray]
    uses_pfl: bool = True

    def schema_json(self) -> dict[str, Any]:
        """JSON-ready description with every parameter's spec."""
        return {
            "name": self.name,
            "title": self.title,
            "description": self.description,
            "params": [s.to_json() for s in self.specs],
        }


@njit(cache=True, nogil=True, error_model="numpy")
def no_law_output(p: Any, c: Any, m: Any, d: Any) -> float:
    """The kernel's output for a law id it does not know (0: none): no torque, NaN diagnostics."""
    for i in range(Lo.N_D):
        d[i] = math.nan
    return 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def no_law_update(p: Any, c: Any, d: Any, sat: float, dt: float) -> None:
    """... and its update: nothing."""
