"""The sampled loop at the control period: ZOH plant, law held, controller states by forward Euler, testbed speeds."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_core.analysis.linear import LinearLaw, equivalent_control_gain


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (Ad, Bd) of x_dot = A x + B tau at period ``dt`` (s)."""
    n = A.shape[0]
    m = B.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = A
    big[:n, n:] = B
    e = expm_small(big * dt)
    return e[:n, :n], e[:n, n:]


def expm_small(M: np.ndarray) -> np.ndarray:
    """exp(M) by scaling and squaring with an 18-term Taylor series (to rounding for these
    few-state loops; scipy's expm costs ~20 ms a call on a loaded machine)."""
    norm = float(np.abs(M).sum(axis=0).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    X = M / 2.0**squarings
    term = np.eye(M.shape[0])
    out = term.copy()
    for k in range(1, 19):
        term = term @ X / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


@dataclass(frozen=True)
class SensorModel:
    """The testbed's linear part: speeds by backward difference over dt, then the first-order
    filter of gain ``a`` = dt / (velocity_tau + dt) (1: raw difference). Noise and
    quantisation are left out (they do not enter a linearisation)."""

    a: float


def sensor_model(cfg: Mapping[str, Any]) -> SensorModel | None:
    """None for ideal sensors, else the testbed's differentiation and filter."""
    if cfg["sensors.mode"] == "ideal":
        return None
    dt = float(cfg["sim.dt"])
    return SensorModel(a=dt / (float(cfg["sensors.velocity_tau"]) + dt))


def sampled_loop(
    A: np.ndarray, B: np.ndarray, law: LinearLaw, dt: float, sensors: SensorModel | None = None
) -> np.ndarray:
    """One control period of the sampled loop: ZOH plant, law held, controller states by forward Euler.

    Ideal sensors: state [x, xc] with x = [theta1, theta1_dot, theta2_dot]. Testbed sensors:
    state [x, p1, e2, v1, v2, xc] with p1 the previous measured theta1, e2 = theta2_k -
    theta2_{k-1} and v the previous speed estimates, as ``sim_core.model.sensors.measure`` keeps
    them (the wheel angle itself drops out). With ``law.sigma_row`` set, the discrete equivalent control tau_k = -(c Ad m_k)/(c Bd)
    (sigma_{k+1} = 0 with ideal sensors: one pole at z = 0, the others the sampled zero dynamics)."""
    Ad, Bd = zoh(A, B, dt)
    n = law.Lc.shape[0]
    km = law.Km if law.sigma_row is None else equivalent_control_gain(Ad, Bd, law.sigma_row)
    if sensors is None:
        top = np.hstack([Ad - Bd @ (km + law.Kt), -Bd @ law.Kc])
        bottom = np.hstack([dt * law.Lm, np.eye(n) + dt * law.Lc])
        return np.vstack([top, bottom])
    # the wheel angle's increment over one period, theta2_{k+1} - theta2_k, from the 4-state ZOH
    idx = [0, 1, 3]
    A4 = np.zeros((4, 4))
    A4[np.ix_(idx, idx)] = A
    A4[2, 3] = 1.0
    B4 = np.zeros((4, 1))
    B4[idx, :] = B
    Ad4, Bd4 = zoh(A4, B4, dt)
    N = 7 + n
    a = sensors.a
    # the measurement m_k = [theta1, v1_new, v2_new] as rows over the state
    M = np.zeros((3, N))
    M[0, 0] = 1.0
    M[1, 0], M[1, 3], M[1, 5] = a / dt, -a / dt, 1.0 - a
    M[2, 4], M[2, 6] = a / dt, 1.0 - a
    X = np.zeros((3, N))  # the true [theta1, theta1_dot, theta2_dot]
    X[0:3, 0:3] = np.eye(3)
    C = np.zeros((n, N))
    C[:, 7:] = np.eye(n)
    tau = -km @ M - law.Kt @ X - law.Kc @ C  # 1 x N
    F = np.zeros((N, N))
    F[0:3, 0:3] = Ad
    F[0:3, :] += Bd @ tau
    F[3, 0] = 1.0  # p1 <- theta1_k
    F[4, 0:3] = Ad4[2, idx]  # e2 <- theta2_{k+1} - theta2_k
    F[4, :] += Bd4[2, 0] * tau[0]
    F[5, :] = M[1]  # v1 <- the new estimate
    F[6, :] = M[2]
    F[7:, :] = C + dt * (law.Lm @ M + law.Lc @ C)
    return F
