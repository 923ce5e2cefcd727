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
  differences (and filter) of ``sim_core.sensors``, as extra states. stw/astw: the super-twisting term is not differentiable at
  sigma = 0, so the discrete equivalent control is used (the held torque that returns sigma
  to 0 at the next sample: one pole at z = 0, the others the sampled zero dynamics); smc: u = -(K/phi) sigma at the
  current K; rise: the linear part, nu_dot = (ks + 1) alpha2 sigma (beta sign(sigma)
  dropped); lqr: tau = -K x.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from . import layout as Lo
from .actuator import actuate
from .config import pack
from .controllers import CONTROLLERS, lqr, rise, smc
from .controllers.common import sliding_variable
from .kernel import _controller_output, _controller_update
from .plant import accelerations, derive_plant, physical_plant, true_plant

SLIDING_LAWS = ("stw", "astw", "smc", "rise")
STATE_NAMES = ("theta1", "theta1_dot", "theta2_dot")
_M_INDEX = (0, 1, 3)  # measurement slots of theta1, theta1_dot, theta2_dot
_H = 1e-7  # central-difference step (rad, rad/s)
_DI_PERCENT_RANGE = (-90.0, 1000.0)  # the range of ``uncertainty.dI``


@dataclass(frozen=True)
class ZeroDynamics:
    """Zero dynamics on sigma = 0: a s^2 + b s + c = 0 with (a, b, c) = ``coefficients``."""

    coefficients: tuple[float, float, float]
    eigenvalues: tuple[complex, ...]
    stable: bool


@dataclass(frozen=True)
class Margin:
    """Inertia-uncertainty margin: the loop is stable iff dI < ``dI_max`` (kg m^2).

    ``percent`` is 100 dI_max / I_model; both None when no dI stabilises, or when every
    dI up to the key's range does (``unbounded``). ``key_limit`` states it on the key
    ``uncertainty.dI`` (% of the configured I): an upper bound with ``uncertainty.target``
    = plant, a lower bound with = model (the model's I is then the one scaled)."""

    dI_max: float | None
    percent: float | None
    dI: float
    dI_percent: float
    stable: bool
    method: str
    unbounded: bool = False
    note: str = ""
    key_limit: str = ""


