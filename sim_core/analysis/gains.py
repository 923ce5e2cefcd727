"""Gain-dependent check of the sliding-mode laws: the reaching condition at the initial condition and the sampled chattering band at dt.

What the equivalent-control linearisation cannot see: it holds sigma = 0 whatever the gains.

- **Reaching at the initial condition** (state frozen at x0 = the preset's ``init.*``).
  Along the true plant, sigma_dot = Psi(x) + b(x) u with u the law's output and
  tau_cmd = Theta u + Upsilon sin(theta1) (Lemma 1; the paper's (14), (36)); Psi and b are
  central differences of the kernel's own sigma (31), plant (22) and actuator. Reaching,
  sigma sigma_dot < 0, needs the law's |u| pushing against sign(sigma) above
  ``u_needed`` = sign(sigma) Psi / b, i.e. the applied torque past ``tau_needed`` (the
  equivalent torque, sigma_dot = 0). It is impossible when ``tau_needed`` is beyond the
  actuator's reach at x0 (``tau_max``, the motor's voltage). The law's |u| at x0 grows in
  time at frozen sigma0: STW k1 |sigma0|^(1/2) + k2 t; ASTW the same with k1 rising at
  omega1 sqrt(gamma1/2) (20) and k2 = 2 eps k1 (21); SMC (K0 + gamma |sigma0| t)
  tanh(|sigma0|/phi); RISE ((ks + 1) alpha2 |sigma0| + beta) t. ``t_reach`` is when it
  first exceeds ``u_needed``; it is compared with ``t_fall``, the time the pendulum takes
  from x0 to |theta1| = pi with no wheel torque (the time the law has).
- **Sampled chattering band** at the control period dt, near sigma = 0 with b = b(0) (the
  analysis's ``sigma_input_gain``): the law's output held over dt gives the map
  sigma_{k+1} = sigma_k - a |sigma_k|^(1/2) sign(sigma_k), a = b k1 dt (the integral w
  balancing the drift). Its period-2 orbit sigma -> -sigma is |sigma| = a^2 / 4, a
  superattracting cycle (d|sigma_{k+1}|/d|sigma_k| = 0 there): the O(dt^2) real-sliding
  accuracy of Levant (1993, "Sliding order and sliding accuracy in sliding mode control",
  Int. J. Control 58(6), the paper's reference) with its constant for the k1 term. The
  torque swings by +-Theta k1 a / 2 (applied torque: times the actuator's gain). With k2 = 0
  the lab's own run ends on this orbit to 1e-3; the w term (k2 b dt^2 a period) widens the
  run's band, by up to 1.5x on the simulation plant with the paper's k2 = 2.43. ASTW: k1
  falls only while |sigma| < mu (20), so the band's k1* = 2 mu^(1/2) / (b dt) is an
  unstable equilibrium of the sampled adaptation: above it k1 climbs for ever. SMC: the
  boundary layer tanh(sigma/phi) is continuous; the sampled loop is that of the
  linearisation (its poles); RISE: no switching term on u, none.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_core.analysis.linear import _rhs, upright_params
from sim_core.controllers import astw, smc
from sim_core.controllers.common import sliding_variable
from sim_core.engine import layout as Lo
from sim_core.model.actuator import actuate

_H = 1e-7  # central-difference step (rad, rad/s, and N m on the command)
_BIG = 1e12  # a command past every actuator's reach (N m or V)
FALL_ANGLE = math.pi  # rad: the pendulum has fallen (lying at the bottom) once |theta1| reaches it
FALL_HORIZON = 10.0  # s: t_fall is searched up to this; None beyond (it does not fall)
REACH_LAWS = ("stw", "astw", "smc", "rise")
BAND_LAWS = ("stw", "astw")


@dataclass(frozen=True)
class Reaching:
    """The reaching condition at x0 (state frozen): sigma0 (rad), Psi (rad/s), b (rad/s per
    unit of u), torques in N m, times in s (None: never within the estimate)."""

    sigma0: float
    psi: float
    b: float
    u_needed: float
    u_now: float
    tau_needed: float
    tau_reach: float
    t_reach: float | None
    t_fall: float | None
    within_actuator: bool
    ok: bool
    reason: str


@dataclass(frozen=True)
class Band:
    """The sampled chattering band at dt: |sigma| (rad), torque swing (N m); ASTW's k1* (None otherwise)."""

    dt: float
    k1: float
    sigma_band: float
    tau_swing: float
    tau_reach: float
    k1_runaway: float | None
    ok: bool
    reason: str


