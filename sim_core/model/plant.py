"""The inertia wheel inverted pendulum, equation (22) of the paper.

Coordinates: ``theta1`` pendulum angle from the upright (rad, unactuated); ``theta2`` wheel
angle relative to the pendulum body (rad, actuated); ``tau`` motor torque on the wheel
(N m). With ``I = m l^2 + M L1^2 + i1`` and ``m0 = m l + M L1``::

    [[I + i2, i2], [i2, i2]] [theta1_ddot, theta2_ddot] - [m0 g sin(theta1), 0] = [Q1, tau_w]

where ``Q1`` is the external generalised torque on the pendulum joint (push, constant
torque) and ``tau_w = tau - friction`` the net torque on the wheel joint. Solved::

    theta1_ddot = (m0 g sin(theta1) + Q1 - tau_w) / I
    theta2_ddot = tau_w / i2 - theta1_ddot

Numerics here are compiled with numba; the pure-Python helpers (energy, momentum, Lemma 1,
strict-feedback coordinates) are the oracles tests and the 3D scene use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from numba import njit

from sim_core.config.schema import ParamSpec, fspec
from sim_core.engine import layout as Lo
from sim_core.model import class_one
from sim_core.model.disturbances import matched_disturbance, pendulum_disturbance

UNCERTAINTY_TARGETS = ("plant", "model")

# Default plant: the simulation plant. The paper does not publish its parameters; these
# are an assumption chosen to be physically consistent with Remark 7's Theta = i2 I/(I + i2)
# = 0.0092 kg m^2 and with the paper's initial gain: a heavy wheel high on a body whose
# centre of mass lies below the pivot (a counterweight, l < 0), so that the gravity torque
# at theta1 = pi/2 (m0 g = 0.49 N m) is within what k1(0) = 50 commands at t = 0. A plain
# pendulum with the same Theta (preset ``sim-s1-plain-body``) has m0 g = 6.5 N m: there the
# ASTW's gain grows too slowly and the body falls through the bottom before it is caught.
PLANT_SPECS: tuple[ParamSpec, ...] = (
    fspec("plant.m", 1.0, "pendulum body mass (assumption)", "kg", "m", 1e-6, 1e4),
    fspec(
        "plant.l",
        -0.25,
        "pivot to the body's centre of mass, negative below the pivot (assumption)",
        "m",
        "l",
        -10.0,
        10.0,
    ),
    fspec("plant.i1", 0.01, "body inertia about its centre of mass (assumption)", "kg m^2", "i1", 0.0, 1e3),
    fspec("plant.M", 1.0, "wheel mass (assumption)", "kg", "M", 1e-6, 1e4),
    fspec("plant.L1", 0.3, "pivot to the wheel's axis (assumption)", "m", "L1", 0.0, 10.0),
    fspec("plant.wheel_r_outer", 0.14, "wheel outer radius (assumption)", "m", "r_o", 1e-4, 5.0),
    fspec("plant.wheel_r_inner", 0.0, "wheel inner radius, 0 for a solid disc", "m", "r_i", 0.0, 5.0),
    fspec("plant.wheel_width", 0.02, "wheel width, drawn in 3D only", "m", "", 1e-4, 1.0),
    fspec(
        "plant.I",
        None,
        "pendulum inertia I = m l^2 + M L1^2 + i1; null: derived",
        "kg m^2",
        "I",
        1e-9,
        1e4,
        nullable=True,
    ),
    fspec(
        "plant.i2",
        None,
        "wheel inertia i2 = M (r_o^2 + r_i^2)/2; null: derived",
        "kg m^2",
        "i2",
        1e-9,
        1e3,
        nullable=True,
    ),
    fspec("plant.m0", None, "m0 = m l + M L1; null: derived", "kg m", "m0", 0.0, 1e4, nullable=True),
    fspec("plant.g", 9.81, "gravity", "m/s^2", "g", 0.0, 100.0),
    fspec("plant.b_wheel", 0.0, "viscous friction on the wheel joint (off in the paper)", "N m s/rad", "b", 0.0, 10.0),
    fspec("plant.fc_wheel", 0.0, "Coulomb friction on the wheel joint (off in the paper)", "N m", "Fc", 0.0, 10.0),
    fspec("plant.fc_speed", 0.05, "speed below which Coulomb friction is smoothed (tanh)", "rad/s", "", 1e-6, 100.0),
    fspec(
        "uncertainty.dI",
        0.0,
        "I is off by this, in the plant or the model (uncertainty.target; scenario 2)",
        "%",
        "ΔI",
        -90.0,
        1000.0,
    ),
    fspec(
        "uncertainty.dm0",
        0.0,
        "m0 is off by this, in the plant or the model (uncertainty.target; scenario 2)",
        "%",
        "Δm0",
        -100.0,
        1000.0,
    ),
    ParamSpec(
        "uncertainty.target",
        "choice",
        "plant",
        "where Delta_I and Delta_m0 act: plant = the simulated plant's I, m0 are the configured ones"
        " times (1 + Delta/100) and the controller's model keeps them; model = the plant keeps them"
        " and the controller's model is off by (1 + Delta/100)",
        choices=UNCERTAINTY_TARGETS,
    ),
)


@dataclass(frozen=True)
class PlantParams:
    """The plant's lumped parameters of (22): I, i2 (kg m^2), m0 (kg m), g (m/s^2)."""

    I: float
    i2: float
    m0: float
    g: float

    @property
    def Theta(self) -> float:
        """Theta = i2 I / (I + i2) of Lemma 1, kg m^2."""
        return self.i2 * self.I / (self.I + self.i2)

    @property
    def upsilon_gain(self) -> float:
        """Upsilon / sin(theta1) = i2 m0 g / (I + i2) of Lemma 1, N m."""
        return self.i2 * self.m0 * self.g / (self.I + self.i2)


