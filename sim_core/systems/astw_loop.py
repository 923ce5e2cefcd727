"""A standalone compiled closed loop: the paper's ASTW (20)-(21), (29)-(30) on any system module's sigma.

Not the lab's kernel: a fixed-step loop of its own (ideal sensors, no actuator limit, zero-order
hold of the torque over each control period ``dt``, ``n_sub`` RK4 substeps), for checking that
the design carried over to each system (docs/systems.md) does what the analysis says. With
v = -k1 |sigma|^(1/2) sign(sigma) + w the ASTW's output, u = sign(Phi) v (rad/s^2): sigma_dot =
Psi + Phi u has Phi > 0 for the IWIP and Phi = -alpha1 < 0 for the TORA and the Acrobot (the
sign flips), and tau = Theta u + Upsilon (Lemma 1) with the controller's model.

Each system module defines its cached ``astw_closed_loop`` by calling :func:`run_astw` with its
own compiled accelerations, sigma and Lemma 1 torque (inlined: numba does not cache a compiled
function passed as an argument from Python).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from sim_core.systems.base import ClassISystem

COLUMNS = ("t", "q1", "q1_dot", "q2", "q2_dot", "tau", "sigma", "k1")  # the log's columns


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

    def vector(self) -> np.ndarray:
        """The compiled loop's gain vector."""
        return np.array([self.k1_0, self.km, self.omega1 * math.sqrt(0.5 * self.gamma1), self.eps, self.eta, self.mu])


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _adapt(g: Any, k1: float, w: float, sigma: float, dt: float) -> tuple[float, float]:
    """Forward-Euler steps of k1 (20), projected onto [km, inf), and of w (30) with k2 = 2 eps k1 (21)."""
    w_new = w - dt * 2.0 * g[3] * k1 * _sign(sigma)
    if k1 > g[1]:
        return max(g[1], k1 + dt * g[2] * _sign(abs(sigma) - g[5])), w_new
    return k1 + dt * g[4], w_new


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def run_astw(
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
    (from index 1); ``g`` = :meth:`ASTWGains.vector`."""
    log = np.empty((n_steps + 1, 8))
    x = x0.copy()
    k1 = g[0]
    w = 0.0
    for i in range(n_steps + 1):
        sigma = sigma_of(p_model, design, x[0], x[1], x[2], x[3])
        u = design[0] * (-k1 * math.sqrt(abs(sigma)) * _sign(sigma) + w)
        tau = torque_of(p_model, x[0], x[1], x[2], x[3], u)
        log[i, 0] = i * dt
        log[i, 1:5] = x
        log[i, 5] = tau
        log[i, 6] = sigma
        log[i, 7] = k1
        if i == n_steps:
            break
        rk4(p_plant, x, dt, n_sub, tau)
        k1, w = _adapt(g, k1, w, sigma, dt)
    return log


def simulate(
    plant: ClassISystem,
    x0: tuple[float, float, float, float],
    duration: float,
    *,
    model: ClassISystem | None = None,
    gains: ASTWGains | None = None,
    dt: float = 1e-3,
    n_sub: int = 1,
) -> np.ndarray:
    """The closed loop's log (rows: COLUMNS) over ``duration`` s. ``model`` is the controller's
    (same class, its params and design; default: ``plant`` itself)."""
    model = model or plant
    sign = 1.0 if model.sigma_input_gain(model.upright()[[0, 2]]) > 0 else -1.0
    design = np.array([sign, *model.design_vector()])
    return np.asarray(
        type(plant).compiled_astw(
            plant.packed(),
            model.packed(),
            design,
            (gains or ASTWGains()).vector(),
            np.array(x0, dtype=float),
            dt,
            n_sub,
            round(duration / dt),
        )
    )
