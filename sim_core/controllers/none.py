"""``none``: no control, tau = 0 (the open-loop plant)."""

from __future__ import annotations

from typing import Any

import numpy as np

from sim_core.controllers.base import ControllerInfo
from sim_core.engine import layout as Lo
from sim_core.model.plant import PlantParams


def _pack(cfg: dict[str, Any], model: PlantParams, dt: float) -> tuple[list[float], float, float]:
    return [], 0.0, 0.0


INFO = ControllerInfo(
    name="none",
    id=0,
    title="No control",
    description="tau = 0: the pendulum falls, energy and momentum oracles hold.",
    specs=(),
    pack=_pack,
    initial_state=lambda cfg: np.zeros(Lo.N_C),
    uses_pfl=False,
)
