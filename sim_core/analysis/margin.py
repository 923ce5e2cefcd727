"""Zero dynamics on sigma = 0 in closed form and the inertia-uncertainty margin (closed form, or LQR by bisection)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_core.analysis.linear import actuator_gains, hurwitz, sorted_complex
from sim_core.controllers import lqr
from sim_core.model.plant import derive_plant, physical_plant, true_plant

DI_PERCENT_RANGE = (-90.0, 1000.0)  # the range of ``uncertainty.dI``


@dataclass(frozen=True)
class ZeroDynamics:
    """Zero dynamics on sigma = 0: a s^2 + b s + c = 0 with (a, b, c) = ``coefficients``."""

    coefficients: tuple[float, float, float]
    eigenvalues: tuple[complex, ...]
    stable: bool


@dataclass(frozen=True)
class Margin:
    """Inertia-uncertainty margin: the loop is stable iff dI < ``dI_max`` (kg m^2).

    ``percent`` is 100 dI_max / I_model; both None when no dI stabilises, or when every
    dI up to the key's range does (``unbounded``). ``key_limit`` states it on the key
    ``uncertainty.dI`` (% of the configured I): an upper bound with ``uncertainty.target``
    = plant, a lower bound with = model (the model's I is then the one scaled)."""

    dI_max: float | None
    percent: float | None
    dI: float
    dI_percent: float
    stable: bool
    method: str
    unbounded: bool = False
    note: str = ""
    key_limit: str = ""


def zero_dynamics(alpha1: float, dI: float, m0_model_g: float, m0_true_g: float) -> ZeroDynamics:
    """Closed form on sigma = 0: (dI - alpha1) s^2 - (1 + alpha1 m0_m g) s - m0_t g = 0.

    ``alpha1`` (s), ``dI`` = I_true - I_model (kg m^2), m0 g in N m."""
    coeffs = (dI - alpha1, -(1.0 + alpha1 * m0_model_g), -m0_true_g)
    roots = np.roots(coeffs) if any(coeffs) else np.array([])
    eig = sorted_complex(roots)
    a, b, c = -coeffs[0], -coeffs[1], -coeffs[2]
    # dI = alpha1 exactly: sigma's relative degree drops (no equivalent control): not stable
    stable = (a > 0 and b > 0 and c > 0) or (a < 0 and b < 0 and c < 0)
    return ZeroDynamics(coeffs, eig, bool(stable))


def zero_dynamics_margin(alpha1: float, dI: float, I_model: float, b: float, c: float) -> Margin:
    """dI < alpha1 when 1 + alpha1 m0_m g > 0 and m0_t g > 0 (closed form)."""
    pct = 100.0 * dI / I_model
    lo = DI_PERCENT_RANGE[0] / 100.0 * I_model
    hi = DI_PERCENT_RANGE[1] / 100.0 * I_model
    if b > 0 and c > 0:
        if alpha1 <= lo:
            return Margin(None, None, dI, pct, False, "closed form", note="alpha1 below the range of uncertainty.dI")
        return Margin(alpha1, 100.0 * alpha1 / I_model, dI, pct, dI < alpha1, "closed form", note="dI < alpha1")
    if b < 0 and c < 0:
        return Margin(
            None, None, dI, pct, dI > alpha1, "closed form", unbounded=alpha1 < hi, note="stable iff dI > alpha1"
        )
    return Margin(None, None, dI, pct, False, "closed form", note="unstable for every dI (m0 g and 1 + alpha1 m0 g)")


def lqr_margin(cfg: Mapping[str, Any], p: np.ndarray, K: np.ndarray, dI: float) -> Margin:
    """Largest dI up to which A(dI) - B(dI) K stays Hurwitz, from dI = 0, by scan and bisection."""
    model = derive_plant(dict(cfg))
    pct = 100.0 * dI / model.I

    def stable(d: float) -> bool:
        A, B = exact_lqr_plant(cfg, p, model.I + d)
        return hurwitz(sorted_complex(np.linalg.eigvals(A - B @ K)))

    method = "scan and bisection of eig(A - B K) over dI"
    if not stable(0.0):
        return Margin(None, None, dI, pct, False, method, note="unstable at dI = 0")
    hi_end = DI_PERCENT_RANGE[1] / 100.0 * model.I
    lo = 0.0
    for d in np.linspace(0.0, hi_end, 401)[1:]:
        if not stable(float(d)):
            hi = float(d)
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if stable(mid):
                    lo = mid
                else:
                    hi = mid
            return Margin(hi, 100.0 * hi / model.I, dI, pct, stable(dI), method)
        lo = float(d)
    return Margin(None, None, dI, pct, stable(dI), method, unbounded=True, note="stable up to dI = 1000 %")


def exact_lqr_plant(cfg: Mapping[str, Any], p: np.ndarray, I_true: float) -> tuple[np.ndarray, np.ndarray]:
    """lqr.linearised of the true plant with inertia ``I_true`` (kg m^2), the wheel friction's
    slope and the actuator (gains read from the kernel's parameter vector ``p``) folded in."""
    plant = true_plant(dict(cfg))
    A, B = lqr.linearised(type(plant)(I=I_true, i2=plant.i2, m0=plant.m0, g=plant.g))
    slope = float(cfg["plant.b_wheel"]) + float(cfg["plant.fc_wheel"]) / float(cfg["plant.fc_speed"])
    a_cmd, a_true, a_meas = actuator_gains(p)
    # ideal sensors: tau_w = a_cmd tau_cmd + (a_true + a_meas - slope) theta2_dot
    A = A + B @ np.array([[0.0, 0.0, a_true + a_meas - slope]])
    return A, B * a_cmd


def key_limit_text(cfg: Mapping[str, Any], dI_max: float | None) -> str:
    """The margin as a bound on the key ``uncertainty.dI`` (% of the configured I)."""
    if dI_max is None:
        return ""
    I_conf = physical_plant(dict(cfg)).I
    if cfg.get("uncertainty.target", "plant") == "model":  # I_true - I_conf (1 + x) < dI_max
        return f"uncertainty.dI > {-100.0 * dI_max / I_conf:.4g} % (uncertainty.target = model)"
    return f"uncertainty.dI < {100.0 * dI_max / I_conf:.4g} % (uncertainty.target = plant)"
