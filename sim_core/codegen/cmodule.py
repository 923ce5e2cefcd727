"""The exported C99 module (``iwip_controller.h``/``.c``) of one configured controller.

The law functions are translated from the kernel's own code (:mod:`.translate`); only the
glue is written here, and it follows the kernel's time-stepping contract: output at t_k,
the actuator's command and saturation, then the forward-Euler update of the state.
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sim_core.codegen.systems import fixed_slots, measurement_text, output_function, slot_fields, system_of
from sim_core.codegen.translate import D_NAMES, CodegenError, Naming, Translation
from sim_core.config.values import REGISTRY, pack
from sim_core.controllers import CONTROLLERS
from sim_core.engine import layout as Lo
from sim_core.model import actuator

EXPORTABLE = ("stw", "astw", "smc", "rise", "lqr")
DIAG_FIELDS = tuple(D_NAMES[i] for i in range(Lo.N_D))
KEY_ALIASES = {"proj": "projection"}  # gain field -> its configuration key's last part
MODEL_NOTES = {
    "mi": "I of the controller's model, kg m^2",
    "mi2": "i2 of the controller's model, kg m^2",
    "mm0": "m0 of the controller's model, kg m",
    "g": "g, m/s^2",
}


@dataclass(frozen=True)
class Field:
    """One ``iwip_real`` member: its name, slot in the kernel's array, value at t = 0, comment."""

    name: str
    slot: int
    value: float
    comment: str


@dataclass(frozen=True)
class CModule:
    """The generated files and what a harness needs to drive them."""

    controller: str
    real: str
    header: str
    source: str
    gains: tuple[Field, ...]
    state: tuple[Field, ...]
    command: str  # "torque" (N m) or "voltage" (V)
    system: str = "iwip"  # system.name: the Class-I system whose sigma and torque the module computes


def _layout_comments() -> dict[str, str]:
    text = inspect.getsource(Lo)
    return {m[1]: m[2].strip() for m in re.finditer(r"^(P_\w+) = [^#\n]+#(.*)$", text, re.M)}


def law_module(name: str) -> Any:
    """The module of controller ``name`` (``sim_core.controllers.<name>``)."""
    if name not in EXPORTABLE:
        raise CodegenError(f"controller.name: {name!r} has no C export (exportable: {', '.join(EXPORTABLE)})")
    return importlib.import_module(f"sim_core.controllers.{name}")


def translate_law(
    name: str, real: str = "double", sources: Mapping[str, str] | None = None, system: str = "iwip"
) -> tuple[Translation, Any]:
    """Translate controller ``name``'s output on ``system`` (:func:`.systems.output_function`), its
    update and the actuator; ``sources`` may replace a function's source text (by ``output``/``update``:
    the law module's), which the tests use to change a law."""
    mod = law_module(name)
    naming = Naming.of_module(mod)
    naming.gains.update({slot: f[0] for slot, f in slot_fields(system).items()})
    tr = Translation(real=real, naming=naming, fixed=fixed_slots(system))
    src = dict(sources or {})
    if system != "iwip" and "output" in src:
        raise CodegenError("sources: the output of another system than the IWIP is not the law module's")
    out = tr.translate(output_function(name, mod, system), source=src.get("output"))
    upd = tr.translate(mod.update, source=src.get("update")) if hasattr(mod, "update") else None
    act = tr.translate(actuator.actuate)
    if out.n_returns != 1 or (upd is not None and upd.n_returns != 0) or act.n_returns != 3:
        raise CodegenError(f"{name}: output must return the command, update nothing, actuate 3 values")
    return tr, (out, upd, act)


def generate(
    cfg: Mapping[str, Any],
    real: str = "double",
    provenance: str = "",
    sources: Mapping[str, str] | None = None,
) -> CModule:
    """The C module of the configured controller with the configuration's numbers written in."""
    if real not in ("double", "float"):
        raise CodegenError(f"--real: {real!r} is not double or float")
    system = system_of(cfg)
    name = cfg["controller.name"]
    tr, (out, upd, act) = translate_law(name, real, sources, system)
    p = pack(cfg)
    c0 = CONTROLLERS[name].initial_state(dict(cfg))
    comments = _layout_comments()
    comments.update({f"P_{f[0].upper()}": f[1] for f in slot_fields(system).values()})
    gains = []
    for slot in sorted(tr.p_slots | {Lo.P_DT}):
        fname = tr.gain_name(slot)
        key = f"controller.{name}.{KEY_ALIASES.get(fname, fname)}"
        if key in REGISTRY.specs and (system == "iwip" or fname != "alpha1"):
            spec = REGISTRY.spec(key)
            head = ", ".join(x for x in (spec.symbol or fname, spec.unit) if x)
            note = f"{head}: {spec.description}" + (" (1 on, 0 off)" if spec.kind == "bool" else "")
        else:
            note = MODEL_NOTES.get(fname) or comments.get(f"P_{fname.upper()}", "")
        gains.append(Field(fname, slot, float(p[slot]), note))
    names = [g.name for g in gains]
    if len(set(names)) != len(names):
        raise CodegenError(f"{name}: two parameter slots share a field name: {names}")
    state = tuple(
        Field(tr.state_name(s), s, float(c0[s]), "internal state, advanced by forward Euler")
        for s in sorted(tr.c_slots)
    )
    command = "voltage" if p[Lo.P_MOTOR_ON] != 0.0 else "torque"
    header = _header(name, real, provenance, tuple(gains), state, command, system)
    source = _source(tr, name, tuple(gains), state, out.c_name, upd.c_name if upd else None, act.c_name, system)
    return CModule(name, real, header, source, tuple(gains), state, command, system)


