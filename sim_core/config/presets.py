"""Presets: data files in ``presets/`` holding the paper's scenarios and gain sets.

A preset is a TOML file::

    title = "..."
    description = "..."
    extends = "_sim-plant"          # optional: a base file whose values come first
    [set]                           # configuration keys and values
    "controller.astw.omega1" = 105.0
    [source]                        # where each number comes from, one entry per key
    "controller.astw.omega1" = "paper, Scenario 1 case 1: best (omega1, gamma1) = (105, 57)"
    [[variants]]                    # optional: the paper's sweeps over this scenario
    label = "..."
    set = { ... }
    source = "..."
    [gains.stw]                     # optional: another controller's gains for this scenario
    set = { "controller.stw.k1" = 195.0 }
    source = { "controller.stw.k1" = "paper, Scenario 3: k1 = 195" }

A ``[gains.<controller>]`` table does not change the preset's own run: it is what the lab
loads when the user switches to that controller on this scenario (``Preset.controller_gains``),
inherited through ``extends`` like ``set``. The order of the layers (preset, gains, reading,
variant, overrides) is :mod:`sim_core.config.scenario`'s.

Every key under ``set`` must have a ``source`` entry (the paper's equation or section, or
"assumption: ..."); the loader refuses a preset that lacks one, naming the key. Files whose
name starts with ``_`` are bases, not listed.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim_core.config.schema import ConfigError
from sim_core.config.values import resolve, validate
from sim_core.io.package_data import package_folder
from sim_core.io.userdata import data_dir

PRESET_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,79}")
"""A preset's name: a file stem in the presets folder (no path separator, not starting with a dot)."""
ALLOWED_TOP = {"title", "description", "extends", "set", "source", "variants", "gains"}


def presets_dir() -> Path:
    """The folder of preset files (``IWIP_PRESETS_DIR`` or the repository's ``presets/``)."""
    env = os.environ.get("IWIP_PRESETS_DIR")
    if env:
        return Path(env)
    return package_folder("sim_core.config.preset_files", "presets")


def user_presets_dir() -> Path:
    """The folder of the user's own presets (the wizard's saves): ``<data dir>/presets``."""
    return data_dir() / "presets"


def _search_path(directory: Path | None) -> tuple[Path, ...]:
    """Folders searched for a preset: ``directory`` alone, else the paper's then the user's."""
    return (directory,) if directory is not None else (presets_dir(), user_presets_dir())


@dataclass(frozen=True)
class Variant:
    """One point of a preset's sweep: extra overrides with their source."""

    label: str
    overrides: dict[str, Any]
    source: str


