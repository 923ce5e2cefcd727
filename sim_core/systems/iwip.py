"""The inertia wheel inverted pendulum (IWIP) of the paper, (22)-(31), as a Class-I system module.

Coordinates: q1 = theta1, the pendulum's angle from the upright (rad, unactuated); q2 =
theta2, the wheel's angle relative to the body (rad, actuated); tau the motor torque on the
wheel (N m). The numbers are exactly today's plant's (``sim_core.model.plant``, its
defaults): I = m l^2 + M L1^2 + i1, i2 = M (r_o^2 + r_i^2)/2, m0 = m l + M L1. (22)::

    [[I + i2, i2], [i2, i2]] q_ddot - [m0 g sin(q1), 0] = [0, tau - friction]

Lemma 1: Theta = i2 I/(I + i2), Upsilon = i2 m0 g sin(q1)/(I + i2). The paper's reduced
strict-feedback form (23)-(25) (q2 is cyclic): z1 = (I + i2) q1_dot + i2 q2_dot,
z2 = q1, z3 = q2_dot with z1_dot = m0 g sin(z2), z2_dot = (z1 - i2 z3)/(I + i2), z3_dot = u.
Design (26)-(27), (31): theta1d = -arctan(c z1) (the paper: c = 1), sigma on q1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numba import njit

from sim_core.model.plant import PLANT_SPECS, physical_plant
from sim_core.systems.base import ClassISystem, Coordinate, Vector, parameter, rk4_advance

_TODAY = physical_plant({spec.key: spec.default for spec in PLANT_SPECS})
_FRICTION = {spec.key: spec.default for spec in PLANT_SPECS}
SOURCE = "sim_core/model/plant.py defaults (the paper does not publish them; Remark 7's Theta = 0.0092)"


@dataclass(frozen=True)
class IWIPParams:
    """The IWIP's lumped parameters of (22) (today's plant's numbers) and its wheel friction."""

    I: float = parameter(_TODAY.I, "kg m^2", "pendulum inertia about the pivot, m l^2 + M L1^2 + i1", SOURCE)
    i2: float = parameter(_TODAY.i2, "kg m^2", "wheel inertia about its axis", SOURCE)
    m0: float = parameter(_TODAY.m0, "kg m", "m0 = m l + M L1", SOURCE)
    g: float = parameter(_TODAY.g, "m/s^2", "gravity", SOURCE)
    b_wheel: float = parameter(_FRICTION["plant.b_wheel"], "N m s/rad", "viscous wheel friction", SOURCE)
    fc_wheel: float = parameter(_FRICTION["plant.fc_wheel"], "N m", "Coulomb wheel friction", SOURCE)
    fc_speed: float = parameter(_FRICTION["plant.fc_speed"], "rad/s", "speed scale of the Coulomb tanh", SOURCE)


@dataclass(frozen=True)
class IWIPDesign:
    """The paper's design: theta1d = -arctan(c z1) (26), sigma (31) with alpha1 (s)."""

    alpha1: float = 0.05  # s, the lab's ASTW default
    c: float = 1.0  # s/(kg m^2), 1 in the paper's (26)


# compiled parameter vector
P_M0G = 0  # m0 g, N m
P_INV_I = 1  # 1/I, 1/(kg m^2)
P_INV_I2 = 2  # 1/i2, 1/(kg m^2)
P_B = 3  # viscous wheel friction, N m s/rad
P_FC = 4  # Coulomb wheel friction, N m
P_VC = 5  # its tanh speed scale, rad/s
N_P = 6


def pack(params: IWIPParams) -> Vector:
    """The compiled functions' parameter vector, computed as the lab's kernel vector is."""
    p = np.zeros(N_P)
    p[P_M0G] = params.m0 * params.g
    p[P_INV_I] = 1.0 / params.I
    p[P_INV_I2] = 1.0 / params.i2
    p[P_B], p[P_FC], p[P_VC] = params.b_wheel, params.fc_wheel, params.fc_speed
    return p


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def accelerations(p: Any, q1: float, q1d: float, q2: float, q2d: float, tau: float, f1: float) -> tuple[float, float]:
    """(q1_ddot, q2_ddot) of (22) in rad/s^2 with the wheel's friction, tau in N m, f1 an external torque on the pendulum (N m)."""
    f = p[P_B] * q2d
    if p[P_FC] != 0.0:
        f += p[P_FC] * math.tanh(q2d / p[P_VC])
    tau_w = tau - f
    q1dd = (p[P_M0G] * math.sin(q1) + f1 - tau_w) * p[P_INV_I]
    return q1dd, tau_w * p[P_INV_I2] - q1dd


