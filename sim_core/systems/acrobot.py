"""Spong's Acrobot as a Class-I system module: angles from the upright, torque at the elbow.

Coordinates: q1, the first link's angle from the upright (rad, unactuated, at the base);
q2, the second link's angle relative to the first (rad, actuated, at the elbow); tau the
elbow torque (N m). Link i has mass mi, length li, centre of mass lci from its joint and
inertia Ii about it (Spong, 1995). With a = m1 lc1^2 + m2 (l1^2 + lc2^2) + I1 + I2,
b = 2 m2 l1 lc2, d = m2 lc2^2 + I2::

    M(q) = [[a + b cos q2, d + b/2 cos q2], [d + b/2 cos q2, d]]
    V(q) = g ((m1 lc1 + m2 l1) cos q1 + m2 lc2 cos(q1 + q2))

m11 depends on q2: the normal form (5) is *not triangular* (z1_dot = z2/m11(xi1) depends
on the virtual input xi1 = q2), so backstepping and the paper's design give local results
only. gamma(q2) = q2/2 + (d - a/2) int_0^q2 ds/(a + b cos s) in closed form (a > b). Design:
xi1_d = arctan(k_z z1 + k_p z2) stabilises the linearised core (a saddle with xi1 = 0) when
k_z > G/(-B) and k_p > 0 (docs/systems.md); sigma on q2 (31), sigma_dot = Psi - alpha1 u.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numba import njit

from sim_core.systems.base import ClassISystem, Coordinate, Vector, parameter, rk4_advance

SPONG = "Spong, The swing up control problem for the Acrobot, IEEE Control Systems 15 (1995)"


@dataclass(frozen=True)
class AcrobotParams:
    """Spong's Acrobot parameters and optional viscous joint friction (off)."""

    m1: float = parameter(1.0, "kg", "first link's mass", SPONG)
    m2: float = parameter(1.0, "kg", "second link's mass", SPONG)
    l1: float = parameter(1.0, "m", "first link's length", SPONG)
    l2: float = parameter(2.0, "m", "second link's length (drawing only)", SPONG)
    lc1: float = parameter(0.5, "m", "base joint to the first link's centre of mass", SPONG)
    lc2: float = parameter(1.0, "m", "elbow to the second link's centre of mass", SPONG)
    I1: float = parameter(0.083, "kg m^2", "first link's inertia about its centre of mass", SPONG)
    I2: float = parameter(0.33, "kg m^2", "second link's inertia about its centre of mass", SPONG)
    g: float = parameter(9.81, "m/s^2", "gravity", SPONG)
    b1: float = parameter(0.0, "N m s/rad", "viscous friction at the base joint", "assumption: off")
    b2: float = parameter(0.0, "N m s/rad", "viscous friction at the elbow", "assumption: off")

    def inertia_terms(self) -> tuple[float, float, float]:
        """(a, b, d) of M(q) = [[a + b cos q2, d + b/2 cos q2], [., d]], kg m^2."""
        a = self.m1 * self.lc1**2 + self.m2 * (self.l1**2 + self.lc2**2) + self.I1 + self.I2
        return a, 2.0 * self.m2 * self.l1 * self.lc2, self.m2 * self.lc2**2 + self.I2

    def gravity_terms(self) -> tuple[float, float]:
        """(g (m1 lc1 + m2 l1), g m2 lc2), N m."""
        return self.g * (self.m1 * self.lc1 + self.m2 * self.l1), self.g * self.m2 * self.lc2


@dataclass(frozen=True)
class AcrobotDesign:
    """xi1_d = arctan(k_z z1 + k_p z2): k_z (1), k_p (s/(kg m^2)); sigma (31) with alpha1 (s)."""

    alpha1: float = field(default=0.05, metadata={"unit": "s"})
    k_z: float = field(default=20.0, metadata={"unit": "1"})
    k_p: float = field(default=2.0, metadata={"unit": "s/(kg m^2)"})


P_A = 0
P_B = 1
P_D = 2
P_G1 = 3  # g (m1 lc1 + m2 l1), N m
P_G2 = 4  # g m2 lc2, N m
P_B1 = 5
P_B2 = 6
N_P = 7


