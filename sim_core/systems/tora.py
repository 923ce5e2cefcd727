"""The TORA (Bupp, Bernstein and Coppola's RTAC benchmark) as a Class-I system module.

Coordinates: q1 = x, the cart's position (m, unactuated, the spring's extension); q2 =
theta, the rotor's angle (rad, actuated); tau the rotor torque (N m). The proof mass m sits
at x + e sin(theta) along the cart's motion and e cos(theta) across it; the table is
horizontal (no gravity). With Mm = M + m (kg) and me = m e (kg m)::

    [[Mm, me cos q2], [me cos q2, I + me e]] q_ddot + [k q1 - me sin(q2) q2_dot^2, 0] = [0, tau]

Lemma 1: Theta = I + m e^2 - (me cos q2)^2/Mm, Upsilon = -(me cos q2/Mm)(k q1 - me sin(q2) q2_dot^2).
Normal form (4)-(5), strict-feedback since m11 = Mm is constant: z1 = x + eps sin(theta)
(eps = me/Mm, m), z2 = p = Mm x_dot + me cos(theta) theta_dot (kg m/s)::

    z1_dot = z2/Mm,  z2_dot = -k z1 + k eps sin(xi1),  xi1_dot = xi2,  xi2_dot = u

The rotor angle xi1 is the core's virtual input; design: theta_d = -arctan(c p),
theta_d_dot = c k x/(1 + c^2 p^2) (p_dot = -k x), sigma on q2 (31), sigma_dot = Psi - alpha1 u.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numba import njit

from sim_core.systems.base import ClassISystem, Coordinate, Vector, parameter, rk4_advance

BUPP = "Bupp, Bernstein and Coppola, Int. J. Robust Nonlinear Control 8 (1998), the RTAC benchmark"


@dataclass(frozen=True)
class ToraParams:
    """The RTAC's parameters (Bupp et al.) and optional viscous friction (off)."""

    M: float = parameter(1.3608, "kg", "cart mass", BUPP)
    m: float = parameter(0.096, "kg", "proof (rotor) mass", BUPP)
    e: float = parameter(0.0592, "m", "eccentricity of the proof mass from the rotor axis", BUPP)
    I: float = parameter(0.0002175, "kg m^2", "rotor inertia about its centre of mass", BUPP)
    k: float = parameter(186.3, "N/m", "spring stiffness", BUPP)
    b_cart: float = parameter(0.0, "N s/m", "viscous friction on the cart (not in the benchmark)", "assumption: off")
    b_rotor: float = parameter(
        0.0, "N m s/rad", "viscous friction on the rotor (not in the benchmark)", "assumption: off"
    )

    @property
    def eps(self) -> float:
        """eps = m e/(M + m), the coupling of the normal form, m."""
        return self.m * self.e / (self.M + self.m)


@dataclass(frozen=True)
class ToraDesign:
    """theta_d = -arctan(c p) with c in s/(kg m), sigma (31) on the rotor angle with alpha1 (s)."""

    alpha1: float = field(default=0.02, metadata={"unit": "s"})
    c: float = field(default=10.0, metadata={"unit": "s/(kg m)"})


P_MM = 0  # M + m, kg
P_ME = 1  # m e, kg m
P_J = 2  # I + m e^2, kg m^2
P_K = 3  # k, N/m
P_B1 = 4  # cart friction, N s/m
P_B2 = 5  # rotor friction, N m s/rad
N_P = 6


def pack(params: ToraParams) -> Vector:
    """The compiled functions' parameter vector."""
    me = params.m * params.e
    return np.array([params.M + params.m, me, params.I + me * params.e, params.k, params.b_cart, params.b_rotor])


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def accelerations(p: Any, q1: float, q1d: float, q2: float, q2d: float, tau: float, f1: float) -> tuple[float, float]:
    """(x_ddot m/s^2, theta_ddot rad/s^2) of the TORA, tau in N m, f1 an external force on the cart (N)."""
    c = p[P_ME] * math.cos(q2)
    r1 = p[P_ME] * math.sin(q2) * q2d * q2d - p[P_K] * q1 - p[P_B1] * q1d + f1
    r2 = tau - p[P_B2] * q2d
    inv_det = 1.0 / (p[P_MM] * p[P_J] - c * c)
    return (p[P_J] * r1 - c * r2) * inv_det, (p[P_MM] * r2 - c * r1) * inv_det


@njit(cache=True, nogil=True, error_model="numpy")
def rk4_interval(p: Any, x: Any, dt: float, n_sub: int, tau: float, f1: float) -> None:
    """Advance ``x`` = [x, x_dot, theta, theta_dot] in place over ``dt`` s by ``n_sub`` RK4 steps."""
    rk4_advance(accelerations, p, x, dt, n_sub, tau, f1)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def sigma_of(pm: Any, dv: Any, q1: float, q1d: float, q2: float, q2d: float) -> float:
    """sigma (31), rad, from the state and the model vector ``pm``; ``dv`` = [., alpha1 (s), c (s/(kg m))]:
    theta_d = -arctan(c p), theta_d_dot = c k x/(1 + c^2 p^2)."""
    c = dv[2]
    mom = pm[P_MM] * q1d + pm[P_ME] * math.cos(q2) * q2d
    th_d_dot = c * pm[P_K] * q1 / (1.0 + (c * mom) ** 2)
    return (-math.atan(c * mom) - q2) + dv[1] * (th_d_dot - q2d)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def torque_of(pm: Any, q1: float, q1d: float, q2: float, q2d: float, u: float) -> float:
    """tau = Theta u + Upsilon of Lemma 1 (N m) with the model vector ``pm``; u = theta_ddot in rad/s^2."""
    c = pm[P_ME] * math.cos(q2)
    theta = pm[P_J] - c * c / pm[P_MM]
    return theta * u - (c / pm[P_MM]) * (pm[P_K] * q1 - pm[P_ME] * math.sin(q2) * q2d * q2d)


