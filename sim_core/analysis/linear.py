"""Linearisation about the upright from the kernel's own compiled functions: plant (22), sigma (31), actuator, laws."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_core.config.values import pack
from sim_core.controllers import CONTROLLERS, rise, smc
from sim_core.controllers.common import sliding_variable
from sim_core.engine import layout as Lo
from sim_core.engine.kernel import _controller_output, _controller_update
from sim_core.model.actuator import actuate
from sim_core.model.plant import accelerations

STATE_NAMES = ("theta1", "theta1_dot", "theta2_dot")
_H = 1e-7  # central-difference step (rad, rad/s)


def sorted_complex(values: np.ndarray) -> tuple[complex, ...]:
    """Eigenvalues as Python complex numbers, by real then imaginary part."""
    return tuple(complex(z) for z in sorted(np.asarray(values, dtype=complex), key=lambda z: (z.real, z.imag)))


def hurwitz(values: tuple[complex, ...]) -> bool:
    """Every value strictly in the left half-plane."""
    return all(z.real < 0.0 for z in values)


def upright_params(cfg: Mapping[str, Any]) -> np.ndarray:
    """The kernel's parameter vector with external disturbances (push, D, constant torque) off."""
    p = pack(cfg)
    p[Lo.P_PUSH_T] = math.inf
    p[Lo.P_D_ON] = 0.0
    p[Lo.P_EXT_TORQUE] = 0.0
    p[Lo.P_PERTURB_F] = 0.0
    return p


def _rhs(p: np.ndarray, x: np.ndarray, tau: float) -> np.ndarray:
    """d/dt [theta1, theta1_dot, theta2_dot] of the true plant (22) under torque ``tau``."""
    th1dd, th2dd = accelerations(p, 0.0, float(x[0]), float(x[1]), float(x[2]), float(tau), True)
    return np.array([x[1], th1dd, th2dd])


