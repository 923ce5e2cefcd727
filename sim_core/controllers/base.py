"""The descriptor every controller module exports."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_core.config.schema import ParamSpec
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