def pack(params: AcrobotParams) -> Vector:
    """The compiled functions' parameter vector."""
    return np.array([*params.inertia_terms(), *params.gravity_terms(), params.b1, params.b2])


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def accelerations(p: Any, q1: float, q1d: float, q2: float, q2d: float, tau: float, f1: float) -> tuple[float, float]:
    """(q1_ddot, q2_ddot) of the Acrobot in rad/s^2, tau in N m, f1 an external torque on the base joint (N m)."""
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    s12 = s1 * c2 + c1 * s2  # sin(q1 + q2) from the two pairs (two sin/cos pairs, not four calls)
    hb = 0.5 * p[P_B] * s2  # m2 l1 lc2 sin q2
    m11 = p[P_A] + p[P_B] * c2
    m12 = p[P_D] + 0.5 * p[P_B] * c2
    r1 = hb * (2.0 * q1d * q2d + q2d * q2d) + p[P_G1] * s1 + p[P_G2] * s12 - p[P_B1] * q1d + f1
    r2 = tau - hb * q1d * q1d + p[P_G2] * s12 - p[P_B2] * q2d
    inv_det = 1.0 / (m11 * p[P_D] - m12 * m12)
    return (p[P_D] * r1 - m12 * r2) * inv_det, (m11 * r2 - m12 * r1) * inv_det


@njit(cache=True, nogil=True, error_model="numpy")
def rk4_interval(p: Any, x: Any, dt: float, n_sub: int, tau: float, f1: float) -> None:
    """Advance ``x`` = [q1, q1_dot, q2, q2_dot] in place over ``dt`` s by ``n_sub`` RK4 steps."""
    rk4_advance(accelerations, p, x, dt, n_sub, tau, f1)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def gamma_of(p: Any, q2: float) -> float:
    """gamma(q2) of (4) in closed form, rad (see :meth:`Acrobot.gamma`)."""
    a, b, d = p[P_A], p[P_B], p[P_D]
    root = math.sqrt(a * a - b * b)
    turns = math.floor(q2 / (2.0 * math.pi) + 0.5)
    wrapped = q2 - 2.0 * math.pi * turns
    f = 2.0 / root * math.atan(math.sqrt((a - b) / (a + b)) * math.tan(0.5 * wrapped)) + 2.0 * math.pi * turns / root
    return 0.5 * q2 + (d - 0.5 * a) * f


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def sigma_of(pm: Any, dv: Any, q1: float, q1d: float, q2: float, q2d: float) -> float:
    """sigma (31), rad, with the model vector ``pm``; ``dv`` = [., alpha1 (s), k_z, k_p (s/(kg m^2))]:
    xi1_d = arctan(k_z z1 + k_p z2), xi1_d_dot from (5)."""
    c2 = math.cos(q2)
    m11 = pm[P_A] + pm[P_B] * c2
    z2 = m11 * q1d + (pm[P_D] + 0.5 * pm[P_B] * c2) * q2d
    s = dv[2] * (q1 + gamma_of(pm, q2)) + dv[3] * z2
    z2_dot = pm[P_G1] * math.sin(q1) + pm[P_G2] * math.sin(q1 + q2)
    xi_d_dot = (dv[2] * z2 / m11 + dv[3] * z2_dot) / (1.0 + s * s)
    return (math.atan(s) - q2) + dv[1] * (xi_d_dot - q2d)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def torque_of(pm: Any, q1: float, q1d: float, q2: float, q2d: float, u: float) -> float:
    """tau = Theta u + Upsilon of Lemma 1 (N m) with the model vector ``pm``; u = q2_ddot in rad/s^2."""
    s2, c2 = math.sin(q2), math.cos(q2)
    s12 = math.sin(q1 + q2)
    hb = 0.5 * pm[P_B] * s2
    m11 = pm[P_A] + pm[P_B] * c2
    m12 = pm[P_D] + 0.5 * pm[P_B] * c2
    h1 = -hb * (2.0 * q1d * q2d + q2d * q2d) - pm[P_G1] * math.sin(q1) - pm[P_G2] * s12
    h2 = hb * q1d * q1d - pm[P_G2] * s12
    return (pm[P_D] - m12 * m12 / m11) * u + h2 - m12 * h1 / m11


