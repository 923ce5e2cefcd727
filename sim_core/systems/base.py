"""The interface of a 2-DOF Class-I underactuated system with one actuator on its shape variable.

A system (Olfati-Saber's Class I: the inertia matrix depends on the actuated shape variable
q2 only, the unactuated q1 is external) is written as the paper's (2)::

    M(q) q_ddot + h(q, q_dot) = [Q1, tau]        h = Coriolis/centrifugal + dV/dq

with q1 unactuated, q2 actuated, tau the actuator's torque (N m) and Q1 an external force on
q1 (0 here). Every system gives its inertia matrix M(q), potential V(q), the Lemma 1
quantities Theta(q) and Upsilon(q, q_dot) of ``tau = Theta u + Upsilon`` (then q2_ddot = u),
the change of coordinates (4) into the normal form (5), its desired trajectory and sliding
variable of the paper's design (26)-(27), (31), its upright equilibrium, its parameters (a
frozen dataclass whose fields carry unit, meaning and source) and compiled dynamics.

Normal form (4)-(5) (Olfati-Saber 2001), with gamma(q2) = int_0^q2 m12/m11::

    z1 = q1 + gamma(q2)      z1_dot = z2 / m11(xi1)
    z2 = m11 q1_dot + m12 q2_dot   (the momentum conjugate to q1)
                             z2_dot = -dV/dq1 (z1 - gamma(xi1), xi1)
    xi1 = q2, xi2 = q2_dot   xi1_dot = xi2, xi2_dot = u

It is strict-feedback (triangular) when m11 does not depend on q2 (``triangular``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np
from numba import njit

Vector = np.ndarray
State4 = tuple[float, float, float, float]


@dataclass(frozen=True)
class Coordinate:
    """A generalised coordinate: its name, unit and meaning."""

    name: str
    unit: str
    meaning: str


@dataclass(frozen=True)
class ParameterInfo:
    """One physical parameter as documented: field name, value, unit, meaning and source."""

    name: str
    value: float
    unit: str
    meaning: str
    source: str


def parameter(default: float, unit: str, meaning: str, source: str) -> Any:
    """A dataclass field holding a physical parameter with its unit, meaning and source."""
    return field(default=default, metadata={"unit": unit, "meaning": meaning, "source": source})


def describe(params: Any) -> tuple[ParameterInfo, ...]:
    """The documented parameters of a parameter dataclass instance, in field order."""
    return tuple(
        ParameterInfo(
            f.name, float(getattr(params, f.name)), f.metadata["unit"], f.metadata["meaning"], f.metadata["source"]
        )
        for f in fields(params)
        if "unit" in f.metadata
    )


# ------------------------------------------------------------------ compiled RK4
@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _derivative(accelerations: Any, p: Any, s: State4, tau: float, f1: float) -> State4:
    """d/dt of the state (q1, q1_dot, q2, q2_dot) under ``accelerations``."""
    a1, a2 = accelerations(p, s[0], s[1], s[2], s[3], tau, f1)
    return (s[1], a1, s[3], a2)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _stage(s: State4, k: State4, h: float) -> State4:
    """s + h k for a state of four floats."""
    return (s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3])


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _combine(s: State4, k1: State4, k2: State4, k3: State4, k4: State4, h: float) -> State4:
    """The classical RK4 update s + h/6 (k1 + 2 k2 + 2 k3 + k4)."""
    w = h / 6.0
    return (
        s[0] + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        s[1] + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        s[2] + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        s[3] + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
    )


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def rk4_advance(accelerations: Any, p: Any, x: Any, dt: float, n_sub: int, tau: float, f1: float) -> None:
    """Advance ``x`` = [q1, q1_dot, q2, q2_dot] in place over ``dt`` s by ``n_sub`` classical RK4
    steps of the compiled ``accelerations(p, q1, q1_dot, q2, q2_dot, tau, f1)``, ``tau`` (N m) and
    ``f1`` (the external generalised force on q1, in N or N m per q1's unit) held.

    Inlined into each system's own cached ``rk4_interval`` (a compiled function passed as an
    argument from Python would not be cached by numba)."""
    h = dt / n_sub
    s = (x[0], x[1], x[2], x[3])
    for _ in range(n_sub):
        k1 = _derivative(accelerations, p, s, tau, f1)
        k2 = _derivative(accelerations, p, _stage(s, k1, 0.5 * h), tau, f1)
        k3 = _derivative(accelerations, p, _stage(s, k2, 0.5 * h), tau, f1)
        s = _combine(s, k1, k2, k3, _derivative(accelerations, p, _stage(s, k3, h), tau, f1), h)
    x[0], x[1], x[2], x[3] = s


# ------------------------------------------------------------------ the interface
class ClassISystem(ABC):
    """A 2-DOF Class-I system with one actuator on its shape variable q2 (see the module).

    States are ``x = [q1, q1_dot, q2, q2_dot]`` in the units of ``coordinates``. ``tracked``
    is the coordinate the sliding variable (31) regulates: 0 (q1, the IWIP's pendulum angle,
    as in the paper) or 1 (q2, the shape variable, virtual input of the normal form's core)."""

    name: ClassVar[str]
    description: ClassVar[str]
    coordinates: ClassVar[tuple[Coordinate, Coordinate]]
    triangular: ClassVar[bool]
    tracked: ClassVar[int]

    params_type: ClassVar[type]
    design_type: ClassVar[type]

    def __init__(self, params: Any = None, design: Any = None) -> None:
        """``params`` and ``design`` default to the system's documented defaults."""
        self.params = self.params_type() if params is None else params
        self.design = self.design_type() if design is None else design

    # -- the model (2)
    @abstractmethod
    def inertia(self, q: Vector) -> Vector:
        """M(q), 2 x 2, in the units of the coordinates (kg, kg m, kg m^2)."""

    @abstractmethod
    def potential(self, q: Vector) -> float:
        """V(q), J."""

    @abstractmethod
    def gravity(self, q: Vector) -> Vector:
        """dV/dq (the gravity or spring vector), N or N m per coordinate."""

    @abstractmethod
    def coriolis(self, q: Vector, qd: Vector) -> Vector:
        """The Coriolis and centrifugal terms of h, N or N m per coordinate."""

    def bias(self, q: Vector, qd: Vector) -> Vector:
        """h(q, q_dot) of (2): Coriolis, centrifugal and potential terms."""
        return self.coriolis(q, qd) + self.gravity(q)

    def energy(self, q: Vector, qd: Vector) -> float:
        """Total mechanical energy 1/2 q_dot' M q_dot + V, J."""
        qd = np.asarray(qd, dtype=float)
        return float(0.5 * qd @ self.inertia(q) @ qd) + self.potential(q)

    # -- Lemma 1
    @abstractmethod
    def theta(self, q: Vector) -> float:
        """Theta(q) = m22 - m21 m12 / m11 of Lemma 1 (closed form)."""

    @abstractmethod
    def upsilon(self, q: Vector, qd: Vector) -> float:
        """Upsilon(q, q_dot) = h2 - m21 h1 / m11 of Lemma 1 (closed form), N m."""

    def torque_for(self, q: Vector, qd: Vector, u: float) -> float:
        """tau = Theta u + Upsilon: the torque that gives q2_ddot = u, N m."""
        return self.theta(q) * u + self.upsilon(q, qd)

    # -- the normal form (4)-(5)
    @abstractmethod
    def gamma(self, q2: float) -> float:
        """gamma(q2) = int_0^q2 m12(s)/m11(s) ds of (4), in the unit of q1."""

    def momentum(self, q: Vector, qd: Vector) -> float:
        """z2 of (4): the momentum conjugate to q1, m11 q1_dot + m12 q2_dot."""
        m = self.inertia(q)
        return float(m[0, 0] * qd[0] + m[0, 1] * qd[1])

    def normal_form(self, q: Vector, qd: Vector) -> Vector:
        """(z1, z2, xi1, xi2) of (4)."""
        return np.array([q[0] + self.gamma(q[1]), self.momentum(q, qd), q[1], qd[1]])

    def from_normal_form(self, z: Vector) -> tuple[Vector, Vector]:
        """(q, q_dot) from (z1, z2, xi1, xi2): the inverse of :meth:`normal_form`."""
        q = np.array([z[0] - self.gamma(z[2]), z[2]])
        m = self.inertia(q)
        return q, np.array([(z[1] - m[0, 1] * z[3]) / m[0, 0], z[3]])

    def normal_form_rhs(self, z: Vector, u: float) -> Vector:
        """dz/dt of (5) with q2_ddot = u."""
        q, _ = self.from_normal_form(z)
        return np.array([z[1] / self.inertia(q)[0, 0], -self.gravity(q)[0], z[3], u])

    # -- the paper's design
    @abstractmethod
    def desired(self, q: Vector, qd: Vector) -> tuple[float, float]:
        """(y_d, y_d_dot): the desired value of the tracked coordinate and its derivative."""

    def sliding_variable(self, q: Vector, qd: Vector) -> float:
        """sigma = (y_d - y) + alpha1 (y_d_dot - y_dot), (31), y = q[tracked]."""
        yd, yd_dot = self.desired(q, qd)
        i = self.tracked
        return (yd - q[i]) + self.design.alpha1 * (yd_dot - qd[i])

    def sigma_input_gain(self, q: Vector) -> float:
        """Phi of sigma_dot = Psi + Phi u, (36): -alpha1 times d(y_ddot)/du.

        y = q1: y_ddot = f0 + g0 u with g0 = -m12/m11 (Lemma 1), so Phi = alpha1 m12/m11 > 0
        (the IWIP); y = q2: y_ddot = u, so Phi = -alpha1 (the sign flips)."""
        m = self.inertia(q)
        dy_du = -m[0, 1] / m[0, 0] if self.tracked == 0 else 1.0
        return -self.design.alpha1 * dy_du

    @abstractmethod
    def zero_dynamics_poles(self) -> tuple[complex, ...]:
        """Poles (1/s) of the linearised dynamics on sigma = 0 at the upright, exact model."""

    def upright(self) -> Vector:
        """The equilibrium the design stabilises, [q1, q1_dot, q2, q2_dot]."""
        return np.zeros(4)

    # -- compiled dynamics: each module gives ``accelerations(p, q1, q1_dot, q2, q2_dot, tau, f1)``
    # and ``rk4_interval(p, x, dt, n_sub, tau, f1)`` (numba; f1 the external force on q1), set
    # here as static methods
    compiled_accelerations: ClassVar[Any]
    compiled_rk4: ClassVar[Any]
    pack_params: ClassVar[Any]  # the module's ``pack(params) -> parameter vector``
    # the module's compiled sigma_of(p, design, q1, q1_dot, q2, q2_dot), torque_of(p, q1, q1_dot,
    # q2, q2_dot, u) (Lemma 1); the lab's kernel reads them from sim_core/model/systems.py
    compiled_sigma: ClassVar[Any]
    compiled_torque: ClassVar[Any]

    def design_vector(self) -> Vector:
        """The design's constants as the compiled sigma reads them (from index 1 of its vector)."""
        return np.array([getattr(self.design, f.name) for f in fields(self.design)], dtype=float)

    def packed(self) -> Vector:
        """The parameter vector the compiled functions read."""
        return np.asarray(self.pack_params(self.params))

    def accelerations(self, q: Vector, qd: Vector, tau: float) -> Vector:
        """(q1_ddot, q2_ddot) from the compiled dynamics, tau in N m."""
        a = self.compiled_accelerations(self.packed(), float(q[0]), float(qd[0]), float(q[1]), float(qd[1]), tau, 0.0)
        return np.array(a)

    def step(self, x: Vector, dt: float, tau: float, n_sub: int = 1) -> Vector:
        """``x`` advanced over ``dt`` s by ``n_sub`` compiled RK4 steps with ``tau`` held (a copy)."""
        out = np.array(x, dtype=float)
        self.compiled_rk4(self.packed(), out, dt, n_sub, tau, 0.0)
        return out