@dataclass(frozen=True)
class Analysis:
    """Everything :func:`analyse` finds for one configuration."""

    controller: str
    I_model: float
    I_true: float
    i2: float
    m0_model: float
    m0_true: float
    g: float
    alpha1: float | None
    jacobian: np.ndarray | None
    jacobian_method: str
    eigenvalues: tuple[complex, ...]
    zero_dynamics: ZeroDynamics | None
    margin: Margin | None
    dt: float
    sampled_law: str
    linear_law_eigenvalues: tuple[complex, ...]
    discrete_poles: tuple[complex, ...]
    notes: tuple[str, ...] = field(default_factory=tuple)
    sigma_input_gain: float | None = None

    @property
    def stable(self) -> bool:
        """Continuous closed loop stable (the sigma eigenvalue at 0 of the equivalent control excepted)."""
        if self.zero_dynamics is not None:
            return self.zero_dynamics.stable
        return _hurwitz(self.eigenvalues)

    @property
    def discrete_stable(self) -> bool:
        """Every sampled-loop pole strictly inside the unit circle (False when there is no sampled loop)."""
        return bool(self.discrete_poles) and all(abs(z) < 1.0 for z in self.discrete_poles)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form; complex numbers as ``{"re": .., "im": ..}``."""
        zd = self.zero_dynamics
        mg = self.margin
        return {
            "controller": self.controller,
            "plant": {
                "I_model": self.I_model,
                "I_true": self.I_true,
                "i2": self.i2,
                "m0_model": self.m0_model,
                "m0_true": self.m0_true,
                "g": self.g,
            },
            "alpha1": self.alpha1,
            "sigma_input_gain": self.sigma_input_gain,
            "state": list(STATE_NAMES),
            "jacobian": None if self.jacobian is None else [[float(v) for v in row] for row in self.jacobian],
            "jacobian_method": self.jacobian_method,
            "eigenvalues": _cjson(self.eigenvalues),
            "stable": self.stable,
            "zero_dynamics": None
            if zd is None
            else {
                "equation": "(dI - alpha1) s^2 - (1 + alpha1 m0_model g) s - m0_true g = 0",
                "coefficients": list(zd.coefficients),
                "eigenvalues": _cjson(zd.eigenvalues),
                "stable": zd.stable,
            },
            "margin": None
            if mg is None
            else {
                "dI_max": _finite(mg.dI_max),
                "percent_of_I_model": _finite(mg.percent),
                "dI": mg.dI,
                "dI_percent": mg.dI_percent,
                "stable": mg.stable,
                "unbounded": mg.unbounded,
                "method": mg.method,
                "note": mg.note,
                "key_limit": mg.key_limit,
            },
            "dt": self.dt,
            "sampled_law": self.sampled_law,
            "linear_law_eigenvalues": _cjson(self.linear_law_eigenvalues),
            "discrete_poles": _cjson(self.discrete_poles),
            "discrete_stable": self.discrete_stable,
            "notes": list(self.notes),
        }


# ------------------------------------------------------------------ helpers
def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _cjson(values: tuple[complex, ...]) -> list[dict[str, float]]:
    return [{"re": float(z.real), "im": float(z.imag)} for z in values]


def _sorted(values: np.ndarray) -> tuple[complex, ...]:
    return tuple(complex(z) for z in sorted(np.asarray(values, dtype=complex), key=lambda z: (z.real, z.imag)))


def _hurwitz(values: tuple[complex, ...]) -> bool:
    return all(z.real < 0.0 for z in values)


def _upright_params(cfg: Mapping[str, Any]) -> np.ndarray:
    """The kernel's parameter vector with external disturbances (push, D, constant torque) off."""
    p = pack(cfg)
    p[Lo.P_PUSH_T] = math.inf
    p[Lo.P_D_ON] = 0.0
    p[Lo.P_EXT_TORQUE] = 0.0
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


