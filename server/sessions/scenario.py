"""A session's scenario: its preset, reading and variant, and what "the preset's value" means.

One place answers the page's questions about the scenario a session runs:

- :func:`build_simulation`: the run of a preset under a reading, with an optional variant
  (the paper's sweep point, 0-based), controller and overrides. Layers, in order: the
  preset's ``set``, the chosen controller's ``[gains.<name>]`` table of the preset (when
  the controller is not the preset's own), the reading's overrides, the variant's, the
  caller's. So switching to the STW on a simulation preset loads the paper's Scenario 3
  STW gains, and a reading's number always wins over a preset's.
- :func:`scenario_config`: that resolved configuration (what *reset to the preset* and the
  sliders' ↺ go back to);
- :func:`gains_origin`: whether the scenario carries gains for a controller, and whose
  (``paper``: every key the scenario sets cites the paper; ``lab``: some are this lab's
  assumptions; ``untuned``: none, the controller runs on the schema's defaults).
"""

from __future__ import annotations

import functools
from typing import Any

from sim_core import REGISTRY, Simulation
from sim_core.config.presets import PresetError, load_preset
from sim_core.config.readings import resolve_reading
from sim_core.config.schema import ConfigError
from sim_core.config.values import resolve, to_json


def _controller_keys(controller: str) -> list[str]:
    prefix = f"controller.{controller}."
    return [k for k in REGISTRY.specs if k.startswith(prefix)]


def _layers(
    preset: str, controller: str | None, reading: str | None, variant: int | None
) -> tuple[list[dict[str, Any]], str]:
    """The override layers of a scenario (see the module docstring) and the reading's name."""
    p = load_preset(preset)
    r = resolve_reading(reading)
    own = p.overrides.get("controller.name", "astw")
    layers: list[dict[str, Any]] = [dict(p.overrides)]
    if controller is not None:
        if controller != own:
            layers.append(p.controller_gains(controller)[0])
        layers.append({"controller.name": controller})
    layers.append(r.overrides_for(preset))
    if variant is not None:
        if not 0 <= variant < len(p.variants):
            raise PresetError("variant", f"preset {preset} has {len(p.variants)} variants (0-based); got {variant}")
        layers.append(p.variants[variant].overrides)
    return layers, r.name


def build_simulation(
    preset: str,
    controller: str | None = None,
    params: dict[str, Any] | None = None,
    reading: str | None = None,
    variant: int | None = None,
) -> Simulation:
    """A simulation of ``preset`` under ``reading`` (None: the default reading), optional
    ``variant``, controller and overrides (raises ConfigError/PresetError/ReadingError)."""
    layers, name = _layers(preset, controller, reading, variant)
    overrides: dict[str, Any] = {}
    for layer in layers:
        overrides.update(layer)
    overrides.update(params or {})
    return Simulation(overrides, preset=preset, reading=name)


@functools.lru_cache(maxsize=256)
def _scenario_json(preset: str, controller: str | None, reading: str | None, variant: int | None) -> dict[str, Any]:
    layers, _ = _layers(preset, controller, reading, variant)
    return to_json(resolve(*layers))


def scenario_config(
    preset: str, controller: str | None = None, reading: str | None = None, variant: int | None = None
) -> dict[str, Any]:
    """The resolved configuration (JSON-safe) of a scenario with ``controller``: what a
    reset to the preset runs. Cached: presets are read from disk once per scenario."""
    return dict(_scenario_json(preset, controller, reading, variant))


def switch_controller(
    config: dict[str, Any], controller: str, preset: str | None, reading: str | None, variant: int | None
) -> dict[str, Any]:
    """``config`` with ``controller`` in force and that controller's keys at the scenario's
    values (its gains where the preset carries them, else the schema's defaults); every
    other key (plant uncertainty, the push, the speed...) stays as the user has it."""
    out = {**config, "controller.name": controller}
    if preset is None:
        return out
    scen = resolve(*_layers(preset, controller, reading, variant)[0])
    for key in _controller_keys(controller):
        out[key] = scen[key]
    return out


@functools.lru_cache(maxsize=256)
def gains_origin(preset: str | None, controller: str, reading: str | None = None) -> dict[str, Any]:
    """Where the scenario's gains for ``controller`` come from: ``{"controller", "origin":
    "paper" | "lab" | "untuned" | "none", "sources": {key: source}, "text"}`` (the page's note;
    ``none``: a controller without gains, such as ``none``)."""
    if not _controller_keys(controller):
        return {"controller": controller, "origin": "none", "sources": {}, "text": f"{controller} has no gains"}
    if preset is None:
        return {"controller": controller, "origin": "untuned", "sources": {}, "text": "no preset: untuned defaults"}
    try:
        _, sources = load_preset(preset).controller_gains(controller)
        prefix = f"controller.{controller}."
        by_reading = resolve_reading(reading).sources_for(preset)
        sources.update({k: v for k, v in by_reading.items() if k.startswith(prefix)})
    except ConfigError:  # a user's preset that was removed meanwhile: nothing to load
        sources = {}
    if not sources:
        origin = "untuned"
        text = f"untuned defaults: preset {preset} carries no {controller} gains (the paper gives none for it)"
    elif all(s.lower().startswith("paper") for s in sources.values()):
        origin = "paper"
        text = f"the paper's {controller} gains for this scenario"
    else:
        origin = "lab"
        lab_keys = [k.rsplit(".", 1)[-1] for k, s in sources.items() if not s.lower().startswith("paper")]
        text = f"{controller} gains of this scenario; this lab's choice (not the paper's) for: {', '.join(lab_keys)}"
    return {"controller": controller, "origin": origin, "sources": sources, "text": text}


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
