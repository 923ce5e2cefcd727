"""The wizard's walk through the 8 steps (:class:`WizardState`, JSON round trip) and its export
as a preset (:func:`preset_toml`)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_core.config.presets import load_preset
from sim_core.config.readings import BASELINE_READING, resolve_reading
from sim_core.config.scenario import Scenario
from sim_core.config.schema import ConfigError
from sim_core.config.values import REGISTRY, canonical_key, resolve, to_json, validate
from sim_core.tuning.algorithm import STEPS, TUNED_KEYS, TuningStep, k1_0_for_km, step
from sim_core.tuning.class_one import skipped, step_for
from sim_core.tuning.tries import K_K1_0, K_KM, Metrics, TryRecord, run_metrics

# ---------------------------------------------------------------- the wizard's state
WIZARD_VERSION = 1


@dataclass
class WizardState:
    """A walk through the 8 steps: the scenario, the current step, the values kept at each
    step and every try. ``base`` are the scenario's overrides (a preset's), ``sources``
    their sources; the configuration to run is ``base`` overlaid by the kept values in step
    order (:meth:`config`)."""

    base: dict[str, Any]
    sources: dict[str, str] = field(default_factory=dict)
    preset: str | None = None
    current: int = 1
    chosen: dict[int, dict[str, Any]] = field(default_factory=dict)
    history: list[TryRecord] = field(default_factory=list)

    @classmethod
    def for_preset(cls, name: str, reading: str | None = BASELINE_READING) -> WizardState:
        """A fresh walk on preset ``name`` under ``reading`` (default: the presets as they are;
        None: the default reading) with the ASTW in force: the scenario of
        :mod:`sim_core.config.scenario`'s rule, each value with its source."""
        p = load_preset(name)
        r = resolve_reading(reading)
        base = Scenario(name, "astw", r.name).overrides()
        sources = dict(p.sources)
        if p.overrides.get("controller.name", "astw") != "astw":
            sources.update(p.controller_gains("astw")[1])
            sources["controller.name"] = "the 8-step algorithm tunes the ASTW"
        sources.update({k: f"reading {r.name}: {v}" for k, v in r.sources_for(name).items()})
        return cls(base=base, sources=sources, preset=name)

    # -------------------------------------------------------------- navigation
    @property
    def system(self) -> str:
        """The scenario's ``system.name`` (iwip, tora, acrobot)."""
        return str(self.base.get("system.name", "iwip"))

    @property
    def step(self) -> TuningStep:
        """The current :class:`TuningStep`, as it stands on :attr:`system`."""
        return step_for(self.current, self.system)

    def skipped(self) -> dict[int, str]:
        """``{step: why it does not apply}`` on :attr:`system` (the walk passes over these)."""
        return skipped(self.system)

    def next(self) -> int:
        """Go to the next step that applies (stays at 8); returns the current step number."""
        n = self.current + 1
        while n in self.skipped():
            n += 1
        self.current = min(n, len(STEPS))
        return self.current

    def back(self) -> int:
        """Go to the previous step that applies (stays at 1); the values kept later stay recorded."""
        n = self.current - 1
        while n in self.skipped():
            n -= 1
        self.current = max(n, 1)
        return self.current

    def locked(self) -> tuple[str, ...]:
        """The tunable keys the current step does not unlock."""
        return tuple(k for k in TUNED_KEYS if k not in self.step.unlocks)

    # -------------------------------------------------------------- values
    def config(self, upto: int | None = None) -> dict[str, Any]:
        """Resolved configuration: ``base`` and the values kept at steps 1..``upto`` (all)."""
        last = len(STEPS) if upto is None else upto
        layers = [self.chosen[n] for n in sorted(self.chosen) if n <= last]
        return resolve(self.base, *layers)

    def choose(self, values: Mapping[str, Any], number: int | None = None) -> dict[str, Any]:
        """Keep ``values`` at step ``number`` (default: the current one) and return them
        validated. Only the step's unlocked and derived keys are accepted (else
        :class:`ConfigError`); at step 8 a km without k1(0) also sets k1(0) by
        :func:`k1_0_for_km`."""
        n = self.current if number is None else number
        clean = self.clean(values, n)
        self.chosen[n] = {**self.chosen.get(n, {}), **clean}
        return clean

    def clean(self, values: Mapping[str, Any], number: int) -> dict[str, Any]:
        """``values`` validated for step ``number``: only its unlocked and derived keys (else
        :class:`ConfigError`); at step 8 a km without k1(0) also sets k1(0) by :func:`k1_0_for_km`."""
        st = step_for(number, self.system)
        clean: dict[str, Any] = {}
        for key, value in values.items():
            if key not in st.unlocks and key not in st.derived:
                why = f"it unlocks {', '.join(st.unlocks)}" if st.unlocks else "it sets no key here"
                raise ConfigError(key, f"locked at step {number} ({why})")
            clean[key] = validate(key, value)
        if number == 8 and K_KM in clean and K_K1_0 not in clean:
            clean[K_K1_0] = k1_0_for_km(clean[K_KM], self.chosen.get(2, {}))
        return clean

    def trial_config(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """The resolved configuration of a try at the current step with ``values`` (its keys,
        :meth:`clean`): the step's own start (the values kept at the steps before it and so far
        at this one) with ``values`` on top, whatever was kept at later steps."""
        return resolve(self.config(upto=self.current), self.clean(values, self.current))

    def evaluate(
        self,
        config: Mapping[str, Any],
        log: np.ndarray | None = None,
        dt: float | None = None,
        diverged: bool = False,
        label: str = "",
    ) -> TryRecord:
        """Judge a try at the current step (a finished run's ``log``; none for steps 1-3),
        record it in the history and return it."""
        m = None
        if log is not None:
            m = run_metrics(log, float(config["sim.dt"]) if dt is None else dt, config, diverged)
        return self.record(config, m, label)

    def record(self, config: Mapping[str, Any], m: Metrics | None, label: str = "") -> TryRecord:
        """Judge a try at the current step from its metrics ``m`` (:func:`run_metrics`, or
        :func:`aggregate` over seeds), record it in the history and return it."""
        st = self.step
        values = {k: config[k] for k in (*st.unlocks, *st.derived)}
        readout = st.criterion(config, m, self.history)
        rec = TryRecord(st.number, values, None if m is None else dict(m), readout, label)
        self.history.append(rec)
        return rec

    # -------------------------------------------------------------- persistence
    def to_json(self) -> dict[str, Any]:
        """JSON-ready form; :meth:`from_json` reads it back."""
        return {
            "version": WIZARD_VERSION,
            "preset": self.preset,
            "current": self.current,
            "base": to_json(self.base),
            "sources": dict(self.sources),
            "chosen": {str(n): to_json(v) for n, v in sorted(self.chosen.items())},
            "history": [h.to_json() for h in self.history],
        }

    def dumps(self) -> str:
        """:meth:`to_json` as a JSON string (keys sorted)."""
        return json.dumps(self.to_json(), sort_keys=True)

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> WizardState:
        """Inverse of :meth:`to_json` (every value validated again)."""
        if d.get("version") != WIZARD_VERSION:
            raise ConfigError("version", f"unsupported wizard state version {d.get('version')!r}")
        base = {k: validate(k, v) for k, v in dict(d["base"]).items()}
        resolve(base)
        chosen = {int(n): {k: validate(k, v) for k, v in vals.items()} for n, vals in d.get("chosen", {}).items()}
        current = int(d.get("current", 1))
        step(current)
        return cls(
            base=base,
            sources=dict(d.get("sources", {})),
            preset=d.get("preset"),
            current=current,
            chosen=chosen,
            history=[TryRecord.from_json(h) for h in d.get("history", [])],
        )

    def kept_sources(self) -> dict[str, str]:
        """A source for every kept key: the last step that set it."""
        out: dict[str, str] = {}
        for n in sorted(self.chosen):
            for key in self.chosen[n]:
                out[key] = f"tuned by the 8-step wizard, step {n}"
        return out

    def preset_toml(self, title: str, description: str = "") -> str:
        """The scenario with the kept values as a preset (see :func:`preset_toml`)."""
        kept = {k: v for n in sorted(self.chosen) for k, v in self.chosen[n].items()}
        return preset_toml(title, description, self.base, self.sources, kept, self.kept_sources())


# ---------------------------------------------------------------- preset export
def _toml_value(key: str, v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            raise ConfigError(key, "NaN cannot be exported")
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    raise ConfigError(key, f"cannot export {v!r} to TOML")


def _toml_str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)  # a JSON string is a valid TOML basic string


def preset_toml(
    title: str,
    description: str,
    base: Mapping[str, Any],
    base_sources: Mapping[str, str],
    kept: Mapping[str, Any],
    kept_sources: Mapping[str, str],
) -> str:
    """A self-contained preset: ``base``'s keys with their sources, then the ``kept`` keys
    (overriding the base's) with theirs. Keys with a None value (derived) are left out.
    Raises :class:`ConfigError` if a key has no source."""
    merged: dict[str, Any] = {k: v for k, v in base.items() if v is not None}
    sources = {k: base_sources.get(k, "") for k in merged}
    for key, value in kept.items():
        if value is None:
            merged.pop(key, None)
            sources.pop(key, None)
            continue
        merged[key] = value
        sources[key] = kept_sources.get(key, "")
    for key in merged:
        REGISTRY.spec(canonical_key(key))  # (init.q1 is another name of init.theta1: the TORA's presets use it)
        if not str(sources.get(key, "")).strip():
            raise ConfigError(key, "has no source")
    lines = [f"title = {_toml_str(title)}", f"description = {_toml_str(description)}", "", "[set]"]
    lines += [f"{_toml_str(k)} = {_toml_value(k, v)}" for k, v in merged.items()]
    lines += ["", "[source]"]
    lines += [f"{_toml_str(k)} = {_toml_str(sources[k])}" for k in merged]
    return "\n".join(lines) + "\n"
