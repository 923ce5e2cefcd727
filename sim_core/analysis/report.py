"""The analysis of one configuration: :func:`analyse` and its JSON form."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sim_core.analysis.gains import REACH_LAWS, Band, Reaching, band, reaching
from sim_core.analysis.linear import (
    STATE_NAMES,
    actuator_gains,
    closed_loop,
    equivalent_control_gain,
    hurwitz,
    linear_law,
    plant_linearisation,
    sigma_gradient,
    sorted_complex,
    upright_params,
)
from sim_core.analysis.margin import (
    Margin,
    ZeroDynamics,
    exact_lqr_plant,
    key_limit_text,
    lqr_margin,
    zero_dynamics,
    zero_dynamics_margin,
)
from sim_core.analysis.sampled import sampled_loop, sensor_model
from sim_core.analysis.verdict import band_json, reaching_json, verdict_of, verification_json
from sim_core.analysis.verify import VERIFY_SECONDS, Verification, verify
from sim_core.controllers import CONTROLLERS
from sim_core.engine import layout as Lo
from sim_core.model.plant import derive_plant, true_plant

SLIDING_LAWS = ("stw", "astw", "smc", "rise")
LINEARISATION_ASSUMES = (
    "equivalent control, linearised at the upright: cannot see the switching gains, the adaptation,"
    " the actuator's saturation or the initial condition"
)


@dataclass(frozen=True)
class Analysis:
    """Everything :func:`analyse` finds for one configuration."""

    controller: str
    I_model: float
    I_true: float
    i2: float
    m0_model: float
    m0_true: float
    g: float
    alpha1: float | None
    jacobian: np.ndarray | None
    jacobian_method: str
    eigenvalues: tuple[complex, ...]
    zero_dynamics: ZeroDynamics | None
    margin: Margin | None
    dt: float
    sampled_law: str
    linear_law_eigenvalues: tuple[complex, ...]
    discrete_poles: tuple[complex, ...]
    notes: tuple[str, ...] = field(default_factory=tuple)
    sigma_input_gain: float | None = None
    reaching: Reaching | None = None
    band: Band | None = None
    verification: Verification | None = None

    @property
    def stable(self) -> bool:
        """Continuous closed loop stable (the sigma eigenvalue at 0 of the equivalent control excepted)."""
        if self.zero_dynamics is not None:
            return self.zero_dynamics.stable
        return hurwitz(self.eigenvalues)

    @property
    def discrete_stable(self) -> bool:
        """Every sampled-loop pole strictly inside the unit circle (False when there is no sampled loop)."""
        return bool(self.discrete_poles) and all(abs(z) < 1.0 for z in self.discrete_poles)

    @property
    def verdict(self) -> tuple[str, tuple[str, ...]]:
        """("verified" | "not verified" | "unstable", the reasons): the linearisation, the gain
        check and the verification run together (``sim_core.analysis.verdict``)."""
        return verdict_of(self)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form; complex numbers as ``{"re": .., "im": ..}``."""
        zd = self.zero_dynamics
        mg = self.margin
        word, reasons = self.verdict
        return {
            "verdict": word,
            "verdict_reasons": list(reasons),
            "linearisation_assumes": LINEARISATION_ASSUMES if self.controller in SLIDING_LAWS else "",
            "reaching": reaching_json(self.reaching),
            "chattering": band_json(self.band),
            "verification": verification_json(self.verification),
            "controller": self.controller,
            "plant": {
                "I_model": self.I_model,
                "I_true": self.I_true,
                "i2": self.i2,
                "m0_model": self.m0_model,
                "m0_true": self.m0_true,
                "g": self.g,
            },
            "alpha1": self.alpha1,
            "sigma_input_gain": self.sigma_input_gain,
            "state": list(STATE_NAMES),
            "jacobian": None if self.jacobian is None else [[float(v) for v in row] for row in self.jacobian],
            "jacobian_method": self.jacobian_method,
            "eigenvalues": _cjson(self.eigenvalues),
            "stable": self.stable,
            "zero_dynamics": None
            if zd is None
            else {
                "equation": "(dI - alpha1) s^2 - (1 + alpha1 m0_model g) s - m0_true g = 0",
                "coefficients": list(zd.coefficients),
                "eigenvalues": _cjson(zd.eigenvalues),
                "stable": zd.stable,
            },
            "margin": None
            if mg is None
            else {
                "dI_max": _finite(mg.dI_max),
                "percent_of_I_model": _finite(mg.percent),
                "dI": mg.dI,
                "dI_percent": mg.dI_percent,
                "stable": mg.stable,
                "unbounded": mg.unbounded,
                "method": mg.method,
                "note": mg.note,
                "key_limit": mg.key_limit,
            },
            "dt": self.dt,
            "sampled_law": self.sampled_law,
            "linear_law_eigenvalues": _cjson(self.linear_law_eigenvalues),
            "discrete_poles": _cjson(self.discrete_poles),
            "discrete_stable": self.discrete_stable,
            "notes": list(self.notes),
        }


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _cjson(values: tuple[complex, ...]) -> list[dict[str, float]]:
    return [{"re": float(z.real), "im": float(z.imag)} for z in values]


@dataclass
class _Closure:
    """How the loop closes around the upright: the Jacobian and how it was found, plus the
    sliding laws' zero dynamics (None for the others)."""

    method: str = ""
    J: np.ndarray | None = None
    keq: np.ndarray = field(default_factory=lambda: np.zeros((1, 3)))
    alpha1: float | None = None
    sigma_gain: float | None = None
    degenerate: bool = False
    zd: ZeroDynamics | None = None
    margin: Margin | None = None
    notes: list[str] = field(default_factory=list)