def physical_plant(cfg: dict[str, Any]) -> PlantParams:
    """The configured plant parameters (before any uncertainty): direct values win over physics."""
    inertia = cfg["plant.I"]
    if inertia is None:
        inertia = cfg["plant.m"] * cfg["plant.l"] ** 2 + cfg["plant.M"] * cfg["plant.L1"] ** 2 + cfg["plant.i1"]
    i2 = cfg["plant.i2"]
    if i2 is None:
        i2 = 0.5 * cfg["plant.M"] * (cfg["plant.wheel_r_outer"] ** 2 + cfg["plant.wheel_r_inner"] ** 2)
    m0 = cfg["plant.m0"]
    if m0 is None:
        m0 = cfg["plant.m"] * cfg["plant.l"] + cfg["plant.M"] * cfg["plant.L1"]
    return PlantParams(I=float(inertia), i2=float(i2), m0=float(m0), g=float(cfg["plant.g"]))


def _with_uncertainty(pp: PlantParams, cfg: dict[str, Any]) -> PlantParams:
    """``pp`` with I and m0 scaled by (1 + Delta_I/100) and (1 + Delta_m0/100)."""
    return PlantParams(
        I=pp.I * (1.0 + cfg["uncertainty.dI"] / 100.0),
        i2=pp.i2,
        m0=pp.m0 * (1.0 + cfg["uncertainty.dm0"] / 100.0),
        g=pp.g,
    )


def derive_plant(cfg: dict[str, Any]) -> PlantParams:
    """The controller's model of the plant: the configured parameters, with the uncertainties
    ``uncertainty.dI``/``dm0`` applied when ``uncertainty.target`` is ``model``."""
    physical = physical_plant(cfg)
    return _with_uncertainty(physical, cfg) if cfg.get("uncertainty.target", "plant") == "model" else physical


def true_plant(cfg: dict[str, Any]) -> PlantParams:
    """The simulated plant: the configured parameters, with the uncertainties applied when
    ``uncertainty.target`` is ``plant`` (the default, scenario 2 as the lab read it first)."""
    physical = physical_plant(cfg)
    return physical if cfg.get("uncertainty.target", "plant") == "model" else _with_uncertainty(physical, cfg)


# ------------------------------------------------------------------ pure-Python oracles
def energy(pp: PlantParams, theta1: float, theta1_dot: float, theta2_dot: float) -> float:
    """Total mechanical energy (J), conserved when tau = 0 and nothing else acts."""
    return 0.5 * pp.I * theta1_dot**2 + 0.5 * pp.i2 * (theta1_dot + theta2_dot) ** 2 + pp.m0 * pp.g * math.cos(theta1)