@njit(cache=True, nogil=True, error_model="numpy")
def rk4_interval(p: Any, x: Any, dt: float, n_sub: int, tau: float, f1: float) -> None:
    """Advance ``x`` = [q1, q1_dot, q2, q2_dot] in place over ``dt`` s by ``n_sub`` RK4 steps."""
    rk4_advance(accelerations, p, x, dt, n_sub, tau, f1)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def sigma_of(pm: Any, dv: Any, q1: float, q1d: float, q2: float, q2d: float) -> float:
    """sigma (31), rad, with the model vector ``pm``; ``dv`` = [., alpha1 (s), c (s/(kg m^2))]:
    theta1d = -arctan(c z1) (26), theta1d_dot (27)."""
    i2 = 1.0 / pm[P_INV_I2]
    z1 = (1.0 / pm[P_INV_I] + i2) * q1d + i2 * q2d
    c = dv[2]
    th1d_dot = -c * pm[P_M0G] * math.sin(q1) / (1.0 + (c * z1) ** 2)
    return (-math.atan(c * z1) - q1) + dv[1] * (th1d_dot - q1d)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def torque_of(pm: Any, q1: float, q1d: float, q2: float, q2d: float, u: float) -> float:
    """tau = Theta u + Upsilon of Lemma 1 (N m): Theta = i2 I/(I + i2), Upsilon = i2 m0 g sin(q1)/(I + i2)."""
    inertia, i2 = 1.0 / pm[P_INV_I], 1.0 / pm[P_INV_I2]
    return (i2 * inertia * u + i2 * pm[P_M0G] * math.sin(q1)) / (inertia + i2)


class IWIP(ClassISystem):
    """The IWIP (22) with the paper's design (26)-(31)."""

    name: ClassVar[str] = "iwip"
    description: ClassVar[str] = "inertia wheel inverted pendulum (the paper's plant (22))"
    coordinates: ClassVar[tuple[Coordinate, Coordinate]] = (
        Coordinate("theta1", "rad", "pendulum angle from the upright (unactuated)"),
        Coordinate("theta2", "rad", "wheel angle relative to the body (actuated)"),
    )
    triangular: ClassVar[bool] = True
    tracked: ClassVar[int] = 0
    params_type: ClassVar[type] = IWIPParams
    design_type: ClassVar[type] = IWIPDesign
    compiled_accelerations = staticmethod(accelerations)
    compiled_rk4 = staticmethod(rk4_interval)
    pack_params = staticmethod(pack)
    compiled_sigma = staticmethod(sigma_of)
    compiled_torque = staticmethod(torque_of)

    def inertia(self, q: Vector) -> Vector:
        """[[I + i2, i2], [i2, i2]], kg m^2."""
        pp = self.params
        return np.array([[pp.I + pp.i2, pp.i2], [pp.i2, pp.i2]])

    def potential(self, q: Vector) -> float:
        """V = m0 g cos(q1), J."""
        return self.params.m0 * self.params.g * math.cos(q[0])

    def gravity(self, q: Vector) -> Vector:
        """dV/dq = [-m0 g sin(q1), 0], N m."""
        return np.array([-self.params.m0 * self.params.g * math.sin(q[0]), 0.0])

    def coriolis(self, q: Vector, qd: Vector) -> Vector:
        """None: M is constant."""
        return np.zeros(2)

    def theta(self, q: Vector) -> float:
        """Theta = i2 I/(I + i2), kg m^2 (Remark 7: 0.0092)."""
        pp = self.params
        return pp.i2 * pp.I / (pp.I + pp.i2)

    def upsilon(self, q: Vector, qd: Vector) -> float:
        """Upsilon = i2 m0 g sin(q1)/(I + i2), N m."""
        pp = self.params
        return pp.i2 * pp.m0 * pp.g * math.sin(q[0]) / (pp.I + pp.i2)

    def gamma(self, q2: float) -> float:
        """gamma = i2 q2/(I + i2), rad."""
        return self.params.i2 * q2 / (self.params.I + self.params.i2)

    def strict_feedback(self, q: Vector, qd: Vector) -> Vector:
        """(z1, z2, z3) of (23)-(25): momentum (kg m^2/s), q1 (rad), q2_dot (rad/s)."""
        return np.array([self.momentum(q, qd), q[0], qd[1]])

    def strict_feedback_rhs(self, z: Vector, u: float) -> Vector:
        """(23)-(25): (m0 g sin z2, (z1 - i2 z3)/(I + i2), u)."""
        pp = self.params
        return np.array([pp.m0 * pp.g * math.sin(z[1]), (z[0] - pp.i2 * z[2]) / (pp.I + pp.i2), u])

    def desired(self, q: Vector, qd: Vector) -> tuple[float, float]:
        """theta1d = -arctan(c z1) (26) and theta1d_dot = -c m0 g sin(q1)/(1 + c^2 z1^2) (27), rad, rad/s."""
        c = self.design.c
        z1 = self.momentum(q, qd)
        return -math.atan(c * z1), -c * self.params.m0 * self.params.g * math.sin(q[0]) / (1.0 + (c * z1) ** 2)

    def zero_dynamics_poles(self) -> tuple[complex, ...]:
        """Poles of the linearised zero dynamics on sigma = 0 (exact model): 0, -1/alpha1, -c m0 g (1/s).

        On sigma = 0, e = theta1 - theta1d obeys e + alpha1 e_dot = 0 and, on e = 0,
        z1_dot = -m0 g c z1/sqrt(1 + c^2 z1^2) (28); the wheel angle q2 is cyclic (the pole at 0)."""
        return 0j, complex(-1.0 / self.design.alpha1), complex(-self.design.c * self.params.m0 * self.params.g)