def _members(fields: tuple[Field, ...], empty: str) -> str:
    if not fields:
        return f"    iwip_real unused; /* {empty} */\n"
    return "".join(f"    iwip_real {f.name}; /* {f.comment.replace('*/', '* /')} */\n" for f in fields)


def _header(
    name: str,
    real: str,
    provenance: str,
    gains: tuple[Field, ...],
    state: tuple[Field, ...],
    command: str,
    system: str = "iwip",
) -> str:
    info = CONTROLLERS[name]
    on = "" if system == "iwip" else f" on the {system} (system.name), its sigma (31) and Lemma 1's torque"
    system_macro = "" if system == "iwip" else f'#define IWIP_SYSTEM "{system}"\n'
    wheel = "wheel" if system == "iwip" else "q2"
    unit = "motor voltage, V" if command == "voltage" else "torque, N m"
    prov = "".join(f" * {line}\n" for line in provenance.splitlines())
    setters = "".join(f"void iwip_controller_set_{g.name}(iwip_controller *c, iwip_real value);\n" for g in gains)
    diag = "".join(f"    iwip_real {f};\n" for f in DIAG_FIELDS)
    return f"""/* iwip_controller.h: {info.title}{on}, exported from IWIP Lab as portable C99.
 *
{prov} *
 * No heap, no globals, only <math.h>. The step follows the lab's contract: at t_k the
 * command is computed from the measurement and saturated as the lab's actuator does, then
 * the controller's states advance by forward Euler over dt. The command is the {unit}.
 * The actuator's saturation flag is computed from the measured {wheel} speed.
 */
#ifndef IWIP_CONTROLLER_H
#define IWIP_CONTROLLER_H

typedef {real} iwip_real;

#define IWIP_CONTROLLER_LAW "{name}"
{system_macro}#define IWIP_COMMAND_IS_VOLTAGE {1 if command == "voltage" else 0}

/* Gains and parameters (live: change them with the setters between two steps). */
typedef struct iwip_gains {{
{_members(gains, "no gains")}}} iwip_gains;

/* Internal state (reset by iwip_controller_reset). */
typedef struct iwip_state {{
{_members(state, "this law has no internal state")}}} iwip_state;

/* Diagnostics of the last step (sigma of (31), th1d = theta1d of (26), u, k1, k2, w). */
typedef struct iwip_diag {{
{diag}}} iwip_diag;

struct iwip_controller {{
    iwip_gains gains;
    iwip_state state;
    iwip_diag diag;
    iwip_real output;    /* the law's output before the actuator (torque N m, or V) */
    iwip_real saturated; /* -1, 0, +1: the actuator's saturation at the last step */
}};
typedef struct iwip_controller iwip_controller;

/* Exported gains, state at t = 0. */
void iwip_controller_init(iwip_controller *c);
/* State back to t = 0; the gains are kept. */
void iwip_controller_reset(iwip_controller *c);
/* meas: {measurement_text(system)} at t_k; returns the command
   held over [t_k, t_k + dt) and advances the state. */
iwip_real iwip_controller_step(iwip_controller *c, const iwip_real meas[4]);
/* Bytes of one iwip_controller and of its internal state. */
unsigned long iwip_controller_size(void);
unsigned long iwip_controller_state_size(void);
{setters}
#endif /* IWIP_CONTROLLER_H */
"""


def _source(
    tr: Translation,
    name: str,
    gains: tuple[Field, ...],
    state: tuple[Field, ...],
    out_fn: str,
    upd_fn: str | None,
    act_fn: str,
    system: str = "iwip",
) -> str:
    lit = tr.literal
    origin = f"sim_core/controllers/{name}.py"
    if system != "iwip":
        origin += f", class_one_laws.py, sim_core/model/class_one.py, sim_core/systems/{system}.py"
    reset_lines = "".join(f"    c->state.{s.name} = {lit(s.value)};\n" for s in state) or "    c->state.unused = 0;\n"
    reset_lines += "".join(f"    c->diag.{f} = 0;\n" for f in DIAG_FIELDS)
    init_lines = "".join(f"    c->gains.{g.name} = {lit(g.value)};\n" for g in gains)
    setters = "".join(
        f"void iwip_controller_set_{g.name}(iwip_controller *c, iwip_real value) {{ c->gains.{g.name} = value; }}\n"
        for g in gains
    )
    update = f"    {upd_fn}(&c->gains, &c->state, &c->diag, sat, c->gains.dt);\n" if upd_fn else ""
    return f"""/* iwip_controller.c: generated by IWIP Lab from {origin} and
 * sim_core/model/actuator.py (the kernel's own law functions, translated); do not edit by hand. */
#include <math.h>

#include "iwip_controller.h"

/* ---- translated from the kernel ---- */
{tr.source()}
/* ---- interface ---- */
void iwip_controller_reset(iwip_controller *c)
{{
{reset_lines}    c->output = 0;
    c->saturated = 0;
}}

void iwip_controller_init(iwip_controller *c)
{{
{init_lines}    iwip_controller_reset(c);
}}

iwip_real iwip_controller_step(iwip_controller *c, const iwip_real meas[4])
{{
    iwip_real tau;
    iwip_real volt;
    iwip_real sat;
    iwip_real cmd = {out_fn}(&c->gains, &c->state, meas, &c->diag);
    {act_fn}(&c->gains, cmd, meas[3], meas[3], &tau, &volt, &sat);
{update}    c->output = cmd;
    c->saturated = sat;
    return (c->gains.motor_on != 0) ? volt : tau;
}}

unsigned long iwip_controller_size(void) {{ return (unsigned long)sizeof(iwip_controller); }}
unsigned long iwip_controller_state_size(void) {{ return (unsigned long)sizeof(iwip_state); }}

{setters}"""