def _sigma(p: np.ndarray, x: np.ndarray) -> float:
    d = np.zeros(Lo.N_D)
    return float(sliding_variable(p, np.array([x[0], x[1], 0.0, x[2]]), d))


def _sigma_dot(p: np.ndarray, x: np.ndarray, tau: float) -> float:
    """d sigma/dt (rad/s) along the true plant under applied torque ``tau`` (N m), ideal sensors."""
    f = _rhs(p, x, tau)
    grad = np.zeros(3)
    for j in range(3):
        e = np.zeros(3)
        e[j] = _H * max(1.0, abs(float(x[j])))
        grad[j] = (_sigma(p, x + e) - _sigma(p, x - e)) / (2 * e[j])
    return float(grad @ f)


def applied_torque(p: np.ndarray, x: np.ndarray, tau_cmd: float) -> float:
    """The actuator's applied torque (N m) for ``tau_cmd`` at state x (true = measured wheel speed);
    +-inf when a command past every reach (+-``_BIG``) passes unlimited."""
    tau = float(actuate(p, tau_cmd, float(x[2]), float(x[2]))[0])
    return math.copysign(math.inf, tau) if abs(tau) >= _BIG / 10 else tau


def fall_time(p: np.ndarray, x0: np.ndarray, step: float = 1e-3) -> float | None:
    """s from x0 to |theta1| = pi with no wheel torque (RK4 on the kernel's plant); None within FALL_HORIZON."""
    x = np.array(x0, dtype=np.float64)
    if abs(x[0]) >= FALL_ANGLE:
        return 0.0
    if not np.any(x):  # at rest at the upright: it never falls
        return None
    t = 0.0
    while t < FALL_HORIZON:
        k1 = _rhs(p, x, 0.0)
        k2 = _rhs(p, x + 0.5 * step * k1, 0.0)
        k3 = _rhs(p, x + 0.5 * step * k2, 0.0)
        k4 = _rhs(p, x + step * k3, 0.0)
        x = x + step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += step
        if abs(x[0]) >= FALL_ANGLE:
            return t
    return None


def _growth(name: str, cfg: Mapping[str, Any], c0: np.ndarray, s0: float) -> tuple[float, float, float]:
    """|u|(t) = u0 + r t + q t^2 pushing against sign(sigma0), state frozen: (u0, r, q)."""
    k = f"controller.{name}."
    root = math.sqrt(s0)
    if name == "stw":
        return float(cfg[k + "k1"]) * root, float(cfg[k + "k2"]), 0.0
    if name == "astw":
        k1 = float(c0[astw.C_K1])
        rate = float(cfg[k + "omega1"]) * math.sqrt(0.5 * float(cfg[k + "gamma1"]))
        if k1 <= float(cfg[k + "km"]) or s0 <= float(cfg[k + "mu"]):
            rate = float(cfg[k + "eta"]) if k1 <= float(cfg[k + "km"]) else -rate
        eps2 = 2.0 * float(cfg[k + "eps"])
        return k1 * root, rate * root + eps2 * k1, eps2 * rate / 2.0
    if name == "smc":
        th = math.tanh(s0 / float(cfg[k + "phi"]))
        return float(c0[smc.C_K]) * th, float(cfg[k + "gamma"]) * s0 * th, 0.0
    rate = (float(cfg[k + "ks"]) + 1.0) * float(cfg[k + "alpha2"]) * s0 + float(cfg[k + "beta"])
    return 0.0, rate, 0.0


def _first_time(u0: float, r: float, q: float, target: float) -> float | None:
    """Smallest t >= 0 with u0 + r t + q t^2 >= target (None: never)."""
    if u0 >= target:
        return 0.0
    if abs(q) < 1e-300:
        return (target - u0) / r if r > 0 else None
    disc = r * r + 4.0 * q * (target - u0)
    if disc < 0:
        return None
    roots = sorted(((-r + s * math.sqrt(disc)) / (2.0 * q)) for s in (1.0, -1.0))
    return next((t for t in roots if t >= 0), None)


