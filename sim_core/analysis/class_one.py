"""The linear analysis of the TORA and the Acrobot as configured: poles, zero dynamics on sigma = 0, the TORA's margin.

About the upright, with the configuration's plant and the controller's model (uncertainty
applied, sim_core/config/systems.py): the open loop's poles; for a sliding-mode law (ASTW,
STW, SMC, RISE) the ideal sliding mode on the model's sigma = 0 of the plant's linearisation
(sim_core/systems/linear.py ``sliding_loop``: its poles are the zero dynamics' and the
skeleton's reaching pole -1/alpha1); for LQR the discrete closed loop A_d - B_d K at the
control period. On the TORA the margin to model error (docs/systems.md): the zero dynamics are
Hurwitz iff c Delta(m e) < alpha1, Delta(m e) = (m e)_plant - (m e)_model. On the Acrobot the
normal form is not triangular and the core a saddle: the results are local only (its region of
attraction is estimated by runs, ``iwip-lab reproduce``'s Remark 1 section).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_core.config.systems import systems
from sim_core.systems import linear
from sim_core.systems.tora import Tora

SLIDING = ("astw", "stw", "smc", "rise")


@dataclass(frozen=True)
class SystemAnalysis:
    """The linear analysis of one configuration of a system other than the IWIP (poles in 1/s)."""

    system: str
    controller: str
    open_loop: tuple[complex, ...]
    closed_loop: tuple[complex, ...]  # the sliding mode's (zero dynamics and -1/alpha1) or LQR's
    how: str
    me_delta: float | None = None  # TORA: (m e)_plant - (m e)_model, kg m
    me_margin: float | None = None  # TORA: alpha1/c, kg m
    note: str = ""

    @property
    def stable(self) -> bool:
        """All closed-loop poles strictly in the left half-plane."""
        return bool(self.closed_loop) and all(z.real < 0.0 for z in self.closed_loop)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready: poles as [re, im] pairs."""
        return {
            "system": self.system,
            "controller": self.controller,
            "open_loop": _pairs(self.open_loop),
            "closed_loop": _pairs(self.closed_loop),
            "how": self.how,
            "stable": self.stable,
            "me_delta": self.me_delta,
            "me_margin": self.me_margin,
            "note": self.note,
        }


def _pairs(poles: tuple[complex, ...]) -> list[list[float]]:
    """Poles as JSON-ready [re, im] pairs."""
    return [[z.real, z.imag] for z in poles]


def _lqr_poles(cfg: dict[str, Any], plant: Any) -> tuple[complex, ...]:
    from scipy.signal import cont2discrete  # imported here: it costs ~0.5 s at start-up

    from sim_core.config.values import pack
    from sim_core.controllers import lqr
    from sim_core.engine import layout as Lo

    p = pack(cfg)
    g = Lo.P_C0
    K = np.array([[p[g + lqr.G_K_THETA1], p[g + lqr.G_K_THETA1_DOT], p[g + lqr.G_K_THETA2], p[g + lqr.G_K_WHEEL]]])
    A, B = linear.linearise(plant)
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), cfg["sim.dt"], method="zoh")
    z = np.linalg.eigvals(Ad - Bd @ K)
    return tuple(complex(np.log(v) / cfg["sim.dt"]) for v in z)  # as continuous-time poles s = ln(z)/dt


def analyse_system(cfg: dict[str, Any]) -> SystemAnalysis:
    """The analysis of a resolved configuration whose ``system.name`` is not ``iwip``."""
    plant, model = systems(cfg)
    law = str(cfg["controller.name"])
    open_loop = linear.open_loop_poles(plant)
    me_delta = me_margin = None
    if isinstance(plant, Tora) and isinstance(model, Tora):
        me_delta = plant.params.m * plant.params.e - model.params.m * model.params.e
        me_margin = model.me_margin()
    note = (
        "local only: the Acrobot's normal form is not triangular, its core a saddle" if plant.name == "acrobot" else ""
    )
    if law in SLIDING:
        alpha1 = float(model.design.alpha1)
        loop = linear.sliding_loop(model, 1.0 / alpha1, plant)
        how = f"ideal sliding mode on the model's sigma = 0 (alpha1 = {alpha1:g} s), plant's linearisation"
        return SystemAnalysis(plant.name, law, open_loop, loop.poles, how, me_delta, me_margin, note)
    if law == "lqr":
        how = f"discrete LQR at dt = {cfg['sim.dt']:g} s, poles as ln(z)/dt"
        return SystemAnalysis(plant.name, law, open_loop, _lqr_poles(cfg, plant), how, me_delta, me_margin, note)
    return SystemAnalysis(
        plant.name, law, open_loop, open_loop, "no feedback: the open loop", me_delta, me_margin, note
    )


def render(a: SystemAnalysis, preset: str) -> str:
    """The analysis as a short report."""

    def c(z: complex) -> str:
        return (
            f"{z.real:.6g}" if abs(z.imag) < 1e-9 else f"{z.real:.6g} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.6g}j"
        )

    lines = [
        f"preset {preset}, system {a.system}, controller {a.controller}",
        f"verdict: {'STABLE' if a.stable else 'UNSTABLE'} (linear, about the upright)",
        "open loop poles (1/s): " + ", ".join(c(z) for z in a.open_loop),
        f"closed loop ({a.how}):",
        "  poles (1/s): " + ", ".join(c(z) for z in a.closed_loop),
    ]
    if a.me_margin is not None and a.me_delta is not None:
        ok = a.me_delta < a.me_margin
        lines.append(
            f"margin (TORA): stable iff Delta(m e) < alpha1/c = {a.me_margin:.6g} kg m;"
            f" now Delta(m e) = {a.me_delta:.6g} kg m: {'inside' if ok else 'OUTSIDE'}"
        )
    if a.note:
        lines.append(f"note: {a.note}")
    return "\n".join(lines)
