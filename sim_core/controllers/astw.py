"""``astw``: the paper's adaptive super-twisting controller, (20), (21), (29)-(31).

    u = -k1(t) |sigma|^(1/2) sign(sigma) + w,   w_dot = -k2(t) sign(sigma)   (29)-(30)
    k1_dot = omega1 sqrt(gamma1/2) sign(|sigma| - mu)   if k1 > km           (20)
           = eta                                        if k1 <= km
    k2 = 2 eps k1                                                           (21)
    tau = Theta u + Upsilon                                                 (Lemma 1)

Discretisation: w and k1 advance by forward Euler after the output at t_k. With
``projection`` on (default) the Euler step of k1 is projected so that k1 never falls below
km: ``k1[k+1] = max(km, k1[k] + dt k1_dot)`` whenever k1[k] > km. Without it (the plain
Euler option), one decrement ``dt omega1 sqrt(gamma1/2)`` can carry k1 below zero at a
coarse sample period, giving the loop a negative gain.
Defaults: scenario 1, case 1 (paper, Fig. 3): omega1 = 105, gamma1 = 57, eps = 1e-2,
mu = 1e-4, eta = 0.1, km = 0.1, k1(0) = 50; alpha1 is not given for the simulations
(assumption).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from sim_core.config.schema import ParamSpec, fspec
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
G_OMEGA1 = 1
G_GAMMA1 = 2
G_EPS = 3
G_ETA = 4
G_KM = 5
G_MU = 6
G_PROJ = 7
C_W = 0
C_K1 = 1

SPECS = (
    *pfl_specs("astw", alpha1=0.05),
    fspec(
        "controller.astw.k1_0",
        50.0,
        "initial gain k1(0) > km (paper: 50)",
        "1/s^2 per sqrt(rad)",
        "k1(0)",
        0.0,
        1e6,
        log_scale=True,
        tuning_steps=(2,),
        live=False,
    ),
    fspec(
        "controller.astw.km",
        0.1,
        "lower bound keeping the gains positive (paper, scenario 1: 0.1)",
        "1/s^2 per sqrt(rad)",
        "km",
        0.0,
        1e6,
        log_scale=True,
        tuning_steps=(2, 8),
    ),
    fspec(
        "controller.astw.omega1",
        105.0,
        "adaptation rate of k1 (paper, scenario 1: 105)",
        "1/s^3",
        "ω1",
        0.0,
        1e6,
        log_scale=True,
        tuning_steps=(3, 5),
    ),
    fspec(
        "controller.astw.gamma1",
        57.0,
        "adaptation shape of k1 (paper, scenario 1: 57)",
        "1",
        "γ1",
        0.0,
        1e6,
        log_scale=True,
        tuning_steps=(3, 6),
    ),
    fspec(
        "controller.astw.eps",
        1e-2,
        "k2 = 2 eps k1 (paper, scenario 1: 1e-2)",
        "1/s",
        "ε",
        0.0,
        1e3,
        log_scale=True,
        tuning_steps=(3, 7),
    ),
    fspec(
        "controller.astw.eta",
        0.1,
        "growth rate of k1 at km (paper, scenario 1: 0.1)",
        "1/s^3",
        "η",
        0.0,
        1e6,
        log_scale=True,
        tuning_steps=(3, 7),
    ),
    fspec(
        "controller.astw.mu",
        1e-4,
        "boundary layer of the real sliding mode (paper, scenario 1: 1e-4)",
        "rad",
        "μ",
        0.0,
        1e3,
        log_scale=True,
    ),
    ParamSpec("controller.astw.projection", "bool", True, "project k1's Euler step onto k1 >= km (off: plain Euler)"),
)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def adapt(
    k1: float,
    w: float,
    sigma: float,
    dt: float,
    sat_hold: float,
    omega1: float,
    gamma1: float,
    eps: float,
    eta: float,
    km: float,
    mu: float,
    projection: float,
) -> tuple[float, float]:
    """The law's state advanced over ``dt`` s: (k1, w) after forward-Euler steps of w (30) and k1 (20).

    System-independent (sigma in rad, the gains as in the module's docstring): k1 is projected
    onto [km, inf) when ``projection`` != 0; w is held when ``sat_hold`` (the saturation's sign,
    0 when anti-windup is off) times its step is positive. Used by :func:`update` and by
    ``sim_core.systems.closed_loop``."""
    dw = -2.0 * eps * k1 * sign(sigma)
    w_new = w
    if not sat_hold * dw > 0.0:
        w_new = w + dt * dw
    if k1 > km:
        k1_dot = omega1 * math.sqrt(0.5 * gamma1) * sign(abs(sigma) - mu)
        k1_new = k1 + dt * k1_dot
        if projection != 0.0 and k1_new < km:
            k1_new = km
    else:
        k1_new = k1 + dt * eta
    return k1_new, w_new


@njit(cache=True, nogil=True, error_model="numpy")
def output(p: Any, c: Any, m: Any, d: Any) -> float:
    """tau_cmd at t_k; fills the diagnostics ``d``."""
    return change_of_control(p, m[0], command(p, c, sliding_variable(p, m, d), d))


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def command(p: Any, c: Any, sigma: float, d: Any) -> float:
    """The law's u (rad/s^2) from sigma (rad); fills the diagnostics ``d`` (every system's)."""
    k1 = c[C_K1]
    w = c[C_W]
    u = twisting_term(k1, sigma) + w
    d[Lo.D_U] = u
    d[Lo.D_K1] = k1
    d[Lo.D_K2] = 2.0 * p[Lo.P_C0 + G_EPS] * k1
    d[Lo.D_W] = w
    return u


@njit(cache=True, nogil=True, error_model="numpy")
def update(p: Any, c: Any, d: Any, sat: float, dt: float) -> None:
    """Forward-Euler steps of w (30) and k1 (20), k1 projected onto [km, inf): :func:`adapt`."""
    g = Lo.P_C0
    sat_hold = 0.0
    if p[Lo.P_ANTIWINDUP] != 0.0:
        sat_hold = sat
    k1, w = adapt(
        c[C_K1],
        c[C_W],
        d[Lo.D_SIGMA],
        dt,
        sat_hold,
        p[g + G_OMEGA1],
        p[g + G_GAMMA1],
        p[g + G_EPS],
        p[g + G_ETA],
        p[g + G_KM],
        p[g + G_MU],
        p[g + G_PROJ],
    )
    c[C_K1] = k1
    c[C_W] = w


def _pack(cfg: dict[str, Any], model: PlantParams, dt: float) -> tuple[list[float], float, float]:
    theta, ups = resolve_pfl(cfg, "astw", model.Theta, model.upsilon_gain)
    k = "controller.astw."
    gains = [
        cfg[k + "alpha1"],
        cfg[k + "omega1"],
        cfg[k + "gamma1"],
        cfg[k + "eps"],
        cfg[k + "eta"],
        cfg[k + "km"],
        cfg[k + "mu"],
        1.0 if cfg[k + "projection"] else 0.0,
    ]
    return gains, theta, ups


def _initial_state(cfg: dict[str, Any]) -> np.ndarray:
    c = np.zeros(Lo.N_C)
    c[C_K1] = cfg["controller.astw.k1_0"]
    return c


INFO = ControllerInfo(
    name="astw",
    id=2,
    title="Adaptive super-twisting (ASTW, the paper's)",
    description="Super-twisting with k1 adapted by (20) and k2 = 2 eps k1 (21) on sigma of (31).",
    specs=SPECS,
    pack=_pack,
    initial_state=_initial_state,
)
