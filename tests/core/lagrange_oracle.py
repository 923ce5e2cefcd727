"""An independent Lagrangian oracle for the system tests: equations of motion from the bodies' positions.

Nothing here uses the systems' modules. A model is its bodies (a point mass at r(q), or a
rigid body's rotation phi(q) with an inertia) and its potential V(q). The bodies' velocities
J(q) v are exact directional derivatives by dual numbers; T(q, v) = 1/2 sum m |J v|^2 +
1/2 sum I (phi' v)^2; M(q) by polarisation of the quadratic T; dT/dq, d(M)/dt q_dot and dV/dq
by complex steps (exact to rounding for these analytic functions). The Euler-Lagrange
equations M q_ddot + M_dot q_dot - dT/dq + dV/dq = [-b1 q1_dot, tau - b2 q2_dot] are solved
for q_ddot and integrated by scipy's DOP853.
"""

from __future__ import annotations

import cmath
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

STEP = 1e-30  # the complex step


class Dual:
    """a + b eps with eps^2 = 0; a and b real or complex."""

    __slots__ = ("a", "b")

    def __init__(self, a: Any, b: Any = 0.0) -> None:
        self.a, self.b = a, b

    def __add__(self, o: Any) -> Dual:
        return Dual(self.a + o.a, self.b + o.b) if isinstance(o, Dual) else Dual(self.a + o, self.b)

    __radd__ = __add__

    def __sub__(self, o: Any) -> Dual:
        return self + (-1.0) * o

    def __rsub__(self, o: Any) -> Dual:
        return (-1.0) * self + o

    def __mul__(self, o: Any) -> Dual:
        if isinstance(o, Dual):
            return Dual(self.a * o.a, self.a * o.b + self.b * o.a)
        return Dual(self.a * o, self.b * o)

    __rmul__ = __mul__


def sin(x: Any) -> Any:
    """sin of a dual, complex or real number."""
    return Dual(cmath.sin(x.a), cmath.cos(x.a) * x.b) if isinstance(x, Dual) else cmath.sin(x)


def cos(x: Any) -> Any:
    """cos of a dual, complex or real number."""
    return Dual(cmath.cos(x.a), -cmath.sin(x.a) * x.b) if isinstance(x, Dual) else cmath.cos(x)


@dataclass(frozen=True)
class Model:
    """Point masses (mass, r(q) -> (x, y)), rotations (inertia, phi(q)), V(q) and joint friction."""

    points: tuple[tuple[float, Callable[[Any], tuple[Any, Any]]], ...]
    rotations: tuple[tuple[float, Callable[[Any], Any]], ...]
    potential: Callable[[Any], Any]
    friction: tuple[float, float] = (0.0, 0.0)


def kinetic(model: Model, q: Any, v: Any) -> Any:
    """T(q, v), J (complex when q is)."""
    qq = [Dual(q[0], v[0]), Dual(q[1], v[1])]
    t: Any = 0.0
    for mass, r in model.points:
        x, y = r(qq)
        t = t + 0.5 * mass * (x.b * x.b + y.b * y.b)
    for inertia, phi in model.rotations:
        w = phi(qq).b
        t = t + 0.5 * inertia * w * w
    return t


def mass_matrix(model: Model, q: Any) -> np.ndarray:
    """M(q) by polarisation of T (complex when q is)."""
    e = np.eye(2)
    m = np.zeros((2, 2), dtype=complex)
    for i in range(2):
        m[i, i] = 2.0 * kinetic(model, q, e[i])
    m[0, 1] = m[1, 0] = kinetic(model, q, e[0] + e[1]) - 0.5 * (m[0, 0] + m[1, 1])
    return m


def complex_step(f: Callable[[Any], Any], q: np.ndarray, direction: np.ndarray) -> Any:
    """The derivative of f at q along direction, by a complex step."""
    return np.imag(f(q + 1j * STEP * direction)) / STEP


def accelerations(model: Model, q: np.ndarray, qd: np.ndarray, tau: float) -> np.ndarray:
    """q_ddot from the Euler-Lagrange equations."""
    e = np.eye(2)
    m = mass_matrix(model, q).real
    m_dot_qd = complex_step(lambda z: mass_matrix(model, z) @ qd, q, qd)
    dt_dq = np.array([complex_step(lambda z: kinetic(model, z, qd), q, e[k]) for k in range(2)])
    dv_dq = np.array([complex_step(model.potential, q, e[k]) for k in range(2)])
    b1, b2 = model.friction
    rhs = np.array([-b1 * qd[0], tau - b2 * qd[1]]) - m_dot_qd + dt_dq - dv_dq
    return np.linalg.solve(m, rhs)


def energy(model: Model, q: np.ndarray, qd: np.ndarray) -> float:
    """T + V, J."""
    return float(np.real(kinetic(model, q, qd) + model.potential(q)))


def integrate(model: Model, x0: np.ndarray, t_end: float, tau: float, t_eval: np.ndarray) -> np.ndarray:
    """States [q1, q1_dot, q2, q2_dot] at ``t_eval`` by DOP853 (rtol 1e-12, atol 1e-13); one row per time."""

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        a = accelerations(model, x[[0, 2]], x[[1, 3]], tau)
        return np.array([x[1], a[0], x[3], a[1]])

    sol = solve_ivp(rhs, (0.0, t_end), x0, method="DOP853", rtol=1e-12, atol=1e-13, t_eval=t_eval)
    assert sol.success, sol.message
    return np.asarray(sol.y.T)


def tora_model(M: float, m: float, e: float, inertia: float, k: float) -> Model:
    """The TORA from its bodies: cart at (x, 0), proof mass at (x + e sin th, e cos th), rotor about its axis."""
    return Model(
        points=((M, lambda q: (q[0], 0.0 * q[0])), (m, lambda q: (q[0] + e * sin(q[1]), e * cos(q[1])))),
        rotations=((inertia, lambda q: q[1]),),
        potential=lambda q: 0.5 * k * q[0] * q[0],
    )


def acrobot_model(m1: float, m2: float, l1: float, lc1: float, lc2: float, i1: float, i2: float, g: float) -> Model:
    """The Acrobot from its links' centres of mass (y up, angles from the upright) and rotations."""

    def c1(q: Any) -> tuple[Any, Any]:
        return lc1 * sin(q[0]), lc1 * cos(q[0])

    def c2(q: Any) -> tuple[Any, Any]:
        return l1 * sin(q[0]) + lc2 * sin(q[0] + q[1]), l1 * cos(q[0]) + lc2 * cos(q[0] + q[1])

    return Model(
        points=((m1, c1), (m2, c2)),
        rotations=((i1, lambda q: q[0]), (i2, lambda q: q[0] + q[1])),
        potential=lambda q: g * (m1 * c1(q)[1] + m2 * c2(q)[1]),
    )


def iwip_model(inertia: float, i2: float, m0: float, g: float) -> Model:
    """The IWIP as the paper's Lagrangian: the body (I about the pivot) and the wheel (i2, absolute angle)."""
    return Model(
        points=(),
        rotations=((inertia, lambda q: q[0]), (i2, lambda q: q[0] + q[1])),
        potential=lambda q: m0 * g * cos(q[0]),
    )
