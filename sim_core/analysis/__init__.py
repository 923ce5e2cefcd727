"""Stability analysis about the upright: closed-loop Jacobian, zero dynamics, inertia margin, sampled poles.

Linearisation point: theta1 = theta1_dot = theta2_dot = 0 (theta2 does not enter the
dynamics), no external disturbance, the actuator unsaturated; noise and quantisation are
left out. State x = [theta1 (rad), theta1_dot (rad/s), theta2_dot (rad/s)], input the
applied wheel torque tau (N m). The continuous-time results take the sensors as ideal; the
sampled loop includes the testbed's speed estimates when ``sensors.mode`` = testbed.

- **Closed-loop Jacobian** (continuous time). Sliding-mode laws (stw, astw, smc, rise):
  the *equivalent control*, the torque that keeps sigma_dot = 0 along the true plant,
  ``tau_eq = -(c A x) / (c B)`` with c = d sigma / dx; A, B and c are central differences
  of the kernel's own compiled functions. One eigenvalue is 0 (sigma is held); the other
  two are the zero dynamics. LQR: ``A - B K`` exactly, with A, B of the true plant.
- **Zero dynamics on sigma = 0**, closed form. The controller builds z1 with its model's
  I (I_m) while the true momentum p = (I_t + i2) theta1_dot + i2 theta2_dot obeys
  p_dot = m0_t g theta1; with dI = I_t - I_m, z1 = p - dI theta1_dot, and sigma = 0 of
  (31) linearised is p = (dI - alpha1) theta1_dot - (1 + alpha1 m0_m g) theta1, so

      (dI - alpha1) s^2 - (1 + alpha1 m0_m g) s - m0_t g = 0       (SI units)

  stable iff the three coefficients of (alpha1 - dI) s^2 + (1 + alpha1 m0_m g) s + m0_t g
  have one strict sign: for m0_t g > 0 that is dI < alpha1, whatever k1 does. The input
  gain of sigma, d(sigma_dot)/du = Theta (alpha1 - dI) / I_t, changes sign at the same
  place: beyond it the law pushes sigma away from 0.
- **Inertia margin**: the largest dI keeping them stable (kg m^2), and as a percentage of
  the model's I, which is what ``uncertainty.dI`` is relative to (I_t = I_m (1 + dI/100)).
- **Sampled loop**: ZOH discretisation of (A, B) at ``sim.dt`` with the linearised law
  held over the period and the controller's own states advanced by forward Euler (the
  kernel's contract); with testbed sensors, the speeds the law sees are the backward
  differences (and filter) of ``sim_core.model.sensors``, as extra states. stw/astw: the
  super-twisting term is not differentiable at sigma = 0, so the discrete equivalent
  control is used (the held torque that returns sigma to 0 at the next sample: one pole at
  z = 0, the others the sampled zero dynamics); smc: u = -(K/phi) sigma at the current K;
  rise: the linear part, nu_dot = (ks + 1) alpha2 sigma (beta sign(sigma) dropped);
  lqr: tau = -K x.

What the linearisation cannot see (the switching gains, the adaptation, saturation, the
initial condition) the sliding-mode laws get beside it: ``gains`` (the reaching condition
at x0 and the sampled chattering band at dt for the current gains), ``verify`` (a short
headless run from x0), and ``verdict`` ("verified" / "not verified" / "unstable" with
reasons, each labelled by what it assumes).

Modules: ``linear`` (linearisations), ``sampled`` (the sampled loop), ``margin`` (zero
dynamics and margin), ``gains``, ``verify``, ``verdict``, ``report`` (:func:`analyse`).
"""

from __future__ import annotations

from sim_core.analysis.gains import Band, Reaching, band, reaching
from sim_core.analysis.linear import (
    LinearLaw,
    closed_loop,
    equivalent_control_gain,
    linear_law,
    plant_linearisation,
    sigma_gradient,
)
from sim_core.analysis.margin import Margin, ZeroDynamics, zero_dynamics
from sim_core.analysis.report import SLIDING_LAWS, Analysis, analyse
from sim_core.analysis.sampled import SensorModel, expm_small, sampled_loop, sensor_model, zoh
from sim_core.analysis.verify import Verification, verify

__all__ = [
    "SLIDING_LAWS",
    "Analysis",
    "Band",
    "LinearLaw",
    "Margin",
    "Reaching",
    "SensorModel",
    "Verification",
    "ZeroDynamics",
    "analyse",
    "band",
    "closed_loop",
    "equivalent_control_gain",
    "expm_small",
    "linear_law",
    "plant_linearisation",
    "reaching",
    "sampled_loop",
    "sensor_model",
    "sigma_gradient",
    "verify",
    "zero_dynamics",
    "zoh",
]
