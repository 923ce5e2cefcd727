"""``smc``: first-order sliding mode with an adaptive switching gain, sign replaced by tanh.

The paper compares against Hfaiedh and Abdelkrim (2022), whose exact law was not available
to us. We build it from that paper's published description ("the switching gain was
dynamically estimated using adaptive laws ... approximation of the signum function using a
hyperbolic tangent") on the same sliding variable (31) and change of control:

    u = -K(t) tanh(sigma / phi)
    K_dot = gamma_s |sigma|   if |sigma| > mu, else 0     (Huang et al., 2008, with a dead zone)
    K <= K_max

K advances by forward Euler after the output. Defaults are assumptions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from sim_core.config.schema import fspec
from sim_core.controllers.base import ControllerInfo
from sim_core.controllers.common import change_of_control, pfl_specs, resolve_pfl, sliding_variable
from sim_core.engine import layout as Lo
from sim_core.model.plant import PlantParams

G_ALPHA1 = 0
G_GAMMA = 1
G_PHI = 2
G_MU = 3
G_KMAX = 4
C_K = 1

SPECS = (
    *pfl_specs("smc", alpha1=0.05),
    fspec(
        "controller.smc.k1_0",
        200.0,
        "initial switching gain K(0) (assumption)",
        "1/s^2",
        "K(0)",
        0.0,
        1e7,
        log_scale=True,
        live=False,
    ),
    fspec(
        "controller.smc.gamma",
        2000.0,
        "adaptation rate of K (assumption)",
        "1/s^3 per rad",
        "γs",
        0.0,
        1e8,
        log_scale=True,
    ),
    fspec(
        "controller.smc.phi",
        0.01,
        "width of tanh(sigma/phi) replacing sign (assumption)",
        "rad",
        "φ",
        1e-9,
        10.0,
        log_scale=True,
    ),
    fspec("controller.smc.mu", 1e-3, "dead zone of the adaptation (assumption)", "rad", "μ", 0.0, 10.0, log_scale=True),
    fspec("controller.smc.k_max", 1e5, "upper bound of K", "1/s^2", "K_max", 0.0, 1e9, log_scale=True),
)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def law(k: float, sigma: float, phi: float) -> float:
    """u = -K tanh(sigma/phi), rad/s^2 (sigma and phi in rad)."""
    return -k * math.tanh(sigma / phi)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def adapt(k: float, sigma: float, dt: float, frozen: float, gamma: float, mu: float, k_max: float) -> float:
    """K after a forward-Euler step of K_dot = gamma_s |sigma| outside the dead zone mu, K <= K_max.

    System-independent (sigma and mu in rad): ``frozen`` != 0 holds K (anti-windup while
    saturated). Used by :func:`update` and by ``sim_core.systems.closed_loop``."""
    s = abs(sigma)
    if s <= mu:
        return k
    if frozen != 0.0:
        return k
    return min(k + dt * gamma * s, k_max)


@njit(cache=True, nogil=True, error_model="numpy")
def output(p: Any, c: Any, m: Any, d: Any) -> float:
    """tau_cmd at t_k; fills the diagnostics ``d``."""
    return change_of_control(p, m[0], command(p, c, sliding_variable(p, m, d), d))


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def command(p: Any, c: Any, sigma: float, d: Any) -> float:
    """The law's u (rad/s^2) from sigma (rad); fills the diagnostics ``d`` (every system's)."""
    k = c[C_K]
    u = law(k, sigma, p[Lo.P_C0 + G_PHI])
    d[Lo.D_U] = u
    d[Lo.D_K1] = k
    d[Lo.D_K2] = math.nan
    d[Lo.D_W] = math.nan
    return u


@njit(cache=True, nogil=True, error_model="numpy")
def update(p: Any, c: Any, d: Any, sat: float, dt: float) -> None:
    """Forward-Euler step of K (:func:`adapt`); frozen while saturated if anti-windup is on."""
    g = Lo.P_C0
    frozen = 0.0
    if p[Lo.P_ANTIWINDUP] != 0.0 and sat != 0.0:
        frozen = 1.0
    c[C_K] = adapt(c[C_K], d[Lo.D_SIGMA], dt, frozen, p[g + G_GAMMA], p[g + G_MU], p[g + G_KMAX])


def _pack(cfg: dict[str, Any], model: PlantParams, dt: float) -> tuple[list[float], float, float]:
    theta, ups = resolve_pfl(cfg, "smc", model.Theta, model.upsilon_gain)
    k = "controller.smc."
    return [cfg[k + "alpha1"], cfg[k + "gamma"], cfg[k + "phi"], cfg[k + "mu"], cfg[k + "k_max"]], theta, ups


def _initial_state(cfg: dict[str, Any]) -> np.ndarray:
    c = np.zeros(Lo.N_C)
    c[C_K] = cfg["controller.smc.k1_0"]
    return c


INFO = ControllerInfo(
    name="smc",
    id=3,
    title="First-order SMC, adaptive gain",
    description="u = -K tanh(sigma/phi) with K_dot = gamma_s |sigma| outside a dead zone, on sigma of (31).",
    specs=SPECS,
    pack=_pack,
    initial_state=_initial_state,
)
