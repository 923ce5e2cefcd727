"""``stw``: the standard super-twisting algorithm, (6)-(7), on sigma of (31).

    u = -k1 |sigma|^(1/2) sign(sigma) + w,   w_dot = -k2 sign(sigma)     (6)-(7)
    tau = Theta u + Upsilon                                                (Lemma 1)

The integral term follows the paper's (7)/(30), ``w_dot = -k2 sign(sigma)`` (some
implementations use k2/2). ``w`` advances by forward Euler after the output at t_k.
Defaults: scenario 3's gains k1 = 195, k2 = 2.43 (paper, "Scenario 3").
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from sim_core.config.schema import fspec
from sim_core.controllers.base import ControllerInfo
from sim_core.controllers.common import (
    change_of_control,
    pfl_specs,
    resolve_pfl,
    sign,
    sliding_variable,
    twisting_term,
)
from sim_core.engine import layout as Lo
from sim_core.model.plant import PlantParams

G_ALPHA1 = 0
G_K1 = 1
G_K2 = 2
C_W = 0

SPECS = (
    *pfl_specs("stw", alpha1=0.05),
    fspec(
        "controller.stw.k1",
        195.0,
        "proportional gain of (6) (paper, scenario 3: 195)",
        "1/s^2 per sqrt(rad)",
        "k1",
        0.0,
        1e6,
        log_scale=True,
    ),
    fspec(
        "controller.stw.k2",
        2.43,
        "integral gain of (7) (paper, scenario 3: 2.43)",
        "1/s^3",
        "k2",
        0.0,
        1e6,
        log_scale=True,
    ),
)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def integrate(w: float, sigma: float, dt: float, sat_hold: float, k2: float) -> float:
    """w after a forward-Euler step of (7), w_dot = -k2 sign(sigma), over ``dt`` s.

    System-independent (sigma in rad, k2 in 1/s^3): w is held when ``sat_hold`` (the saturation's
    sign, 0 when anti-windup is off) times its step is positive. Used by :func:`update` and by
    ``sim_core.systems.closed_loop``."""
    dw = -k2 * sign(sigma)
    if sat_hold * dw > 0.0:
        return w
    return w + dt * dw


@njit(cache=True, nogil=True, error_model="numpy")
def output(p: Any, c: Any, m: Any, d: Any) -> float:
    """tau_cmd at t_k; fills the diagnostics ``d``."""
    return change_of_control(p, m[0], command(p, c, sliding_variable(p, m, d), d))


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def command(p: Any, c: Any, sigma: float, d: Any) -> float:
    """The law's u (rad/s^2) from sigma (rad); fills the diagnostics ``d`` (every system's)."""
    k1 = p[Lo.P_C0 + G_K1]
    w = c[C_W]
    u = twisting_term(k1, sigma) + w
    d[Lo.D_U] = u
    d[Lo.D_K1] = k1
    d[Lo.D_K2] = p[Lo.P_C0 + G_K2]
    d[Lo.D_W] = w
    return u


@njit(cache=True, nogil=True, error_model="numpy")
def update(p: Any, c: Any, d: Any, sat: float, dt: float) -> None:
    """Forward-Euler step of w (:func:`integrate`), conditioned integration when anti-windup is on."""
    sat_hold = 0.0
    if p[Lo.P_ANTIWINDUP] != 0.0:
        sat_hold = sat
    c[C_W] = integrate(c[C_W], d[Lo.D_SIGMA], dt, sat_hold, p[Lo.P_C0 + G_K2])


def _pack(cfg: dict[str, Any], model: PlantParams, dt: float) -> tuple[list[float], float, float]:
    theta, ups = resolve_pfl(cfg, "stw", model.Theta, model.upsilon_gain)
    return [cfg["controller.stw.alpha1"], cfg["controller.stw.k1"], cfg["controller.stw.k2"]], theta, ups


INFO = ControllerInfo(
    name="stw",
    id=1,
    title="Super-twisting (STW)",
    description="Standard super-twisting (6)-(7) with constant gains on sigma of (31).",
    specs=SPECS,
    pack=_pack,
    initial_state=lambda cfg: np.zeros(Lo.N_C),
)
