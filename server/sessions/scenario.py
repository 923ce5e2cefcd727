"""The server's side of a session's scenario: its simulation and the page's cached answers.

The layering rule itself is :mod:`sim_core.config.scenario` (one rule for the whole lab);
this module builds a session's :class:`~sim_core.Simulation` from it and caches what the page
asks for on every ``SessionInfo`` (the configuration a reset to the preset runs, and whose
gains the scenario carries), so presets are read from disk once per scenario.
"""

from __future__ import annotations

import functools
from typing import Any

from sim_core import Simulation
from sim_core.config import scenario as core
from sim_core.config.schema import ConfigError
from sim_core.config.values import to_json

switch_controller = core.switch_controller
"""Re-exported for the routers: :func:`sim_core.config.scenario.switch_controller`."""


def build_simulation(
    preset: str,
    controller: str | None = None,
    params: dict[str, Any] | None = None,
    reading: str | None = None,
    variant: int | None = None,
) -> Simulation:
    """A simulation of the scenario (``reading`` None: the default reading) with ``params``
    on top, by :mod:`sim_core.config.scenario`'s rule (raises ConfigError/PresetError/ReadingError)."""
    scenario = core.Scenario(preset, controller, reading, variant)
    return Simulation(scenario.overrides(params), preset=preset, reading=scenario.reading_name)


@functools.lru_cache(maxsize=256)
def _scenario_json(preset: str, controller: str | None, reading: str | None, variant: int | None) -> dict[str, Any]:
    return to_json(core.scenario_config(preset, controller=controller, reading=reading, variant=variant))


def scenario_config(
    preset: str, controller: str | None = None, reading: str | None = None, variant: int | None = None
) -> dict[str, Any]:
    """The resolved configuration (JSON-safe) of a scenario with ``controller``: what a
    reset to the preset runs. Cached: presets are read from disk once per scenario."""
    return dict(_scenario_json(preset, controller, reading, variant))


@functools.lru_cache(maxsize=256)
def gains_origin(preset: str | None, controller: str, reading: str | None = None) -> dict[str, Any]:
    """:func:`sim_core.config.scenario.gains_origin` as JSON (``{"controller", "origin",
    "sources", "text"}``), cached."""
    return core.gains_origin(preset, controller, reading).to_json()


def clear_cache() -> None:
    """Forget cached scenarios (a user preset was saved or replaced)."""
    _scenario_json.cache_clear()
    gains_origin.cache_clear()


def scenario_info(preset: str | None, controller: str, reading: str | None, variant: int | None) -> dict[str, Any]:
    """SessionInfo's scenario fields: ``preset_config`` (the configuration a reset to the
    preset runs, None without a preset) and ``gains`` (:func:`gains_origin`)."""
    config = None
    if preset is not None:
        try:
            config = scenario_config(preset, controller, reading, variant)
        except ConfigError:
            config = None
    return {"variant": variant, "preset_config": config, "gains": dict(gains_origin(preset, controller, reading))}