def momentum_z1(pp: PlantParams, theta1_dot: float, theta2_dot: float) -> float:
    """z1 = (I + i2) theta1_dot + i2 theta2_dot (kg m^2/s); dz1/dt = m0 g sin(theta1)."""
    return (pp.I + pp.i2) * theta1_dot + pp.i2 * theta2_dot


def strict_feedback(pp: PlantParams, theta1: float, theta1_dot: float, theta2_dot: float) -> tuple[float, float, float]:
    """Coordinates (z1, z2, z3) of (23)-(25): momentum, theta1, theta2_dot."""
    return momentum_z1(pp, theta1_dot, theta2_dot), theta1, theta2_dot


# ------------------------------------------------------------------ compiled dynamics
@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def wheel_friction(p: Any, theta2_dot: float) -> float:
    """Friction torque opposing the wheel's relative speed, N m."""
    f = p[Lo.P_B_VISC] * theta2_dot
    if p[Lo.P_F_COUL] != 0.0:
        f += p[Lo.P_F_COUL] * math.tanh(theta2_dot / p[Lo.P_V_COUL])
    return f


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def accelerations(
    p: Any, t: float, th1: float, th1d: float, th2d: float, tau: float, full: bool
) -> tuple[float, float]:
    """(theta1_ddot, theta2_ddot) in rad/s^2 of (22) with disturbances and friction.

    ``full = False`` is the fast path for intervals with no friction, push or D(z2, t)
    (only the constant external torque acts); it gives the same numbers there."""
    if full:
        tau_w = tau + matched_disturbance(p, t, th1) - wheel_friction(p, th2d)
        q1 = pendulum_disturbance(p, t, th1)
    else:
        tau_w = tau
        q1 = p[Lo.P_EXT_TORQUE]
    th1dd = (p[Lo.P_M0G] * math.sin(th1) + q1 - tau_w) * p[Lo.P_INV_I]
    th2dd = tau_w * p[Lo.P_INV_I2] - th1dd
    return th1dd, th2dd


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def needs_full_dynamics(p: Any, t0: float, t1: float) -> bool:
    """True if friction, a push (punctual or held) or D(z2, t) may act during [t0, t1]."""
    if p[Lo.P_B_VISC] != 0.0 or p[Lo.P_F_COUL] != 0.0 or p[Lo.P_PERTURB_F] != 0.0:
        return True
    if t1 >= p[Lo.P_PUSH_T] and t0 <= p[Lo.P_PUSH_T] + p[Lo.P_PUSH_DUR]:
        return True
    return p[Lo.P_D_ON] != 0.0 and t1 >= p[Lo.P_D_T0] and t0 <= p[Lo.P_D_T1]


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def rk4_interval(p: Any, x: Any, t0: float, dt: float, n_sub: int, tau: float) -> None:
    """Advance the plant state ``x`` in place over [t0, t0 + dt) with ``tau`` held,
    by ``n_sub`` classical RK4 steps (another Class-I system: :mod:`sim_core.model.class_one`)."""
    if class_one.other_system(p):
        class_one.rk4_interval(p, x, t0, dt, n_sub, tau)
        return
    h = dt / n_sub
    full = needs_full_dynamics(p, t0, t0 + dt)
    a1 = x[0]
    a2 = x[1]
    a3 = x[2]
    a4 = x[3]
    for j in range(n_sub):
        t = t0 + j * h
        k1a, k1b = accelerations(p, t, a1, a2, a4, tau, full)
        b1 = a1 + 0.5 * h * a2
        b2 = a2 + 0.5 * h * k1a
        b4 = a4 + 0.5 * h * k1b
        k2a, k2b = accelerations(p, t + 0.5 * h, b1, b2, b4, tau, full)
        c1 = a1 + 0.5 * h * b2
        c2 = a2 + 0.5 * h * k2a
        c4 = a4 + 0.5 * h * k2b
        k3a, k3b = accelerations(p, t + 0.5 * h, c1, c2, c4, tau, full)
        d1 = a1 + h * c2
        d2 = a2 + h * k3a
        d4 = a4 + h * k3b
        k4a, k4b = accelerations(p, t + h, d1, d2, d4, tau, full)
        a1 = a1 + h / 6.0 * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        a3 = a3 + h / 6.0 * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
        a2 = a2 + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        a4 = a4 + h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
    x[0] = a1
    x[1] = a2
    x[2] = a3
    x[3] = a4
