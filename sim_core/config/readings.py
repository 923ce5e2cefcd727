"""Readings: named sets of configuration overrides for where the paper is silent.

A reading is a TOML file in ``presets/readings/`` (or ``IWIP_READINGS_DIR``)::

    name = "paper-alpha1"            # equals the file's stem
    title = "..."
    rationale = "..."                # why, quoting the paper (section, equation, Remark)
    [[rules]]                        # applied in order to presets whose name matches
    presets = ["sim-*"]              # fnmatch patterns on the preset name
    exclude = ["sim-s1-plain-body"]  # optional
    [rules.set]
    "controller.astw.alpha1" = 0.4
    [rules.source]                   # one entry per key, like a preset's
    "controller.astw.alpha1" = "paper, Experiment 1: ..."

A run's configuration is layered by :mod:`sim_core.config.scenario` (the one rule): the preset
(and its gains for a switched controller), then the reading's overrides for that preset, then
the preset's variant (the paper's sweep values) and the user's own ``--set``. The loader
validates every override and names the reading file and key in its error.
"""

from __future__ import annotations

import fnmatch
import math
import os
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim_core.config.presets import list_presets, load_preset, presets_dir
from sim_core.config.schema import ConfigError
from sim_core.config.values import validate
from sim_core.model.plant import physical_plant

DEFAULT_READING = "remark7-plant"  # the README's rule; tests/core/test_readings.py checks it
BASELINE_READING = "lab-choices"  # no overrides: the presets exactly as they are
REMARK7_THETA = 0.0092  # kg m^2, paper, Remark 7

ALLOWED_TOP = {"name", "title", "rationale", "rules"}
ALLOWED_RULE = {"presets", "exclude", "set", "source"}


class ReadingError(ConfigError):
    """A reading is unknown or its file is malformed; ``key`` names the file and field."""


def readings_dir() -> Path:
    """The folder of reading files (``IWIP_READINGS_DIR`` or ``<presets>/readings``)."""
    env = os.environ.get("IWIP_READINGS_DIR")
    return Path(env) if env else presets_dir() / "readings"


@dataclass(frozen=True)
class Rule:
    """Overrides for the presets whose name matches ``presets`` and not ``exclude``."""

    presets: tuple[str, ...]
    exclude: tuple[str, ...]
    overrides: dict[str, Any]
    sources: dict[str, str]

    def matches(self, preset_name: str) -> bool:
        """True if this rule applies to the preset ``preset_name``."""
        hit = any(fnmatch.fnmatchcase(preset_name, p) for p in self.presets)
        return hit and not any(fnmatch.fnmatchcase(preset_name, p) for p in self.exclude)


@dataclass(frozen=True)
class Reading:
    """A named reading of the paper: its title, rationale (quoting the paper) and rules."""

    name: str
    title: str
    rationale: str
    rules: tuple[Rule, ...] = field(default_factory=tuple)

    def overrides_for(self, preset_name: str | None) -> dict[str, Any]:
        """The configuration overrides this reading puts on ``preset_name`` (rules in order)."""
        out: dict[str, Any] = {}
        if preset_name is None:
            return out
        for rule in self.rules:
            if rule.matches(preset_name):
                out.update(rule.overrides)
        return out

    def sources_for(self, preset_name: str | None) -> dict[str, str]:
        """Where each of :meth:`overrides_for`'s numbers comes from."""
        out: dict[str, str] = {}
        if preset_name is None:
            return out
        for rule in self.rules:
            if rule.matches(preset_name):
                out.update(rule.sources)
        return out

    def summary(self) -> dict[str, Any]:
        """JSON-ready description for listings."""
        return {
            "name": self.name,
            "title": self.title,
            "rationale": self.rationale,
            "default": self.name == DEFAULT_READING,
            "rules": [
                {
                    "presets": list(r.presets),
                    "exclude": list(r.exclude),
                    "set": {k: _json_value(v) for k, v in r.overrides.items()},
                    "source": dict(r.sources),
                }
                for r in self.rules
            ],
        }


def _json_value(value: Any) -> Any:
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