class Acrobot(ClassISystem):
    """Spong's Acrobot with the paper's design carried over (locally): the elbow angle as virtual input."""

    name: ClassVar[str] = "acrobot"
    description: ClassVar[str] = "Spong's Acrobot (two links, torque at the elbow), angles from the upright"
    coordinates: ClassVar[tuple[Coordinate, Coordinate]] = (
        Coordinate("q1", "rad", "first link's angle from the upright (unactuated)"),
        Coordinate("q2", "rad", "second link's angle relative to the first (actuated)"),
    )
    triangular: ClassVar[bool] = False
    tracked: ClassVar[int] = 1
    params_type: ClassVar[type] = AcrobotParams
    design_type: ClassVar[type] = AcrobotDesign
    compiled_accelerations = staticmethod(accelerations)
    compiled_rk4 = staticmethod(rk4_interval)
    pack_params = staticmethod(pack)
    compiled_sigma = staticmethod(sigma_of)
    compiled_torque = staticmethod(torque_of)

    def inertia(self, q: Vector) -> Vector:
        """M(q), kg m^2."""
        a, b, d = self.params.inertia_terms()
        c2 = math.cos(q[1])
        return np.array([[a + b * c2, d + 0.5 * b * c2], [d + 0.5 * b * c2, d]])

    def potential(self, q: Vector) -> float:
        """V = g ((m1 lc1 + m2 l1) cos q1 + m2 lc2 cos(q1 + q2)), J (0 at neither: max at the upright)."""
        g1, g2 = self.params.gravity_terms()
        return g1 * math.cos(q[0]) + g2 * math.cos(q[0] + q[1])

    def gravity(self, q: Vector) -> Vector:
        """dV/dq, N m."""
        g1, g2 = self.params.gravity_terms()
        s12 = math.sin(q[0] + q[1])
        return np.array([-g1 * math.sin(q[0]) - g2 * s12, -g2 * s12])

    def coriolis(self, q: Vector, qd: Vector) -> Vector:
        """[-m2 l1 lc2 sin q2 (2 q1_dot q2_dot + q2_dot^2), m2 l1 lc2 sin q2 q1_dot^2], N m."""
        hb = 0.5 * self.params.inertia_terms()[1] * math.sin(q[1])
        return np.array([-hb * (2.0 * qd[0] * qd[1] + qd[1] ** 2), hb * qd[0] ** 2])

    def theta(self, q: Vector) -> float:
        """Theta = d - (d + b/2 cos q2)^2/(a + b cos q2), kg m^2."""
        a, b, d = self.params.inertia_terms()
        c2 = math.cos(q[1])
        return d - (d + 0.5 * b * c2) ** 2 / (a + b * c2)

    def upsilon(self, q: Vector, qd: Vector) -> float:
        """Upsilon = h2 - m12 h1/m11, N m."""
        m = self.inertia(q)
        h = self.bias(q, qd)
        return float(h[1] - m[0, 1] * h[0] / m[0, 0])

    def gamma(self, q2: float) -> float:
        """gamma(q2) = q2/2 + (d - a/2) F(q2), F = int_0^q2 ds/(a + b cos s) continued over every turn
        (F = 2/sqrt(a^2 - b^2) arctan(sqrt((a - b)/(a + b)) tan(q2/2)) on (-pi, pi)), rad."""
        return float(gamma_of(self.packed(), q2))

    def core_gains(self) -> tuple[float, float, float]:
        """(m11(0), G, B) of the linearised core at the upright: z1_dot = z2/m11(0), z2_dot = G z1 + B xi1.

        G = g (m1 lc1 + m2 l1 + m2 lc2) (N m), B = g m2 lc2 - G gamma'(0) (N m), gamma'(0) = m12(0)/m11(0)."""
        a, b, d = self.params.inertia_terms()
        g1, g2 = self.params.gravity_terms()
        m11 = a + b
        big_g = g1 + g2
        return m11, big_g, g2 - big_g * (d + 0.5 * b) / m11

    def desired(self, q: Vector, qd: Vector) -> tuple[float, float]:
        """xi1_d = arctan(k_z z1 + k_p z2) (rad) and its derivative along (5) (rad/s)."""
        dz = self.design
        z = self.normal_form(q, qd)
        s = dz.k_z * z[0] + dz.k_p * z[1]
        z1_dot = z[1] / self.inertia(q)[0, 0]
        z2_dot = -self.gravity(q)[0]
        return math.atan(s), (dz.k_z * z1_dot + dz.k_p * z2_dot) / (1.0 + s * s)

    def zero_dynamics_poles(self) -> tuple[complex, complex, complex]:
        """Poles of the linearised zero dynamics on sigma = 0: -1/alpha1 and the roots of
        s^2 - B k_p s - (G + B k_z)/m11(0) = 0, 1/s."""
        m11, big_g, big_b = self.core_gains()
        dz = self.design
        roots = np.roots([1.0, -big_b * dz.k_p, -(big_g + big_b * dz.k_z) / m11])
        return complex(-1.0 / dz.alpha1), complex(roots[0]), complex(roots[1])
