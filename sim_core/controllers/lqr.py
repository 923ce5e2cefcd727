"""``lqr``: a linear baseline, discrete LQR on the model linearised about the upright.

State x = [theta1, theta1_dot, theta2_dot] (the wheel angle does not enter the dynamics),
input tau. From (22) linearised at theta1 = 0:

    theta1_ddot = (m0 g theta1 - tau) / I,   theta2_ddot = tau / i2 - theta1_ddot

discretised by zero-order hold at the control period, gains from scipy's discrete
algebraic Riccati equation with Q = diag(q_theta1, q_theta1_dot, q_wheel), R = r. The law
is tau = -K x on the measured state; no change of control is used.

On the TORA and the Acrobot (``system.name``) the state is all four [q1, q1_dot, q2, q2_dot],
(A, B) the system's linearisation at the upright (sim_core/systems/linear.py) and Q =
diag(q_theta1, q_theta1_dot, q_theta2, q_wheel): the weights on q1, q1_dot, q2, q2_dot.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg
from numba import njit

from sim_core.config.schema import ConfigError, fspec
from sim_core.config.systems import systems
from sim_core.controllers.base import ControllerInfo
from sim_core.engine import layout as Lo
from sim_core.model.plant import PlantParams
from sim_core.systems import linear

G_K_THETA1 = 0  # K's entry on theta1, N m/rad
G_K_THETA1_DOT = 1  # on theta1_dot, N m s/rad
G_K_WHEEL = 2  # on theta2_dot, N m s/rad
G_K_THETA2 = 3  # on theta2 (q2), N m/rad: 0 on the IWIP (its wheel angle is cyclic)

SPECS = (
    fspec("controller.lqr.q_theta1", 100.0, "weight on theta1^2", "1/rad^2", "Q11", 0.0, 1e9, log_scale=True),
    fspec("controller.lqr.q_theta1_dot", 1.0, "weight on theta1_dot^2", "s^2/rad^2", "Q22", 0.0, 1e9, log_scale=True),
    fspec("controller.lqr.q_wheel", 1e-3, "weight on theta2_dot^2", "s^2/rad^2", "Q33", 0.0, 1e9, log_scale=True),
    fspec(
        "controller.lqr.q_theta2",
        1.0,
        "weight on q2^2 (the TORA and the Acrobot; the IWIP's wheel angle is not weighted)",
        "1/rad^2",
        "Q_q2",
        0.0,
        1e9,
        log_scale=True,
    ),
    fspec("controller.lqr.r", 1.0, "weight on tau^2", "1/(N m)^2", "R", 1e-12, 1e9, log_scale=True),
)


def linearised(model: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the continuous linearisation about the upright."""
    a = model.m0 * model.g / model.I
    A = np.array([[0.0, 1.0, 0.0], [a, 0.0, 0.0], [-a, 0.0, 0.0]])
    B = np.array([[0.0], [-1.0 / model.I], [1.0 / model.I + 1.0 / model.i2]])
    return A, B


def lqr_gain(model: PlantParams, dt: float, q: tuple[float, float, float], r: float) -> np.ndarray:
    """Discrete LQR gain K (1x3) for the ZOH discretisation at ``dt``."""
    return discrete_lqr(*linearised(model), dt, q, r)


def discrete_lqr(A: np.ndarray, B: np.ndarray, dt: float, q: tuple[float, ...], r: float) -> np.ndarray:
    """Discrete LQR gain K (1 x n) of the ZOH discretisation of (A, B) at ``dt`` s, Q = diag(q), R = r."""
    from scipy.signal import cont2discrete  # imported here: it costs ~0.5 s at start-up

    n = A.shape[0]
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(n), np.zeros((n, 1))), dt, method="zoh")
    Q = np.diag(q)
    R = np.array([[r]])
    P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    return K.reshape(n)


@njit(cache=True, nogil=True, error_model="numpy")
def output(p: Any, c: Any, m: Any, d: Any) -> float:
    """tau_cmd = -K x at t_k."""
    g = Lo.P_C0
    tau = -(
        p[g + G_K_THETA1] * m[0] + p[g + G_K_THETA1_DOT] * m[1] + p[g + G_K_WHEEL] * m[3] + p[g + G_K_THETA2] * m[2]
    )
    d[Lo.D_SIGMA] = np.nan
    d[Lo.D_TH1D] = 0.0
    d[Lo.D_U] = np.nan
    d[Lo.D_K1] = np.nan
    d[Lo.D_K2] = np.nan
    d[Lo.D_W] = np.nan
    return tau


@njit(cache=True, nogil=True, error_model="numpy")
def update(p: Any, c: Any, d: Any, sat: float, dt: float) -> None:
    """No internal states to advance (the kernel's loop calls every law's update)."""


def _pack(cfg: dict[str, Any], model: PlantParams, dt: float) -> tuple[list[float], float, float]:
    k = "controller.lqr."
    q = (cfg[k + "q_theta1"], cfg[k + "q_theta1_dot"], cfg[k + "q_wheel"])
    try:
        if cfg["system.name"] != "iwip":
            _, system_model = systems(cfg)
            q4 = (q[0], q[1], cfg[k + "q_theta2"], q[2])
            K4 = discrete_lqr(*linear.linearise(system_model), dt, q4, cfg[k + "r"])
            return [float(K4[0]), float(K4[1]), float(K4[3]), float(K4[2])], 0.0, 0.0
        K = lqr_gain(model, dt, q, cfg[k + "r"])
    except (np.linalg.LinAlgError, ValueError) as exc:
        zero = [name for name, v in zip(("q_theta1", "q_theta1_dot", "q_wheel"), q, strict=True) if v == 0.0]
        key = k + (zero[-1] if zero else "r")
        raise ConfigError(key, f"the Riccati equation has no stabilising solution with these weights ({exc})") from None
    return [float(v) for v in K], 0.0, 0.0


INFO = ControllerInfo(
    name="lqr",
    id=5,
    title="LQR (linear baseline)",
    description="Discrete LQR on the linearisation about the upright, tau = -K [theta1, theta1_dot, theta2_dot].",
    specs=SPECS,
    pack=_pack,
    initial_state=lambda cfg: np.zeros(Lo.N_C),
    uses_pfl=False,
)
