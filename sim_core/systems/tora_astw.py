"""A standalone compiled closed loop: the paper's ASTW (20)-(21), (29)-(30) balancing the TORA.

Not the lab's kernel: a fixed-step loop of its own (ideal sensors, no actuator limit, zero-order
hold of the torque over each control period ``dt``, ``n_sub`` RK4 substeps), for checking that
the design carried over to the TORA (docs/systems.md) does what the analysis says. The sigma of
the TORA has sigma_dot = Psi - alpha1 u (the sign flips against the IWIP's), so the ASTW's
output v = -k1 |sigma|^(1/2) sign(sigma) + w drives u = -v (rad/s^2), and tau = Theta u +
Upsilon (Lemma 1) with the controller's model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from sim_core.systems.tora import ToraDesign, ToraParams, pack, rk4_interval, sigma_and_reference, torque_for_u

# columns of the log
COLUMNS = ("t", "q1", "q1_dot", "q2", "q2_dot", "tau", "sigma", "k1")


@dataclass(frozen=True)
class ASTWGains:
    """The ASTW's constants of (20)-(21): k1_dot = omega1 sqrt(gamma1/2) sign(|sigma| - mu) above km, eta at km; k2 = 2 eps k1.

    k1 in rad^(1/2)/s^2 (u = q2_ddot in rad/s^2, sigma in rad), omega1 sqrt(gamma1/2) in its
    unit per second, eta likewise, mu in rad."""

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


@njit(cache=True, nogil=True, error_model="numpy")
def _adapt(g: Any, k1: float, w: float, sigma: float, dt: float) -> tuple[float, float]:
    """Forward-Euler steps of k1 (20), projected onto [km, inf), and of w (30) with k2 = 2 eps k1 (21)."""
    s = 1.0 if sigma > 0.0 else (-1.0 if sigma < 0.0 else 0.0)
    w_new = w - dt * 2.0 * g[3] * k1 * s
    if k1 > g[1]:
        grow = 1.0 if abs(sigma) > g[5] else (-1.0 if abs(sigma) < g[5] else 0.0)
        return max(g[1], k1 + dt * g[2] * grow), w_new
    return k1 + dt * g[4], w_new


@njit(cache=True, nogil=True, error_model="numpy")
def closed_loop(
    p_plant: Any, p_model: Any, alpha1: float, c: float, g: Any, x0: Any, dt: float, n_sub: int, n_steps: int
) -> Any:
    """``n_steps`` control periods from ``x0`` = [x, x_dot, theta, theta_dot]; one log row (COLUMNS) per period start."""
    log = np.empty((n_steps + 1, 8))
    x = x0.copy()
    k1 = g[0]
    w = 0.0
    for i in range(n_steps + 1):
        sigma, _ = sigma_and_reference(p_model, alpha1, c, x[0], x[1], x[2], x[3])
        v = -k1 * math.sqrt(abs(sigma)) * (1.0 if sigma > 0.0 else (-1.0 if sigma < 0.0 else 0.0)) + w
        tau = torque_for_u(p_model, x[0], x[2], x[3], -v)
        log[i, 0] = i * dt
        log[i, 1:5] = x
        log[i, 5] = tau
        log[i, 6] = sigma
        log[i, 7] = k1
        if i == n_steps:
            break
        rk4_interval(p_plant, x, dt, n_sub, tau)
        k1, w = _adapt(g, k1, w, sigma, dt)
    return log


def simulate(
    x0: tuple[float, float, float, float],
    duration: float,
    *,
    dt: float = 1e-3,
    n_sub: int = 1,
    plant: ToraParams | None = None,
    model: ToraParams | None = None,
    design: ToraDesign | None = None,
    gains: ASTWGains | None = None,
) -> np.ndarray:
    """The closed loop's log (rows: COLUMNS) over ``duration`` s; ``model`` (the controller's) defaults to ``plant``."""
    plant = plant or ToraParams()
    design = design or ToraDesign()
    n_steps = round(duration / dt)
    return np.asarray(
        closed_loop(
            pack(plant),
            pack(model or plant),
            design.alpha1,
            design.c,
            (gains or ASTWGains()).vector(),
            np.array(x0, dtype=float),
            dt,
            n_sub,
            n_steps,
        )
    )
