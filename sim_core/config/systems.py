"""Which Class-I system a run simulates, as configuration keys: ``system.name``, each system's parameters and design.

The IWIP keeps its ``plant.*`` keys (sim_core/model/plant.py). Every other system's parameters
are the keys ``<system>.<field>`` and its design constants ``<system>.design.<field>``, made
from the fields of its module's parameter and design dataclasses (their unit, meaning and
source are the one source); the design's alpha1 is the active controller's ``alpha1``.
``uncertainty.param`` names one of the system's parameter keys and ``uncertainty.dparam`` the
percentage it is off by, in the plant or the controller's model (``uncertainty.target``,
scenario 2's analogue). :func:`pack_system` writes the kernel's system slots (``layout.P_SYSTEM``...).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields, replace
from typing import Any

import numpy as np

from sim_core.config.schema import ConfigError, ParamSpec, fspec
from sim_core.engine import layout as Lo
from sim_core.systems import SYSTEM_NAMES, system_class
from sim_core.systems.base import ClassISystem

OTHER_SYSTEMS = tuple(name for name in SYSTEM_NAMES if name != "iwip")
INIT_ALIASES = {"init.q1": "init.theta1", "init.q1_dot": "init.theta1_dot", "init.q2": "init.theta2"}
INIT_ALIASES["init.q2_dot"] = "init.theta2_dot"  # the Class-I names of the initial state, every system


def _param_specs(name: str) -> list[ParamSpec]:
    cls = system_class(name)
    specs = []
    defaults, design = cls.params_type(), cls.design_type()
    for f in fields(cls.params_type):
        meta = f.metadata
        specs.append(
            fspec(
                f"{name}.{f.name}",
                float(getattr(defaults, f.name)),
                f"{meta['meaning']} ({meta['source']})",
                meta["unit"],
                f.name,
                0.0,
                1e4,
                live=False,
            )
        )
    for f in fields(cls.design_type):
        if f.name != "alpha1":
            specs.append(
                fspec(
                    f"{name}.design.{f.name}",
                    float(getattr(design, f.name)),
                    f"design constant of {name}'s desired trajectory (docs/systems.md)",
                    f.metadata.get("unit", ""),
                    f.name,
                    -1e4,
                    1e4,
                )
            )
    return specs


def _uncertain_keys() -> tuple[str, ...]:
    return ("none", *(f"{n}.{f.name}" for n in OTHER_SYSTEMS for f in fields(system_class(n).params_type)))


SYSTEM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "system.name",
        "choice",
        "iwip",
        "the Class-I system simulated: iwip (the paper's), tora, acrobot (Remark 1; docs/systems.md)",
        choices=SYSTEM_NAMES,
        live=False,
    ),
    ParamSpec(
        "uncertainty.param",
        "choice",
        "none",
        "the TORA's or the Acrobot's parameter off by uncertainty.dparam (in the plant or the model,"
        " uncertainty.target); the IWIP's are uncertainty.dI and dm0",
        choices=_uncertain_keys(),
    ),
    fspec("uncertainty.dparam", 0.0, "uncertainty.param is off by this", "%", "Δ", -90.0, 1000.0),
    *(spec for name in OTHER_SYSTEMS for spec in _param_specs(name)),
)


def _system(name: str, cfg: Mapping[str, Any], scale: float) -> ClassISystem:
    cls = system_class(name)
    params = cls.params_type(**{f.name: cfg[f"{name}.{f.name}"] for f in fields(cls.params_type)})
    key = cfg["uncertainty.param"]
    if key != "none" and scale != 1.0:
        field_name = key.split(".", 1)[1]
        params = replace(params, **{field_name: getattr(params, field_name) * scale})
    design_values = {f.name: cfg[f"{name}.design.{f.name}"] for f in fields(cls.design_type) if f.name != "alpha1"}
    alpha1_key = f"controller.{cfg['controller.name']}.alpha1"  # the active law's, if it has one
    if alpha1_key in cfg:
        design_values["alpha1"] = cfg[alpha1_key]
    return cls(params, cls.design_type(**design_values))


def systems(cfg: Mapping[str, Any]) -> tuple[ClassISystem, ClassISystem]:
    """(simulated plant, controller's model) of a non-IWIP configuration, uncertainty applied."""
    name = cfg["system.name"]
    key = cfg["uncertainty.param"]
    if key != "none" and not key.startswith(name + "."):
        raise ConfigError("uncertainty.param", f"{key} is not a parameter of the {name} (system.name)")
    scale = 1.0 + cfg["uncertainty.dparam"] / 100.0
    on_model = cfg["uncertainty.target"] == "model"
    return _system(name, cfg, 1.0 if on_model else scale), _system(name, cfg, scale if on_model else 1.0)


def _check(system: ClassISystem, which: str) -> np.ndarray:
    packed = system.packed()
    for q2 in np.linspace(-math.pi, math.pi, 9):
        mass = system.inertia(np.array([0.0, q2]))
        if not (np.all(np.isfinite(mass)) and mass[0, 0] > 0.0 and np.linalg.det(mass) > 0.0):
            raise ConfigError(
                f"{system.name}.{fields(system.params_type)[0].name}",
                f"the {which} {system.name}'s inertia matrix is not positive definite at q2 = {q2:.3g} rad",
            )
    return packed


def pack_system(p: np.ndarray, cfg: Mapping[str, Any], alpha1: float) -> None:
    """Write the kernel's system slots of ``p`` for ``cfg`` (``alpha1`` in s: the controller's)."""
    name = cfg["system.name"]
    p[Lo.P_SYSTEM] = float(SYSTEM_NAMES.index(name))
    if name == "iwip":
        return
    plant, model = systems(cfg)
    p[Lo.P_SYS0 : Lo.P_SYS0 + len(plant.packed())] = _check(plant, "simulated")
    p[Lo.P_SYSM0 : Lo.P_SYSM0 + len(model.packed())] = _check(model, "model's")
    design = model.design_vector()[1:]  # alpha1 (the first field) is the controller's
    sign = 1.0 if model.sigma_input_gain(model.upright()[[0, 2]]) > 0 else -1.0
    p[Lo.P_SYSD0 : Lo.P_SYSD0 + 2 + len(design)] = [sign, alpha1, *design]
