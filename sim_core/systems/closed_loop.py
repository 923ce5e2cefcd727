"""A standalone compiled closed loop: the lab's sliding-mode laws (ASTW, STW, SMC) on any system's sigma.

Not the lab's kernel: a fixed-step loop of its own (ideal sensors, zero-order hold of the torque
over each control period ``dt``, ``n_sub`` RK4 substeps, an optional torque limit), for checking
that the design carried over to each system (docs/systems.md) does what the analysis says. The
laws are the controllers' own compiled pieces (``sim_core.controllers.astw.adapt``,
``stw.integrate``, ``smc.law``/``smc.adapt``, ``common.twisting_term``): one source of truth.
With v the law's output, u = sign(Phi) v (rad/s^2): sigma_dot = Psi + Phi u has Phi > 0 for the
IWIP and Phi = -alpha1 < 0 for the TORA and the Acrobot (the sign flips), and
tau = Theta u + Upsilon (Lemma 1) with the controller's model, clipped to +/- tau_max. An
optional matched disturbance, scenario 3's D(q1, t) times a gain (N m, D's z2 read as q1 in
q1's unit), is added to the actuator's torque, evaluated at the period's start and held.

Each system's cached loop is defined here by calling :func:`run_law` with the system module's
compiled accelerations, sigma and Lemma 1 torque (inlined: numba does not cache a compiled
function passed as an argument from Python); the system modules import nothing of the
controllers, so the lab's kernel can read them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from sim_core.controllers import astw, smc, stw
from sim_core.controllers.common import twisting_term
from sim_core.model.disturbances import scenario3_shape
from sim_core.systems import acrobot, iwip, tora
from sim_core.systems.base import ClassISystem

COLUMNS = ("t", "q1", "q1_dot", "q2", "q2_dot", "tau", "sigma", "k1")  # k1: the law's (adapted) gain
LAW_STW = stw.INFO.id  # the laws' ids are the lab's controller ids
LAW_ASTW = astw.INFO.id
LAW_SMC = smc.INFO.id
# the gain vector: law id, tau_max (N m), initial gain, the disturbance's gain (N m), then the law's gains
V_LAW, V_TAU_MAX, V_K0, V_D_GAIN, V_OFF = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class ASTWGains:
    """The ASTW's constants of (20)-(21): k1_dot = omega1 sqrt(gamma1/2) sign(|sigma| - mu) above km,
    eta at km; k2 = 2 eps k1. Defaults: the paper's scenario 1 (k1(0) = 50, omega1 = 105, gamma1 = 57,
    eps = 0.01, eta = 0.1, km = 0.1, mu = 1e-4). With sigma in rad and u in rad/s^2, k1 is in
    rad^(1/2)/s^2 and mu in rad."""

    k1_0: float = 50.0
    km: float = 0.1
    omega1: float = 105.0
    gamma1: float = 57.0
    eps: float = 1e-2
    eta: float = 0.1
    mu: float = 1e-4

    def vector(self, tau_max: float = math.inf, d_gain: float = 0.0) -> np.ndarray:
        """The compiled loop's gain vector (``astw``'s layout from ``V_OFF``, projection on)."""
        g = np.zeros(V_OFF + 8)
        g[[V_LAW, V_TAU_MAX, V_K0]] = LAW_ASTW, tau_max, self.k1_0
        g[V_D_GAIN] = d_gain
        law = {
            astw.G_OMEGA1: self.omega1,
            astw.G_GAMMA1: self.gamma1,
            astw.G_EPS: self.eps,
            astw.G_ETA: self.eta,
            astw.G_KM: self.km,
            astw.G_MU: self.mu,
            astw.G_PROJ: 1.0,
        }
        for i, value in law.items():
            g[V_OFF + i] = value
        return g


@dataclass(frozen=True)
class STWGains:
    """The STW's constant gains of (6)-(7). Defaults: the paper's scenario 3 (k1 = 195, k2 = 2.43)."""

    k1: float = 195.0
    k2: float = 2.43

    def vector(self, tau_max: float = math.inf, d_gain: float = 0.0) -> np.ndarray:
        """The compiled loop's gain vector (``stw``'s layout from ``V_OFF``)."""
        g = np.zeros(V_OFF + 3)
        g[[V_LAW, V_TAU_MAX, V_K0]] = LAW_STW, tau_max, self.k1
        g[V_D_GAIN] = d_gain
        g[V_OFF + stw.G_K1], g[V_OFF + stw.G_K2] = self.k1, self.k2
        return g


@dataclass(frozen=True)
class SMCGains:
    """The first-order SMC's constants: u = -K tanh(sigma/phi), K_dot = gamma |sigma| above mu, K <= k_max.
    Defaults: the lab's ``smc`` controller's (assumptions, sim_core/controllers/smc.py)."""

    k1_0: float = 200.0
    gamma: float = 2000.0
    phi: float = 0.01
    mu: float = 1e-3
    k_max: float = 1e5

    def vector(self, tau_max: float = math.inf, d_gain: float = 0.0) -> np.ndarray:
        """The compiled loop's gain vector (``smc``'s layout from ``V_OFF``)."""
        g = np.zeros(V_OFF + 5)
        g[[V_LAW, V_TAU_MAX, V_K0]] = LAW_SMC, tau_max, self.k1_0
        g[V_D_GAIN] = d_gain
        law = {smc.G_GAMMA: self.gamma, smc.G_PHI: self.phi, smc.G_MU: self.mu, smc.G_KMAX: self.k_max}
        for i, value in law.items():
            g[V_OFF + i] = value
        return g


Gains = ASTWGains | STWGains | SMCGains


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def run_law(
    rk4: Any,
    sigma_of: Any,
    torque_of: Any,
    p_plant: Any,
    p_model: Any,
    design: Any,
    g: Any,
    x0: Any,
    dt: float,
    n_sub: int,
    n_steps: int,
) -> Any:
    """``n_steps`` control periods from ``x0``; one log row (COLUMNS) per period start.

    ``design`` = [sign(Phi), the design's constants...] as the module's ``sigma_of`` reads them
    (from index 1); ``g`` = a gains' ``vector()``. tau in the log is the applied (clipped) torque."""
    log = np.empty((n_steps + 1, 8))
    x = x0.copy()
    law = int(g[V_LAW])
    tau_max = g[V_TAU_MAX]
    k = g[V_K0]
    w = 0.0
    for i in range(n_steps + 1):
        sigma = sigma_of(p_model, design, x[0], x[1], x[2], x[3])
        if law == LAW_SMC:
            v = smc.law(k, sigma, g[V_OFF + smc.G_PHI])
        else:
            v = twisting_term(k, sigma) + w
        tau = min(tau_max, max(-tau_max, torque_of(p_model, x[0], x[1], x[2], x[3], design[0] * v)))
        log[i, 0] = i * dt
        log[i, 1:5] = x
        log[i, 5] = tau
        log[i, 6] = sigma
        log[i, 7] = k
        if i == n_steps:
            break
        rk4(p_plant, x, dt, n_sub, tau + g[V_D_GAIN] * scenario3_shape(i * dt, x[0]), 0.0)
        if law == LAW_ASTW:
            k, w = astw.adapt(
                k,
                w,
                sigma,
                dt,
                0.0,
                g[V_OFF + astw.G_OMEGA1],
                g[V_OFF + astw.G_GAMMA1],
                g[V_OFF + astw.G_EPS],
                g[V_OFF + astw.G_ETA],
                g[V_OFF + astw.G_KM],
                g[V_OFF + astw.G_MU],
                g[V_OFF + astw.G_PROJ],
            )
        elif law == LAW_STW:
            w = stw.integrate(w, sigma, dt, 0.0, g[V_OFF + stw.G_K2])
        else:
            k = smc.adapt(k, sigma, dt, 0.0, g[V_OFF + smc.G_GAMMA], g[V_OFF + smc.G_MU], g[V_OFF + smc.G_KMAX])
    return log


@njit(cache=True, nogil=True, error_model="numpy")
def _iwip_loop(p_plant: Any, p_model: Any, design: Any, g: Any, x0: Any, dt: float, n_sub: int, n_steps: int) -> Any:
    """:func:`run_law` on the IWIP (the lab's kernel is the real one)."""
    return run_law(
        iwip.rk4_interval, iwip.sigma_of, iwip.torque_of, p_plant, p_model, design, g, x0, dt, n_sub, n_steps
    )


@njit(cache=True, nogil=True, error_model="numpy")
def _tora_loop(p_plant: Any, p_model: Any, design: Any, g: Any, x0: Any, dt: float, n_sub: int, n_steps: int) -> Any:
    """:func:`run_law` on the TORA."""
    return run_law(
        tora.rk4_interval, tora.sigma_of, tora.torque_of, p_plant, p_model, design, g, x0, dt, n_sub, n_steps
    )


@njit(cache=True, nogil=True, error_model="numpy")
def _acrobot_loop(p_plant: Any, p_model: Any, design: Any, g: Any, x0: Any, dt: float, n_sub: int, n_steps: int) -> Any:
    """:func:`run_law` on the Acrobot."""
    return run_law(
        acrobot.rk4_interval, acrobot.sigma_of, acrobot.torque_of, p_plant, p_model, design, g, x0, dt, n_sub, n_steps
    )


_LOOPS = {"iwip": _iwip_loop, "tora": _tora_loop, "acrobot": _acrobot_loop}


def simulate(
    plant: ClassISystem,
    x0: tuple[float, float, float, float],
    duration: float,
    *,
    model: ClassISystem | None = None,
    gains: Gains | None = None,
    tau_max: float = math.inf,
    d_gain: float = 0.0,
    dt: float = 1e-3,
    n_sub: int = 1,
) -> np.ndarray:
    """The closed loop's log (rows: COLUMNS) over ``duration`` s. ``model`` is the controller's
    (same class, its params and design; default: ``plant`` itself); ``gains`` picks the law
    (default: the ASTW's scenario 1); ``tau_max`` (N m) limits the actuator's torque; ``d_gain``
    (N m) scales scenario 3's disturbance (0: none)."""
    if not tau_max > 0.0:
        raise ValueError(f"tau_max: must be > 0 N m, got {tau_max}")
    model = model or plant
    sign = 1.0 if model.sigma_input_gain(model.upright()[[0, 2]]) > 0 else -1.0
    design = np.array([sign, *model.design_vector()])
    return np.asarray(
        _LOOPS[plant.name](
            plant.packed(),
            model.packed(),
            design,
            (gains or ASTWGains()).vector(tau_max, d_gain),
            np.array(x0, dtype=float),
            dt,
            n_sub,
            round(duration / dt),
        )
    )