def _patterns(where: str, value: Any, *, required: bool) -> tuple[str, ...]:
    if value is None and not required:
        return ()
    if not isinstance(value, list) or (required and not value) or not all(isinstance(p, str) and p for p in value):
        raise ReadingError(where, "expected a non-empty list of preset name patterns")
    return tuple(value)


def _parse_rule(file: str, i: int, raw: Any) -> Rule:
    where = f"{file}: rules[{i}]"
    if not isinstance(raw, dict):
        raise ReadingError(where, "expected a table with presets, set and source")
    unknown = set(raw) - ALLOWED_RULE
    if unknown:
        raise ReadingError(f"{where}.{sorted(unknown)[0]}", "unknown field")
    presets = _patterns(f"{where}.presets", raw.get("presets"), required=True)
    exclude = _patterns(f"{where}.exclude", raw.get("exclude"), required=False)
    own = raw.get("set", {})
    sources = raw.get("source", {})
    if not isinstance(own, dict) or not own:
        raise ReadingError(f"{where}.set", "expected a table of configuration keys")
    if not isinstance(sources, dict):
        raise ReadingError(f"{where}.source", "expected a table of sources")
    overrides: dict[str, Any] = {}
    for key, value in own.items():
        try:
            overrides[key] = validate(key, value)
        except ConfigError as exc:
            raise ReadingError(f"{where}.set: {exc.key}", exc.message) from None
        src = sources.get(key)
        if not isinstance(src, str) or not src.strip():
            raise ReadingError(f"{where}.source: {key}", "has no source (cite the paper or say 'assumption: ...')")
    for key in sources:
        if key not in own:
            raise ReadingError(f"{where}.source: {key}", "cites a key that the rule does not set")
    return Rule(presets=presets, exclude=exclude, overrides=overrides, sources={k: str(sources[k]) for k in own})


def reading_names(directory: Path | None = None) -> list[str]:
    """Names of the readings, sorted."""
    directory = directory or readings_dir()
    return sorted(p.stem for p in directory.glob("*.toml"))


def load_reading(name: str, directory: Path | None = None) -> Reading:
    """Load and validate the reading ``name``; unknown -> :class:`ReadingError` (key ``reading``)."""
    directory = directory or readings_dir()
    if not isinstance(name, str) or not name or "/" in name or "\\" in name or name.startswith("."):
        raise ReadingError("reading", f"unknown reading {name!r} (see `iwip-lab readings`)")
    path = directory / f"{name}.toml"
    if not path.is_file():
        raise ReadingError("reading", f"unknown reading {name!r} (see `iwip-lab readings`)")
    file = f"reading {path.name}"
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ReadingError(file, f"invalid TOML: {exc}") from None
    unknown = set(data) - ALLOWED_TOP
    if unknown:
        raise ReadingError(f"{file}: {sorted(unknown)[0]}", "unknown top-level field")
    if data.get("name") != name:
        raise ReadingError(f"{file}: name", f"must equal the file's name {name!r}")
    for text_field in ("title", "rationale"):
        if not isinstance(data.get(text_field), str) or not data[text_field].strip():
            raise ReadingError(f"{file}: {text_field}", "is required (a non-empty string)")
    raw_rules = data.get("rules", [])
    if not isinstance(raw_rules, list):
        raise ReadingError(f"{file}: rules", "expected an array of tables [[rules]]")
    rules = tuple(_parse_rule(file, i, r) for i, r in enumerate(raw_rules))
    return Reading(name=name, title=data["title"].strip(), rationale=" ".join(data["rationale"].split()), rules=rules)


def resolve_reading(reading: str | Reading | None) -> Reading:
    """A :class:`Reading` from a name, a reading, or None (the default reading)."""
    if isinstance(reading, Reading):
        return reading
    return load_reading(DEFAULT_READING if reading is None else reading)


def reading_overrides(reading: str | Reading | None, preset_name: str | None) -> dict[str, Any]:
    """The overrides ``reading`` (None: the default) puts on the preset ``preset_name``.

    They go between the preset's own overrides and its variant's or the user's
    (:mod:`sim_core.config.scenario`)."""
    return resolve_reading(reading).overrides_for(preset_name)


# ------------------------------------------------------------------ the default-reading rule
INERTIA_KEYS = ("plant.m", "plant.l", "plant.M", "plant.L1", "plant.i1")
"""The keys that give the plant's I = m l^2 + M L1^2 + i1 (kg m^2) when ``plant.I`` is not set."""