class Tora(ClassISystem):
    """The TORA with the paper's design carried over: the rotor angle as virtual input."""

    name: ClassVar[str] = "tora"
    description: ClassVar[str] = "translational oscillator with rotational actuator (Bupp et al.'s RTAC)"
    coordinates: ClassVar[tuple[Coordinate, Coordinate]] = (
        Coordinate("x", "m", "cart position, the spring's extension (unactuated)"),
        Coordinate("theta", "rad", "rotor angle; the proof mass at x + e sin(theta) (actuated)"),
    )
    triangular: ClassVar[bool] = True
    tracked: ClassVar[int] = 1
    params_type: ClassVar[type] = ToraParams
    design_type: ClassVar[type] = ToraDesign
    compiled_accelerations = staticmethod(accelerations)
    compiled_rk4 = staticmethod(rk4_interval)
    pack_params = staticmethod(pack)
    compiled_sigma = staticmethod(sigma_of)
    compiled_torque = staticmethod(torque_of)

    def inertia(self, q: Vector) -> Vector:
        """[[M + m, m e cos q2], [m e cos q2, I + m e^2]] (kg, kg m, kg m^2)."""
        pp = self.params
        c = pp.m * pp.e * math.cos(q[1])
        return np.array([[pp.M + pp.m, c], [c, pp.I + pp.m * pp.e**2]])

    def potential(self, q: Vector) -> float:
        """V = k x^2/2, J."""
        return 0.5 * self.params.k * q[0] ** 2

    def gravity(self, q: Vector) -> Vector:
        """dV/dq = [k x, 0] (the spring; no gravity on the horizontal table), N."""
        return np.array([self.params.k * q[0], 0.0])

    def coriolis(self, q: Vector, qd: Vector) -> Vector:
        """[-m e sin(q2) q2_dot^2, 0], N."""
        return np.array([-self.params.m * self.params.e * math.sin(q[1]) * qd[1] ** 2, 0.0])

    def theta(self, q: Vector) -> float:
        """Theta = I + m e^2 - (m e cos q2)^2/(M + m), kg m^2."""
        pp = self.params
        return pp.I + pp.m * pp.e**2 - (pp.m * pp.e * math.cos(q[1])) ** 2 / (pp.M + pp.m)

    def upsilon(self, q: Vector, qd: Vector) -> float:
        """Upsilon = -(m e cos q2/(M + m))(k x - m e sin(q2) q2_dot^2), N m."""
        pp = self.params
        me = pp.m * pp.e
        return -(me * math.cos(q[1]) / (pp.M + pp.m)) * (pp.k * q[0] - me * math.sin(q[1]) * qd[1] ** 2)

    def gamma(self, q2: float) -> float:
        """gamma = eps sin(q2), m."""
        return self.params.eps * math.sin(q2)

    def desired(self, q: Vector, qd: Vector) -> tuple[float, float]:
        """theta_d = -arctan(c p) (rad) and theta_d_dot = c k x/(1 + c^2 p^2) (rad/s), p_dot = -k x."""
        c = self.design.c
        p = self.momentum(q, qd)
        return -math.atan(c * p), c * self.params.k * q[0] / (1.0 + (c * p) ** 2)

    def zero_dynamics_coefficients(self, d_me: float = 0.0) -> tuple[float, float, float, float]:
        """(a3, a2, a1, a0) of the linearised zero dynamics on sigma = 0, sum a_i s^i = 0.

        ``d_me`` = (m e)_plant - (m e)_model (kg m), the controller's model otherwise exact:
        a3 = Mm (alpha1 - c d_me), a2 = Mm + c k alpha1 me, a1 = k (c me + alpha1 - c d_me),
        a0 = k with the plant's Mm, me. Hurwitz iff c d_me < alpha1 (docs/systems.md)."""
        pp, dz = self.params, self.design
        mm, me, d = pp.M + pp.m, pp.m * pp.e, dz.alpha1 - dz.c * d_me
        return mm * d, mm + dz.c * pp.k * dz.alpha1 * me, pp.k * (dz.c * me + d), pp.k

    def zero_dynamics_poles(self) -> tuple[complex, ...]:
        """Poles of the linearised zero dynamics on sigma = 0 with the exact model, 1/s:
        -1/alpha1 and the roots of Mm s^2 + c k m e s + k (the damped core)."""
        return tuple(complex(r) for r in np.roots(self.zero_dynamics_coefficients()))

    def me_margin(self) -> float:
        """The largest (m e)_plant - (m e)_model the design tolerates, alpha1/c (kg m)."""
        return self.design.alpha1 / self.design.c
