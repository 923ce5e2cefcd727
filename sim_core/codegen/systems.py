"""The C export on each Class-I system: which law function is translated, the system slots' names and notes.

The IWIP's module is translated from each law's ``output`` (sim_core/controllers/<law>.py).
On the TORA and the Acrobot the kernel runs the sliding-mode laws through
sim_core/controllers/class_one_laws.py (the law's ``command`` on sim_core/model/class_one.py's
sigma and torque, which call the system module's ``sigma_of``/``torque_of``): the export
translates those same functions, with ``p[P_SYSTEM]`` fixed to the system, so the C holds the
one system's formulas. LQR's output is every system's (tau = -K x on the measurement).
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Mapping
from dataclasses import fields
from typing import Any

from sim_core.config.values import REGISTRY
from sim_core.engine import layout as Lo
from sim_core.systems import SYSTEM_NAMES, system_class

IWIP_MEASUREMENT = ("theta1", "theta1_dot", "theta2", "theta2_dot")
CLASS_ONE_MEASUREMENT = ("q1", "q1_dot", "q2", "q2_dot")


def system_of(cfg: Mapping[str, Any]) -> str:
    """The configuration's ``system.name`` (``iwip`` if absent)."""
    return str(cfg.get("system.name", "iwip"))


def output_function(law: str, module: Any, system: str) -> Any:
    """The jitted output the kernel runs for ``law`` (its ``module``) on ``system``."""
    if system == "iwip" or law == "lqr":
        return module.output
    laws = importlib.import_module("sim_core.controllers.class_one_laws")
    return getattr(laws, f"{law}_output")


def fixed_slots(system: str) -> dict[int, float]:
    """The p slots that are constants of a build for ``system``: ``P_SYSTEM``, its index."""
    return {Lo.P_SYSTEM: float(SYSTEM_NAMES.index(system))}


def measurement_names(system: str) -> tuple[str, ...]:
    """Names of the module's measurement ``meas[0..3]`` (and of the test vectors' columns 1-4)."""
    return IWIP_MEASUREMENT if system == "iwip" else CLASS_ONE_MEASUREMENT


def measurement_text(system: str) -> str:
    """The measurement's meaning and units, for the header."""
    if system == "iwip":
        return "theta1, theta1_dot, theta2, theta2_dot (rad, rad/s)"
    q1, q2 = system_class(system).coordinates
    u1, u2 = q1.unit, q2.unit
    return f"q1 = {q1.name} ({u1}), q1_dot ({u1}/s), q2 = {q2.name} ({u2}), q2_dot ({u2}/s) of the {system}"


def _module_comments(module: Any) -> dict[str, str]:
    text = inspect.getsource(module)
    return {m[1]: m[2].strip() for m in re.finditer(r"^(P_\w+) = [^#\n]+#(.*)$", text, re.M)}


def slot_fields(system: str) -> dict[int, tuple[str, str]]:
    """Absolute p slot -> (field name, comment) of the controller's model and design slots of ``system``.

    Model slots (``P_SYSM0 + i``) are ``model_<name>`` of the system module's ``P_<NAME> = i``;
    the design slots (``P_SYSD0``...) ``sign_phi``, ``alpha1`` and the design's own constants."""
    if system == "iwip":
        return {}
    cls = system_class(system)
    module = importlib.import_module(cls.__module__)
    comments = _module_comments(module)
    out: dict[int, tuple[str, str]] = {}
    for key, value in vars(module).items():
        if key.startswith("P_") and isinstance(value, int) and not isinstance(value, bool):
            note = comments.get(key) or f"{key} of {module.__name__}.pack()"
            out[Lo.P_SYSM0 + value] = (f"model_{key[2:].lower()}", f"the controller's model: {note}")
    out[Lo.P_SYSD0] = ("sign_phi", "sign(Phi) of sigma_dot = Psi + Phi u: u' = sign_phi u (Lemma 1's input)")
    alpha1 = "alpha1, s: weight of the rate error in the sliding variable (31)"
    out[Lo.P_SYSD0 + 1] = ("alpha1", alpha1)
    for i, f in enumerate(fields(cls.design_type)[1:]):
        key = f"{system}.design.{f.name}"
        unit = f.metadata.get("unit", "")
        note = REGISTRY.spec(key).description if key in REGISTRY.specs else ""
        out[Lo.P_SYSD0 + 2 + i] = (f.name, f"{f.name}, {unit}: {note} ({key})")
    return out
