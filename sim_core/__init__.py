"""IWIP Lab's simulation core: pure numerics, no server, no web.

Importing the package does nothing else: the names below are loaded on first use (PEP 562), so
an entry point can set numba's cache folder first (:mod:`sim_core.engine.numba_cache`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sim_core.config.schema import ConfigError, ParamSpec
    from sim_core.config.values import REGISTRY, pack, resolve, validate
    from sim_core.controllers import CONTROLLER_NAMES, CONTROLLERS
    from sim_core.engine.layout import COLUMNS
    from sim_core.engine.simulation import Event, Simulation, replay

_WHERE = {
    "COLUMNS": "sim_core.engine.layout",
    "CONTROLLERS": "sim_core.controllers",
    "CONTROLLER_NAMES": "sim_core.controllers",
    "REGISTRY": "sim_core.config.values",
    "ConfigError": "sim_core.config.schema",
    "Event": "sim_core.engine.simulation",
    "ParamSpec": "sim_core.config.schema",
    "Simulation": "sim_core.engine.simulation",
    "pack": "sim_core.config.values",
    "replay": "sim_core.engine.simulation",
    "resolve": "sim_core.config.values",
    "validate": "sim_core.config.values",
}
__all__ = [
    "COLUMNS",
    "CONTROLLERS",
    "CONTROLLER_NAMES",
    "REGISTRY",
    "ConfigError",
    "Event",
    "ParamSpec",
    "Simulation",
    "pack",
    "replay",
    "resolve",
    "validate",
]


def __getattr__(name: str) -> Any:
    """The public name ``name``, imported from its module on first use."""
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'sim_core' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