@dataclass(frozen=True)
class Preset:
    """A scenario: its overrides (bases applied first), their sources and its variants."""

    name: str
    title: str
    description: str
    overrides: dict[str, Any]
    sources: dict[str, str]
    variants: tuple[Variant, ...] = field(default_factory=tuple)
    gains: dict[str, dict[str, Any]] = field(default_factory=dict)  # controller -> its [gains.*] table
    gain_sources: dict[str, dict[str, str]] = field(default_factory=dict)

    def controller_gains(self, controller: str) -> tuple[dict[str, Any], dict[str, str]]:
        """(values, sources) this scenario gives controller ``controller``'s keys
        (``controller.<name>.*``): the preset's ``set`` entries for them, then its
        ``[gains.<name>]`` table; empty when the preset carries none (untuned defaults)."""
        prefix = f"controller.{controller}."
        values = {k: v for k, v in self.overrides.items() if k.startswith(prefix)}
        sources = {k: self.sources[k] for k in values if k in self.sources}
        values.update(self.gains.get(controller, {}))
        sources.update(self.gain_sources.get(controller, {}))
        return values, sources

    def config(self, *extra: dict[str, Any]) -> dict[str, Any]:
        """The resolved configuration of this preset with ``extra`` overrides on top."""
        return resolve(self.overrides, *extra)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary for listings."""
        return {
            "name": self.name,
            "title": self.title,
            "description": self.description,
            "controller": self.overrides.get("controller.name", "astw"),
            "variants": [v.label for v in self.variants],
        }


class PresetError(ConfigError):
    """A preset file is missing or malformed; ``key`` names the preset and field."""


Gains = dict[str, dict[str, Any]]


def _read(
    name: str, folders: tuple[Path, ...], seen: tuple[str, ...] = ()
) -> tuple[dict[str, Any], dict[str, str], dict[str, Any], Gains, dict[str, dict[str, str]]]:
    if name in seen:
        raise PresetError(f"preset {name}", f"circular extends: {' -> '.join((*seen, name))}")
    if not isinstance(name, str) or not PRESET_NAME.fullmatch(name):
        raise PresetError("preset", f"invalid preset name {name!r}: a file name in the presets folder, without a path")
    path = next((f / f"{name}.toml" for f in folders if (f / f"{name}.toml").is_file()), None)
    if path is None:
        raise PresetError("preset", f"unknown preset {name!r} (see `iwip-lab presets`)")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"preset {name}", f"invalid TOML: {exc}") from None
    return _read_data(name, data, folders, seen)


def _read_data(
    name: str, data: dict[str, Any], folders: tuple[Path, ...], seen: tuple[str, ...] = ()
) -> tuple[dict[str, Any], dict[str, str], dict[str, Any], Gains, dict[str, dict[str, str]]]:
    unknown = set(data) - ALLOWED_TOP
    if unknown:
        raise PresetError(f"preset {name}.{sorted(unknown)[0]}", "unknown top-level field")
    overrides: dict[str, Any] = {}
    sources: dict[str, str] = {}
    gains: Gains = {}
    gain_sources: dict[str, dict[str, str]] = {}
    if "extends" in data:
        overrides, sources, _, gains, gain_sources = _read(str(data["extends"]), folders, (*seen, name))
    own = data.get("set", {})
    own_sources = data.get("source", {})
    for key, value in own.items():
        try:
            overrides[key] = validate(key, value)
        except ConfigError as exc:
            raise PresetError(f"preset {name}: {exc.key}", exc.message) from None
        if not isinstance(own_sources.get(key), str) or not own_sources[key].strip():
            raise PresetError(f"preset {name}: {key}", "has no source (cite the paper or say 'assumption: ...')")
        sources[key] = own_sources[key]
    for key in own_sources:
        if key not in own:
            raise PresetError(f"preset {name}: source.{key}", "cites a key that the preset does not set")
    _read_gains(name, data.get("gains", {}), gains, gain_sources)
    return overrides, sources, data, gains, gain_sources


def _read_gains(name: str, table: Any, gains: Gains, gain_sources: dict[str, dict[str, str]]) -> None:
    """Validate the ``[gains.<controller>]`` tables into ``gains``/``gain_sources`` (on top of a base's)."""
    from sim_core.controllers import CONTROLLERS

    if not isinstance(table, dict):
        raise PresetError(f"preset {name}: gains", "expected tables [gains.<controller>]")
    for ctrl, entry in table.items():
        where = f"preset {name}: gains.{ctrl}"
        if ctrl not in CONTROLLERS:
            raise PresetError(where, f"unknown controller; expected one of {sorted(CONTROLLERS)}")
        if not isinstance(entry, dict) or set(entry) - {"set", "source"}:
            raise PresetError(where, "expected a table with `set` and `source`")
        values, cites = entry.get("set", {}), entry.get("source", {})
        if not isinstance(values, dict) or not isinstance(cites, dict):
            raise PresetError(where, "`set` and `source` must be tables")
        for key, value in values.items():
            if not key.startswith(f"controller.{ctrl}."):
                raise PresetError(f"{where}.set.{key}", f"not a key of controller {ctrl}")
            try:
                gains.setdefault(ctrl, {})[key] = validate(key, value)
            except ConfigError as exc:
                raise PresetError(f"{where}.set.{exc.key}", exc.message) from None
            if not isinstance(cites.get(key), str) or not cites[key].strip():
                raise PresetError(f"{where}.source.{key}", "has no source (cite the paper or say 'assumption: ...')")
            gain_sources.setdefault(ctrl, {})[key] = cites[key]
        for key in cites:
            if key not in values:
                raise PresetError(f"{where}.source.{key}", "cites a key that the table does not set")


def load_preset(name: str, directory: Path | None = None) -> Preset:
    """Load and validate the preset ``name`` (from ``directory``, else the paper's presets and
    then the user's); raises :class:`PresetError` naming the field."""
    return _build(name, *_read(name, _search_path(directory)))


def parse_preset(name: str, text: str) -> Preset:
    """Validate a preset file's ``text`` as preset ``name`` (an upload: its ``extends`` may
    name the paper's and the user's presets); raises :class:`PresetError` naming the field."""
    if not PRESET_NAME.fullmatch(name):
        raise PresetError("name", f"invalid preset name {name!r}: letters, digits, '.', '-', '_' (at most 80)")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PresetError("toml", f"invalid TOML: {exc}") from None
    return _build(name, *_read_data(name, data, _search_path(None), (name,)))


def _build(
    name: str,
    overrides: dict[str, Any],
    sources: dict[str, str],
    data: dict[str, Any],
    gains: Gains,
    gain_sources: dict[str, dict[str, str]],
) -> Preset:
    variants = []
    for i, v in enumerate(data.get("variants", [])):
        where = f"preset {name}: variants[{i}]"
        if not isinstance(v, dict) or not isinstance(v.get("label"), str) or not isinstance(v.get("source"), str):
            raise PresetError(where, "needs a label, a set table and a source")
        clean = {}
        for key, value in dict(v.get("set", {})).items():
            try:
                clean[key] = validate(key, value)
            except ConfigError as exc:
                raise PresetError(f"{where}.{exc.key}", exc.message) from None
        variants.append(Variant(v["label"], clean, v["source"]))
    try:
        resolve(overrides)
    except ConfigError as exc:
        raise PresetError(f"preset {name}: {exc.key}", exc.message) from None
    return Preset(
        name=name,
        title=str(data.get("title", name)),
        description=str(data.get("description", "")),
        overrides=overrides,
        sources=sources,
        variants=tuple(variants),
        gains=gains,
        gain_sources=gain_sources,
    )


def list_presets(directory: Path | None = None) -> list[str]:
    """Names of the listed presets (not the ``_`` bases), sorted: ``directory``'s, else the
    paper's and the user's (a user's preset never shadows a paper's)."""
    names = {p.stem for f in _search_path(directory) for p in f.glob("*.toml") if not p.stem.startswith("_")}
    return sorted(names)


def is_builtin_preset(name: str) -> bool:
    """Whether ``name`` is one of the presets shipped with the lab (or one of their bases)."""
    return (presets_dir() / f"{name}.toml").is_file()


DEFAULT_PRESET = "sim-s1-case1"