def _sliding_closure(cfg: dict[str, Any], name: str, p: np.ndarray, A: np.ndarray, B: np.ndarray) -> _Closure:
    """A sliding law (``SLIDING_LAWS``): the equivalent control's Jacobian along the true plant,
    the zero dynamics and their margin in dI (kg m^2)."""
    model, plant = derive_plant(cfg), true_plant(cfg)
    dI = plant.I - model.I
    alpha1 = float(cfg[f"controller.{name}.alpha1"])
    out = _Closure(alpha1=alpha1)
    c_row = sigma_gradient(p)
    cB = float((c_row @ B)[0, 0])
    out.degenerate = abs(cB) <= 1e-12 * float(np.abs(c_row).sum() * np.abs(B).sum())
    if out.degenerate:
        out.sigma_gain = 0.0
        out.method = "none: sigma_dot does not depend on the torque here (c B = 0), no equivalent control"
        out.notes.append("dI = alpha1: the torque does not reach sigma_dot (its relative degree drops)")
    else:
        out.sigma_gain = cB * actuator_gains(p)[0] * float(p[Lo.P_THETA])
        out.keq = equivalent_control_gain(A, B, c_row)
        out.J = A - B @ out.keq
        out.method = "numerical, equivalent control (sigma_dot = 0 along the true plant)"
        if out.sigma_gain < 0:
            out.notes.append(
                "d(sigma_dot)/du < 0: beyond dI = alpha1 the input gain of sigma changes sign,"
                " so the law pushes sigma away from 0 instead of towards it"
            )
    out.zd = zero_dynamics(alpha1, dI, model.m0 * model.g, plant.m0 * plant.g)
    margin = zero_dynamics_margin(alpha1, dI, model.I, 1.0 + alpha1 * model.m0 * model.g, plant.m0 * plant.g)
    out.margin = replace(margin, key_limit=key_limit_text(cfg, margin.dI_max))
    if not out.degenerate:
        out.notes.append(
            "the equivalent control holds sigma: one Jacobian eigenvalue is 0, the others are the zero dynamics"
        )
    return out


def _lqr_closure(cfg: dict[str, Any], p: np.ndarray) -> _Closure:
    """The LQR: the exact A - B K of the true plant and its margin in dI (kg m^2)."""
    plant = true_plant(cfg)
    K = p[Lo.P_C0 : Lo.P_C0 + 3].reshape(1, 3)
    Ae, Be = exact_lqr_plant(cfg, p, plant.I)
    margin = lqr_margin(cfg, p, K, plant.I - derive_plant(cfg).I)
    margin = replace(margin, key_limit=key_limit_text(cfg, margin.dI_max))
    return _Closure(method="exact, A - B K of the true plant", J=Ae - Be @ K, margin=margin)


def analyse(
    cfg: Mapping[str, Any], controller_state: np.ndarray | None = None, verify_seconds: float | None = VERIFY_SECONDS
) -> Analysis:
    """Stability analysis of a resolved configuration (``sim_core.config.values.resolve``).

    ``controller_state``: the live controller state (e.g. SMC's current K, ASTW's k1: the
    chattering band's gain); default the state at t = 0. ``verify_seconds``: length of the
    verification run (s; None: no run)."""
    cfg = dict(cfg)
    name = cfg["controller.name"]
    info = CONTROLLERS[name]
    model = derive_plant(cfg)
    plant = true_plant(cfg)
    dt = float(cfg["sim.dt"])
    p = upright_params(cfg)
    A, B = plant_linearisation(p)
    c0 = info.initial_state(cfg) if controller_state is None else np.asarray(controller_state, dtype=np.float64)
    closure = _sliding_closure(cfg, name, p, A, B) if name in SLIDING_LAWS else _Closure()
    notes = ["sensors taken as ideal: noise, quantisation and differentiation delays are not modelled"]
    notes += closure.notes
    law = linear_law(cfg, p, c0, closure.keq)
    if name == "lqr":
        closure = _lqr_closure(cfg, p)
    elif name == "none":
        closure = _Closure(method="open loop (no controller; the motor's back-EMF kept)", J=A - B @ law.Kx)
    sensors = sensor_model(cfg)
    if closure.degenerate and name in ("stw", "astw"):
        linear_eig: tuple[complex, ...] = ()
        poles: tuple[complex, ...] = ()
    else:
        linear_eig = sorted_complex(np.linalg.eigvals(closed_loop(A, B, law)))
        poles = sorted_complex(np.linalg.eigvals(sampled_loop(A, B, law, dt, sensors)))
    if sensors is not None:
        notes[0] = (
            "sampled loop with the testbed's speed estimates (backward difference and filter);"
            " noise and quantisation are not modelled; the continuous Jacobian takes the sensors as ideal"
        )
    J = closure.J
    c_init = info.initial_state(cfg)
    gain_check = name in REACH_LAWS and not closure.degenerate
    return Analysis(
        controller=name,
        I_model=model.I,
        I_true=plant.I,
        i2=plant.i2,
        m0_model=model.m0,
        m0_true=plant.m0,
        g=plant.g,
        alpha1=closure.alpha1,
        jacobian=J,
        jacobian_method=closure.method,
        eigenvalues=() if J is None else sorted_complex(np.linalg.eigvals(J)),
        zero_dynamics=closure.zd,
        margin=closure.margin,
        dt=dt,
        sampled_law=law.text,
        linear_law_eigenvalues=linear_eig,
        discrete_poles=poles,
        notes=tuple(notes),
        sigma_input_gain=closure.sigma_gain,
        reaching=reaching(cfg, c_init) if gain_check else None,
        band=band(cfg, c0, closure.sigma_gain or 0.0, actuator_gains(p)[0]) if gain_check else None,
        verification=None if verify_seconds is None else verify(cfg, verify_seconds),
    )