def _actuator_gains(p: np.ndarray) -> tuple[float, float, float]:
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

    a_cmd, a_true, a_meas = _actuator_gains(p)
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


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (Ad, Bd) of x_dot = A x + B tau at period ``dt`` (s)."""
    n = A.shape[0]
    m = B.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = A
    big[:n, n:] = B
    e = expm_small(big * dt)
    return e[:n, :n], e[:n, n:]


def expm_small(M: np.ndarray) -> np.ndarray:
    """exp(M) by scaling and squaring with an 18-term Taylor series (to rounding for these
    few-state loops; scipy's expm costs ~20 ms a call on a loaded machine)."""
    norm = float(np.abs(M).sum(axis=0).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    X = M / 2.0**squarings
    term = np.eye(M.shape[0])
    out = term.copy()
    for k in range(1, 19):
        term = term @ X / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


@dataclass(frozen=True)
class SensorModel:
    """The testbed's linear part: speeds by backward difference over dt, then the first-order
    filter of gain ``a`` = dt / (velocity_tau + dt) (1: raw difference). Noise and
    quantisation are left out (they do not enter a linearisation)."""

    a: float


def sensor_model(cfg: Mapping[str, Any]) -> SensorModel | None:
    """None for ideal sensors, else the testbed's differentiation and filter."""
    if cfg["sensors.mode"] == "ideal":
        return None
    dt = float(cfg["sim.dt"])
    return SensorModel(a=dt / (float(cfg["sensors.velocity_tau"]) + dt))


def sampled_loop(
    A: np.ndarray, B: np.ndarray, law: LinearLaw, dt: float, sensors: SensorModel | None = None
) -> np.ndarray:
    """One control period of the sampled loop: ZOH plant, law held, controller states by forward Euler.

    Ideal sensors: state [x, xc] with x = [theta1, theta1_dot, theta2_dot]. Testbed sensors:
    state [x, p1, e2, v1, v2, xc] with p1 the previous measured theta1, e2 = theta2_k -
    theta2_{k-1} and v the previous speed estimates, as ``sim_core.sensors.measure`` keeps
    them (the wheel angle itself drops out). With ``law.sigma_row`` set, the discrete equivalent control tau_k = -(c Ad m_k)/(c Bd)
    (sigma_{k+1} = 0 with ideal sensors: one pole at z = 0, the others the sampled zero dynamics)."""
    Ad, Bd = zoh(A, B, dt)
    n = law.Lc.shape[0]
    km = law.Km if law.sigma_row is None else equivalent_control_gain(Ad, Bd, law.sigma_row)
    if sensors is None:
        top = np.hstack([Ad - Bd @ (km + law.Kt), -Bd @ law.Kc])
        bottom = np.hstack([dt * law.Lm, np.eye(n) + dt * law.Lc])
        return np.vstack([top, bottom])
    # the wheel angle's increment over one period, theta2_{k+1} - theta2_k, from the 4-state ZOH
    idx = [0, 1, 3]
    A4 = np.zeros((4, 4))
    A4[np.ix_(idx, idx)] = A
    A4[2, 3] = 1.0
    B4 = np.zeros((4, 1))
    B4[idx, :] = B
    Ad4, Bd4 = zoh(A4, B4, dt)
    N = 7 + n
    a = sensors.a
    # the measurement m_k = [theta1, v1_new, v2_new] as rows over the state
    M = np.zeros((3, N))
    M[0, 0] = 1.0
    M[1, 0], M[1, 3], M[1, 5] = a / dt, -a / dt, 1.0 - a
    M[2, 4], M[2, 6] = a / dt, 1.0 - a
    X = np.zeros((3, N))  # the true [theta1, theta1_dot, theta2_dot]
    X[0:3, 0:3] = np.eye(3)
    C = np.zeros((n, N))
    C[:, 7:] = np.eye(n)
    tau = -km @ M - law.Kt @ X - law.Kc @ C  # 1 x N
    F = np.zeros((N, N))
    F[0:3, 0:3] = Ad
    F[0:3, :] += Bd @ tau
    F[3, 0] = 1.0  # p1 <- theta1_k
    F[4, 0:3] = Ad4[2, idx]  # e2 <- theta2_{k+1} - theta2_k
    F[4, :] += Bd4[2, 0] * tau[0]
    F[5, :] = M[1]  # v1 <- the new estimate
    F[6, :] = M[2]
    F[7:, :] = C + dt * (law.Lm @ M + law.Lc @ C)
    return F


def zero_dynamics(alpha1: float, dI: float, m0_model_g: float, m0_true_g: float) -> ZeroDynamics:
    """Closed form on sigma = 0: (dI - alpha1) s^2 - (1 + alpha1 m0_m g) s - m0_t g = 0.

    ``alpha1`` (s), ``dI`` = I_true - I_model (kg m^2), m0 g in N m."""
    coeffs = (dI - alpha1, -(1.0 + alpha1 * m0_model_g), -m0_true_g)
    roots = np.roots(coeffs) if any(coeffs) else np.array([])
    eig = _sorted(roots)
    a, b, c = -coeffs[0], -coeffs[1], -coeffs[2]
    # dI = alpha1 exactly: sigma's relative degree drops (no equivalent control): not stable
    stable = (a > 0 and b > 0 and c > 0) or (a < 0 and b < 0 and c < 0)
    return ZeroDynamics(coeffs, eig, bool(stable))


def _zero_dynamics_margin(alpha1: float, dI: float, I_model: float, b: float, c: float) -> Margin:
    """dI < alpha1 when 1 + alpha1 m0_m g > 0 and m0_t g > 0 (closed form)."""
    pct = 100.0 * dI / I_model
    lo = _DI_PERCENT_RANGE[0] / 100.0 * I_model
    hi = _DI_PERCENT_RANGE[1] / 100.0 * I_model
    if b > 0 and c > 0:
        if alpha1 <= lo:
            return Margin(None, None, dI, pct, False, "closed form", note="alpha1 below the range of uncertainty.dI")
        return Margin(alpha1, 100.0 * alpha1 / I_model, dI, pct, dI < alpha1, "closed form", note="dI < alpha1")
    if b < 0 and c < 0:
        return Margin(
            None, None, dI, pct, dI > alpha1, "closed form", unbounded=alpha1 < hi, note="stable iff dI > alpha1"
        )
    return Margin(None, None, dI, pct, False, "closed form", note="unstable for every dI (m0 g and 1 + alpha1 m0 g)")


def _lqr_margin(cfg: Mapping[str, Any], p: np.ndarray, K: np.ndarray, dI: float) -> Margin:
    """Largest dI up to which A(dI) - B(dI) K stays Hurwitz, from dI = 0, by scan and bisection."""
    model = derive_plant(dict(cfg))
    pct = 100.0 * dI / model.I

    def stable(d: float) -> bool:
        A, B = _exact_lqr_plant(cfg, p, model.I + d)
        return _hurwitz(_sorted(np.linalg.eigvals(A - B @ K)))

    method = "scan and bisection of eig(A - B K) over dI"
    if not stable(0.0):
        return Margin(None, None, dI, pct, False, method, note="unstable at dI = 0")
    hi_end = _DI_PERCENT_RANGE[1] / 100.0 * model.I
    lo = 0.0
    for d in np.linspace(0.0, hi_end, 401)[1:]:
        if not stable(float(d)):
            hi = float(d)
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if stable(mid):
                    lo = mid
                else:
                    hi = mid
            return Margin(hi, 100.0 * hi / model.I, dI, pct, stable(dI), method)
        lo = float(d)
    return Margin(None, None, dI, pct, stable(dI), method, unbounded=True, note="stable up to dI = 1000 %")


def _exact_lqr_plant(cfg: Mapping[str, Any], p: np.ndarray, I_true: float) -> tuple[np.ndarray, np.ndarray]:
    """lqr.linearised of the true plant with inertia ``I_true`` (kg m^2), the wheel friction's
    slope and the actuator (gains read from the kernel's parameter vector ``p``) folded in."""
    plant = true_plant(dict(cfg))
    A, B = lqr.linearised(type(plant)(I=I_true, i2=plant.i2, m0=plant.m0, g=plant.g))
    slope = float(cfg["plant.b_wheel"]) + float(cfg["plant.fc_wheel"]) / float(cfg["plant.fc_speed"])
    a_cmd, a_true, a_meas = _actuator_gains(p)
    # ideal sensors: tau_w = a_cmd tau_cmd + (a_true + a_meas - slope) theta2_dot
    A = A + B @ np.array([[0.0, 0.0, a_true + a_meas - slope]])
    return A, B * a_cmd


def _key_limit(cfg: Mapping[str, Any], dI_max: float | None) -> str:
    """The margin as a bound on the key ``uncertainty.dI`` (% of the configured I)."""
    if dI_max is None:
        return ""
    I_conf = physical_plant(dict(cfg)).I
    if cfg.get("uncertainty.target", "plant") == "model":  # I_true - I_conf (1 + x) < dI_max
        return f"uncertainty.dI > {-100.0 * dI_max / I_conf:.4g} % (uncertainty.target = model)"
    return f"uncertainty.dI < {100.0 * dI_max / I_conf:.4g} % (uncertainty.target = plant)"


# ------------------------------------------------------------------ entry point
def analyse(cfg: Mapping[str, Any], controller_state: np.ndarray | None = None) -> Analysis:
    """Stability analysis of a resolved configuration (``sim_core.config.resolve``).

    ``controller_state``: the live controller state (e.g. SMC's current K); default the
    state at t = 0."""
    cfg = dict(cfg)
    name = cfg["controller.name"]
    info = CONTROLLERS[name]
    model = derive_plant(cfg)
    plant = true_plant(cfg)
    dt = float(cfg["sim.dt"])
    p = _upright_params(cfg)
    A, B = plant_linearisation(p)
    c0 = info.initial_state(cfg) if controller_state is None else np.asarray(controller_state, dtype=np.float64)
    dI = plant.I - model.I
    notes = ["sensors taken as ideal: noise, quantisation and differentiation delays are not modelled"]
    zd: ZeroDynamics | None = None
    margin: Margin | None = None
    alpha1: float | None = None
    keq = np.zeros((1, 3))
    J: np.ndarray | None = None
    sigma_gain: float | None = None
    degenerate = False
    if name in SLIDING_LAWS:
        alpha1 = float(cfg[f"controller.{name}.alpha1"])
        c_row = sigma_gradient(p)
        cB = float((c_row @ B)[0, 0])
        sigma_gain = cB * _actuator_gains(p)[0] * float(p[Lo.P_THETA])
        degenerate = abs(cB) <= 1e-12 * float(np.abs(c_row).sum() * np.abs(B).sum())
        if degenerate:
            sigma_gain = 0.0
            method = "none: sigma_dot does not depend on the torque here (c B = 0), no equivalent control"
            notes.append("dI = alpha1: the torque does not reach sigma_dot (its relative degree drops)")
        else:
            keq = equivalent_control_gain(A, B, c_row)
            J = A - B @ keq
            method = "numerical, equivalent control (sigma_dot = 0 along the true plant)"
        if sigma_gain < 0 and not degenerate:
            notes.append(
                "d(sigma_dot)/du < 0: beyond dI = alpha1 the input gain of sigma changes sign,"
                " so the law pushes sigma away from 0 instead of towards it"
            )
        zd = zero_dynamics(alpha1, dI, model.m0 * model.g, plant.m0 * plant.g)
        margin = _zero_dynamics_margin(alpha1, dI, model.I, 1.0 + alpha1 * model.m0 * model.g, plant.m0 * plant.g)
        margin = replace(margin, key_limit=_key_limit(cfg, margin.dI_max))
        if not degenerate:
            notes.append(
                "the equivalent control holds sigma: one Jacobian eigenvalue is 0, the others are the zero dynamics"
            )
    law = linear_law(cfg, p, c0, keq)
    if name == "lqr":
        K = p[Lo.P_C0 : Lo.P_C0 + 3].reshape(1, 3)
        Ae, Be = _exact_lqr_plant(cfg, p, plant.I)
        J = Ae - Be @ K
        method = "exact, A - B K of the true plant"
        margin = _lqr_margin(cfg, p, K, dI)
        margin = replace(margin, key_limit=_key_limit(cfg, margin.dI_max))
    elif name == "none":
        J = A - B @ law.Kx
        method = "open loop (no controller; the motor's back-EMF kept)"
    sensors = sensor_model(cfg)
    if degenerate and name in ("stw", "astw"):
        linear_eig: tuple[complex, ...] = ()
        poles: tuple[complex, ...] = ()
    else:
        linear_eig = _sorted(np.linalg.eigvals(closed_loop(A, B, law)))
        poles = _sorted(np.linalg.eigvals(sampled_loop(A, B, law, dt, sensors)))
    if sensors is not None:
        notes[0] = (
            "sampled loop with the testbed's speed estimates (backward difference and filter);"
            " noise and quantisation are not modelled; the continuous Jacobian takes the sensors as ideal"
        )
    return Analysis(
        controller=name,
        I_model=model.I,
        I_true=plant.I,
        i2=plant.i2,
        m0_model=model.m0,
        m0_true=plant.m0,
        g=plant.g,
        alpha1=alpha1,
        jacobian=J,
        jacobian_method=method,
        eigenvalues=() if J is None else _sorted(np.linalg.eigvals(J)),
        zero_dynamics=zd,
        margin=margin,
        dt=dt,
        sampled_law=law.text,
        linear_law_eigenvalues=linear_eig,
        discrete_poles=poles,
        notes=tuple(notes),
        sigma_input_gain=sigma_gain,
    )
