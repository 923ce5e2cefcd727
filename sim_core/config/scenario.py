"""THE layering rule: the configuration a scenario runs, for every entry point of the lab.

A *scenario* is a preset under a reading of the paper, optionally with another controller
than the preset's own and one of the preset's variants. Its configuration is layered, each
layer overriding the ones before it:

1. the preset's ``set`` (its ``extends`` bases first);
2. when ``controller`` is given and is not the preset's own: the preset's values for that
   controller's keys (``Preset.controller_gains``: its ``set`` entries, then its
   ``[gains.<controller>]`` table), then ``controller.name = controller``;
3. the reading's overrides for this preset (None: the default reading), so a reading's
   number always wins over a preset's;
4. the variant's overrides (the paper's sweep point, 0-based);
5. the caller's ``overrides`` (the CLI's ``--set``, a sweep's grid point, the page's params).

The server's sessions, ``iwip-lab simulate``, ``sweep``, ``reproduce``, ``analyze``,
``export-c``, the comparison and the 8-step tuner all build their configuration here.
:func:`gains_origin` says what the scenario's values of a controller's keys are (the paper's,
this lab's assumptions, or the schema's untuned defaults).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sim_core.config.presets import Preset, PresetError, load_preset
from sim_core.config.readings import Reading, resolve_reading
from sim_core.config.schema import ConfigError
from sim_core.config.values import REGISTRY, resolve


@dataclass(frozen=True)
class Scenario:
    """A preset under a reading (None: the default reading), with an optional controller
    (None: the preset's own) and variant (0-based index into the preset's variants)."""

    preset: str
    controller: str | None = None
    reading: str | None = None
    variant: int | None = None

    def layers(self) -> list[dict[str, Any]]:
        """The override layers 1-4 of the module docstring, in order (raises PresetError,
        ReadingError for an unknown preset, reading or variant)."""
        return _layers(load_preset(self.preset), self.controller, resolve_reading(self.reading), self.variant)

    def overrides(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """The layers merged into one dict of overrides on the schema defaults, ``extra`` last."""
        merged: dict[str, Any] = {}
        for layer in (*self.layers(), extra or {}):
            merged.update(layer)
        return merged

    def config(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """The resolved flat configuration (every key, validated) with ``extra`` last."""
        return resolve(*self.layers(), extra or {})

    @property
    def reading_name(self) -> str:
        """The name of the reading in force (the default reading's when ``reading`` is None)."""
        return resolve_reading(self.reading).name


def _layers(preset: Preset, controller: str | None, reading: Reading, variant: int | None) -> list[dict[str, Any]]:
    own = preset.overrides.get("controller.name", "astw")
    layers: list[dict[str, Any]] = [dict(preset.overrides)]
    if controller is not None:
        if controller != own:
            layers.append(preset.controller_gains(controller)[0])
        layers.append({"controller.name": controller})
    layers.append(reading.overrides_for(preset.name))
    if variant is not None:
        if not 0 <= variant < len(preset.variants):
            raise PresetError(
                "variant", f"preset {preset.name} has {len(preset.variants)} variants (0-based); got {variant}"
            )
        layers.append(dict(preset.variants[variant].overrides))
    return layers


def scenario_overrides(
    preset: str,
    *,
    controller: str | None = None,
    reading: str | None = None,
    variant: int | None = None,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The scenario's layers merged (see the module docstring), not yet resolved: what a
    ``Simulation`` or a batch run takes."""
    return Scenario(preset, controller, reading, variant).overrides(overrides)


def scenario_config(
    preset: str,
    *,
    controller: str | None = None,
    reading: str | None = None,
    variant: int | None = None,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The resolved flat configuration of a scenario: preset, then the controller's gains of
    the preset, then the reading, then the variant, then ``overrides`` (module docstring)."""
    return Scenario(preset, controller, reading, variant).config(overrides)


def controller_keys(controller: str) -> list[str]:
    """The configuration keys of controller ``controller`` (``controller.<name>.*``)."""
    prefix = f"controller.{controller}."
    return [k for k in REGISTRY.specs if k.startswith(prefix)]


def switch_controller(
    config: dict[str, Any], controller: str, preset: str | None, reading: str | None, variant: int | None
) -> dict[str, Any]:
    """``config`` with ``controller`` in force and that controller's keys at the scenario's
    values (its gains where the preset carries them, else the schema's defaults); every
    other key (plant uncertainty, the push, the speed...) stays as ``config`` has it."""
    out = {**config, "controller.name": controller}
    if preset is None:
        return out
    scenario = scenario_config(preset, controller=controller, reading=reading, variant=variant)
    for key in controller_keys(controller):
        out[key] = scenario[key]
    return out


@dataclass(frozen=True)
class GainsOrigin:
    """Whose values a scenario gives a controller's keys: ``origin`` is ``paper`` (every key
    the scenario sets cites the paper), ``lab`` (some are this lab's assumptions), ``untuned``
    (none: the schema's defaults) or ``none`` (a controller without gains); ``sources`` maps
    each key the scenario sets to its source; ``text`` is the page's note."""

    controller: str
    origin: str
    text: str
    sources: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready: ``{"controller", "origin", "sources", "text"}``."""
        return {"controller": self.controller, "origin": self.origin, "sources": dict(self.sources), "text": self.text}


def gains_origin(preset: str | None, controller: str, reading: str | None = None) -> GainsOrigin:
    """Where the scenario's values of ``controller``'s keys come from (see :class:`GainsOrigin`):
    the preset's (``set`` and ``[gains.<controller>]``), then the reading's for this preset."""
    if not controller_keys(controller):
        text = (
            "no controller (the pendulum left to itself): no gains"
            if controller == "none"
            else f"the {controller} controller has no gains"
        )
        return GainsOrigin(controller, "none", text)
    if preset is None:
        return GainsOrigin(controller, "untuned", "no preset: untuned defaults")
    try:
        _, sources = load_preset(preset).controller_gains(controller)
        prefix = f"controller.{controller}."
        by_reading = resolve_reading(reading).sources_for(preset)
        sources.update({k: v for k, v in by_reading.items() if k.startswith(prefix)})
    except ConfigError:  # a user's preset that was removed meanwhile: nothing to load
        sources = {}
    if not sources:
        text = f"untuned defaults: preset {preset} carries no {controller} gains (the paper gives none for it)"
        return GainsOrigin(controller, "untuned", text)
    if all(s.lower().startswith("paper") for s in sources.values()):
        return GainsOrigin(controller, "paper", f"the paper's {controller} gains for this scenario", sources)
    lab_keys = [k.rsplit(".", 1)[-1] for k, s in sources.items() if not s.lower().startswith("paper")]
    text = f"{controller} gains of this scenario; this lab's choice (not the paper's) for: {', '.join(lab_keys)}"
    return GainsOrigin(controller, "lab", text, sources)