def plant_linearisation(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A 3x3, B 3x1) of the true plant about the upright, central differences of the kernel's (22)."""
    A = np.zeros((3, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = _H
        A[:, j] = (_rhs(p, e, 0.0) - _rhs(p, -e, 0.0)) / (2 * _H)
    B = ((_rhs(p, np.zeros(3), _H) - _rhs(p, np.zeros(3), -_H)) / (2 * _H)).reshape(3, 1)
    return A, B


def _measurement(x: np.ndarray) -> np.ndarray:
    return np.array([x[0], x[1], 0.0, x[2]])


def sigma_gradient(p: np.ndarray) -> np.ndarray:
    """d sigma / dx (1x3, per unit of x) of the kernel's sigma (31), the controller's model."""
    d = np.zeros(Lo.N_D)
    grad = np.zeros(3)
    for j in range(3):
        e = np.zeros(3)
        e[j] = _H
        grad[j] = (sliding_variable(p, _measurement(e), d) - sliding_variable(p, _measurement(-e), d)) / (2 * _H)
    return grad.reshape(1, 3)


def equivalent_control_gain(A: np.ndarray, B: np.ndarray, c: np.ndarray) -> np.ndarray:
    """K_eq (1x3) with tau = -K_eq x making c (A x + B tau) = 0 (continuous or one ZOH step)."""
    return (c @ A) / float((c @ B)[0, 0])


def actuator_gains(p: np.ndarray) -> tuple[float, float, float]:
    """(d tau/d tau_cmd, d tau/d theta2_dot true, d tau/d theta2_dot measured) of the kernel's actuator."""
    h = _H
    a_cmd = (actuate(p, h, 0.0, 0.0)[0] - actuate(p, -h, 0.0, 0.0)[0]) / (2 * h)
    a_true = (actuate(p, 0.0, h, 0.0)[0] - actuate(p, 0.0, -h, 0.0)[0]) / (2 * h)
    a_meas = (actuate(p, 0.0, 0.0, h)[0] - actuate(p, 0.0, 0.0, -h)[0]) / (2 * h)
    return float(a_cmd), float(a_true), float(a_meas)


@dataclass(frozen=True)
class LinearLaw:
    """tau = -Km m - Kt x - Kc xc, xc_dot = Lm m + Lc xc, about the upright.

    m: the measured [theta1, theta1_dot, theta2_dot], x: the true ones (the motor's back-EMF
    acts on the true wheel speed), xc: the controller's own linearised states."""

    Km: np.ndarray  # 1x3
    Kt: np.ndarray  # 1x3
    Kc: np.ndarray  # 1xn
    Lm: np.ndarray  # nx3
    Lc: np.ndarray  # nxn
    text: str
    sigma_row: np.ndarray | None = None  # c = d sigma/dx: sampled, the discrete equivalent control

    @property
    def Kx(self) -> np.ndarray:
        """The gain on the state when the sensors are ideal (m = x)."""
        return self.Km + self.Kt


def _upright_controller_state(name: str, c0: np.ndarray) -> np.ndarray:
    c = np.array(c0, dtype=np.float64)
    if name == "rise":  # at the upright with the run started and sigma(0) = 0
        c[rise.C_NU] = 0.0
        c[rise.C_SIGMA0] = 0.0
        c[rise.C_STARTED] = 1.0
    return c


def linear_law(cfg: Mapping[str, Any], p: np.ndarray, c0: np.ndarray, keq: np.ndarray) -> LinearLaw:
    """The law linearised about the upright (see the module's docstring for each controller)."""
    name = cfg["controller.name"]
    zeros3 = np.zeros((1, 3))
    if name in ("stw", "astw"):
        text = "equivalent control; sampled: the held torque that returns sigma to 0 at the next sample"
        return LinearLaw(
            keq, zeros3, np.zeros((1, 0)), np.zeros((0, 3)), np.zeros((0, 0)), text, sigma_row=sigma_gradient(p)
        )
    cid = float(CONTROLLERS[name].id)
    c = _upright_controller_state(name, c0)
    states = (rise.C_NU,) if name == "rise" else ()
    h = _H
    if name == "smc":
        h = min(_H, 1e-4 * float(cfg["controller.smc.phi"]))
    d = np.zeros(Lo.N_D)

    def out(x: np.ndarray, cc: np.ndarray) -> float:
        return float(_controller_output(cid, p, cc.copy(), _measurement(x), d))

    a_cmd, a_true, a_meas = actuator_gains(p)
    dtau_dm = np.zeros(3)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        dtau_dm[j] = (out(e, c) - out(-e, c)) / (2 * h)
    n = len(states)
    dtau_dc = np.zeros(n)
    for i, slot in enumerate(states):
        e = np.zeros(Lo.N_C)
        e[slot] = h
        dtau_dc[i] = (out(np.zeros(3), c + e) - out(np.zeros(3), c - e)) / (2 * h)
    Km = -(a_cmd * dtau_dm + np.array([0.0, 0.0, a_meas])).reshape(1, 3)
    Kt = -np.array([[0.0, 0.0, a_true]])
    Kc = -(a_cmd * dtau_dc).reshape(1, n)
    Lm = np.zeros((n, 3))
    Lc = np.zeros((n, n))
    if name == "rise":
        # nu_dot of the kernel's update with the discontinuous beta sign(sigma) term dropped
        q = p.copy()
        q[Lo.P_C0 + rise.G_BETA] = 0.0
        dt = float(p[Lo.P_DT])

        def nu_dot(sigma: float, nu: float) -> float:
            cc = c.copy()
            cc[rise.C_NU] = nu
            dd = np.zeros(Lo.N_D)
            dd[Lo.D_SIGMA] = sigma
            _controller_update(cid, q, cc, dd, 0.0, dt)
            return float((cc[rise.C_NU] - nu) / dt)

        dnu_dsigma = (nu_dot(h, 0.0) - nu_dot(-h, 0.0)) / (2 * h)
        Lm = dnu_dsigma * sigma_gradient(p)
        Lc = np.array([[(nu_dot(0.0, h) - nu_dot(0.0, -h)) / (2 * h)]])
        text = "u = -(ks + 1) sigma - nu, nu_dot = (ks + 1) alpha2 sigma (beta sign(sigma) dropped)"
    elif name == "smc":
        text = f"u = -(K/phi) sigma at K = {c[smc.C_K]:.6g}"
    elif name == "lqr":
        text = "tau = -K x (discrete LQR gain)"
    else:
        text = "tau_cmd = 0"
    return LinearLaw(Km, Kt, Kc, Lm, Lc, text)


def closed_loop(A: np.ndarray, B: np.ndarray, law: LinearLaw) -> np.ndarray:
    """Continuous closed loop of the plant (A, B) and the linear law with ideal sensors, state [x, xc]."""
    top = np.hstack([A - B @ law.Kx, -B @ law.Kc])
    bottom = np.hstack([law.Lm, law.Lc])
    return np.vstack([top, bottom])