def _is_assumption(source: str) -> bool:
    return source.strip().lower().startswith("assumption")


def iwip_presets() -> list[str]:
    """The shipped presets of the IWIP (``system.name``): the readings are readings of the paper's
    IWIP, so the TORA's and the Acrobot's presets (Remark 1) never move the default reading."""
    return [n for n in list_presets(presets_dir()) if load_preset(n).overrides.get("system.name", "iwip") == "iwip"]


def _invented_by_preset(reading: str | Reading) -> dict[str, dict[str, Any]]:
    """Per shipped IWIP preset (a user's imports never move the default reading): the keys taking an
    ``assumption:`` source once ``reading`` is applied, with their values."""
    r = resolve_reading(reading)
    out: dict[str, dict[str, Any]] = {}
    for name in iwip_presets():
        preset = load_preset(name)
        values = {**preset.overrides, **r.overrides_for(name)}
        sources = {**preset.sources, **r.sources_for(name)}
        out[name] = {key: values[key] for key, src in sources.items() if _is_assumption(src)}
    return out


def invented_numbers(reading: str | Reading) -> int:
    """The rule's count: how many distinct (key, value) pairs the listed presets take from an
    ``assumption:`` source once ``reading`` is applied (a number shared by presets counts once)."""
    return len({(k, repr(v)) for keys in _invented_by_preset(reading).values() for k, v in keys.items()})


def invented_per_preset(reading: str | Reading) -> int:
    """The alternative count: the ``assumption:``-sourced keys summed over the listed presets
    (a number shared by n presets counts n times)."""
    return sum(len(keys) for keys in _invented_by_preset(reading).values())


COUNTING_RULES: dict[str, Callable[[str | Reading], int]] = {
    "distinct pairs": invented_numbers,
    "per preset": invented_per_preset,
}
"""The ways of counting invented numbers; the default reading's rule uses ``distinct pairs``."""
DEFAULT_COUNTING = "distinct pairs"


def remark7_consistent(reading: str | Reading) -> int:
    """How many shipped IWIP presets have a plant whose Theta = i2 I/(I + i2) is Remark 7's 0.0092
    (within 1 %) once ``reading`` is applied."""
    r = resolve_reading(reading)
    count = 0
    for name in iwip_presets():
        cfg = load_preset(name).config(r.overrides_for(name))
        if abs(physical_plant(cfg).Theta - REMARK7_THETA) <= 0.01 * REMARK7_THETA:
            count += 1
    return count


def pick_by(count: Callable[[str | Reading], int], names: Sequence[str] | None = None) -> str:
    """The reading with the fewest invented numbers as ``count`` counts them; then most presets
    consistent with Remark 7; then the presets as they are (``lab-choices``); then by name."""
    names = list(names) if names is not None else reading_names()
    return min(names, key=lambda n: (count(n), -remark7_consistent(n), n != BASELINE_READING, n))


def default_by_rule() -> str:
    """The README's rule: :func:`pick_by` counting distinct (key, value) pairs."""
    return pick_by(COUNTING_RULES[DEFAULT_COUNTING])


def inertia_of(reading: str | Reading, preset_name: str) -> tuple[float, dict[str, str]]:
    """The plant's I (kg m^2, before any uncertainty) of ``preset_name`` under ``reading``, and the
    source of each key that gives it (``plant.I`` if set, else :data:`INERTIA_KEYS`)."""
    r = resolve_reading(reading)
    preset = load_preset(preset_name)
    cfg = preset.config(r.overrides_for(preset_name))
    sources = {**preset.sources, **r.sources_for(preset_name)}
    keys = ("plant.I",) if cfg["plant.I"] is not None else INERTIA_KEYS
    return physical_plant(cfg).I, {k: sources.get(k, "schema default") for k in keys}


def invents_inertia(reading: str | Reading, preset_name: str) -> bool:
    """True if the I of ``preset_name`` under ``reading`` rests on a number without a paper
    source (an ``assumption:`` or a schema default)."""
    return any(_is_assumption(s) or s == "schema default" for s in inertia_of(reading, preset_name)[1].values())