def reaching(cfg: Mapping[str, Any], c0: np.ndarray) -> Reaching:
    """The reaching condition at the configuration's initial condition (see the module's docstring)."""
    name = str(cfg["controller.name"])
    p = upright_params(cfg)
    x0 = np.array([cfg["init.theta1"], cfg["init.theta1_dot"], cfg["init.theta2_dot"]], dtype=np.float64)
    theta, ups = float(p[Lo.P_THETA]), float(p[Lo.P_UPS])
    sigma0 = _sigma(p, x0)
    s = 1.0 if sigma0 >= 0 else -1.0

    def sdot_u(u: float) -> float:
        return _sigma_dot(p, x0, applied_torque(p, x0, theta * u + ups * math.sin(x0[0])))

    psi = sdot_u(0.0)
    hu = _H / max(theta, 1e-300)
    b = (sdot_u(hu) - sdot_u(-hu)) / (2 * hu)
    # sigma_dot is affine in the applied torque: its root is the equivalent torque
    q0, q1 = _sigma_dot(p, x0, 0.0), _sigma_dot(p, x0, 1.0)
    tau_needed = -q0 / (q1 - q0)
    direction = -s * math.copysign(1.0, q1 - q0)  # the torque's sign that drives sigma to 0
    tau_reach = applied_torque(p, x0, direction * _BIG)
    within = direction * tau_reach > direction * tau_needed or sigma0 == 0.0
    u_needed = s * psi / b if b != 0 else math.inf
    u0, r, q = _growth(name, cfg, c0, abs(sigma0))
    t_reach = None if b <= 0 else _first_time(u0, r, q, u_needed)
    t_fall = fall_time(p, x0)
    if b <= 0:
        ok, reason = False, f"d(sigma_dot)/du = {b:.3g} s at x0: the law pushes sigma away from 0"
    elif not within:
        ok = False
        reason = (
            f"reaching needs the applied torque past {tau_needed:.3g} N m at x0,"
            f" beyond the actuator's reach {tau_reach:.3g} N m"
        )
    elif t_reach is None or (t_fall is not None and t_reach > t_fall):
        ok = False
        late = "never" if t_reach is None else f"after {t_reach:.3g} s"
        reason = (
            f"the gains dominate the drift at x0 {late} (|u| {u0:.3g} now, {u_needed:.3g} needed),"
            f" the pendulum falls in {t_fall:.3g} s"
        )
    else:
        ok, reason = True, f"the gains dominate the drift at x0 after {t_reach:.3g} s"
    return Reaching(sigma0, psi, b, u_needed, u0, tau_needed, tau_reach, t_reach, t_fall, within, ok, reason)


def band(cfg: Mapping[str, Any], c0: np.ndarray, sigma_input_gain: float, actuator_gain: float) -> Band | None:
    """The STW/ASTW's sampled chattering band at ``sim.dt`` (None for the other laws or b <= 0)."""
    name = str(cfg["controller.name"])
    b = float(sigma_input_gain)
    if name not in BAND_LAWS or b <= 0:
        return None
    p = upright_params(cfg)
    dt = float(cfg["sim.dt"])
    k1 = float(cfg["controller.stw.k1"]) if name == "stw" else float(c0[astw.C_K1])
    a = b * k1 * dt
    sigma_band = a * a / 4.0
    tau_swing = abs(float(p[Lo.P_THETA]) * actuator_gain) * k1 * a / 2.0
    tau_reach = min(abs(applied_torque(p, np.zeros(3), v)) for v in (_BIG, -_BIG))
    k1_star = None
    if name == "astw":
        k1_star = 2.0 * math.sqrt(float(cfg["controller.astw.mu"])) / (b * dt)
    if tau_swing > tau_reach:
        ok, reason = False, f"the sampled torque swing {tau_swing:.3g} N m exceeds the actuator's {tau_reach:.3g} N m"
    elif k1_star is not None and k1 > k1_star:
        ok, reason = False, f"k1 = {k1:.4g} > k1* = {k1_star:.4g}: the sampled band exceeds mu, k1 climbs for ever"
    else:
        ok, reason = True, f"|sigma| band {sigma_band:.3g} rad, torque swing {tau_swing:.3g} N m"
    return Band(dt, k1, sigma_band, tau_swing, tau_reach, k1_star, ok, reason)
