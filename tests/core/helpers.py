"""Shared helpers for the core tests."""

from __future__ import annotations

from typing import Any

import numpy as np

from sim_core import Simulation
from sim_core.engine.layout import L


def run(overrides: dict[str, Any], duration: float | None = None) -> Simulation:
    """A finished headless run of ``overrides`` on the defaults."""
    sim = Simulation(overrides)
    sim.run(duration)
    return sim


def col(sim: Simulation, name: str) -> np.ndarray:
    """One column of the run's log."""
    return sim.log[:, L[name]]
