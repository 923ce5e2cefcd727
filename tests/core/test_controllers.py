"""Each control law against the paper's formulas evaluated by hand at given states."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from sim_core import Simulation
from sim_core.controllers.lqr import linearised
from sim_core.engine.layout import P_C0, L

from .helpers import col, run

STATE = {"init.theta1": 0.3, "init.theta1_dot": -0.7, "init.theta2_dot": 12.0}
DT = 1e-3


def _sigma(sim: Simulation, alpha1: float, th1: float, th1d: float, th2d: float) -> tuple[float, float]:
    """sigma of (31) and theta1d of (26), computed here from the model by hand."""
    m = sim.model
    z1 = (m.I + m.i2) * th1d + m.i2 * th2d
    ref = -math.atan(z1)
    ref_dot = -m.m0 * m.g * math.sin(th1) / (1.0 + z1 * z1)
    return (ref - th1) + alpha1 * (ref_dot - th1d), ref


def _row(sim: Simulation, k: int) -> dict[str, float]:
    return {name: float(sim.log[k, i]) for name, i in L.items()}


def _state(r: dict[str, float]) -> tuple[float, float, float]:
    return r["theta1"], r["theta1_dot"], r["theta2_dot"]


def test_stw_law_6_7() -> None:
    gains = {"controller.stw.alpha1": 0.08, "controller.stw.k1": 30.0, "controller.stw.k2": 4.0}
    sim = Simulation({"controller.name": "stw", **STATE, **gains, "sim.dt": DT})
    sim.step(2)
    r0, r1 = _row(sim, 0), _row(sim, 1)
    s0, ref0 = _sigma(sim, 0.08, *_state(r0))
    assert r0["sigma"] == pytest.approx(s0, rel=1e-12)
    assert r0["theta1d"] == pytest.approx(ref0, rel=1e-12)
    u0 = -30.0 * math.sqrt(abs(s0)) * math.copysign(1.0, s0) + 0.0
    assert r0["u"] == pytest.approx(u0, rel=1e-12)
    m = sim.model
    tau0 = m.Theta * u0 + m.upsilon_gain * math.sin(r0["theta1"])
    assert r0["tau"] == pytest.approx(tau0, rel=1e-12)
    # w advanced by forward Euler: w1 = w0 - dt k2 sign(sigma0)
    assert r1["w"] == pytest.approx(-DT * 4.0 * math.copysign(1.0, s0), rel=1e-12)
    s1, _ = _sigma(sim, 0.08, *_state(r1))
    assert r1["u"] == pytest.approx(-30.0 * math.sqrt(abs(s1)) * math.copysign(1.0, s1) + r1["w"], rel=1e-12)


def test_astw_law_20_21_29_30() -> None:
    g = {
        "controller.astw.alpha1": 0.05,
        "controller.astw.k1_0": 50.0,
        "controller.astw.omega1": 105.0,
        "controller.astw.gamma1": 57.0,
        "controller.astw.eps": 0.01,
        "controller.astw.mu": 1e-4,
        "controller.astw.km": 0.1,
    }
    sim = Simulation({"controller.name": "astw", **STATE, **g, "sim.dt": DT})
    sim.step(2)
    r0, r1 = _row(sim, 0), _row(sim, 1)
    s0, _ = _sigma(sim, 0.05, *_state(r0))
    assert r0["k1"] == 50.0
    assert r0["k2"] == pytest.approx(2 * 0.01 * 50.0)  # (21)
    assert r0["u"] == pytest.approx(-50.0 * math.sqrt(abs(s0)) * math.copysign(1.0, s0), rel=1e-12)
    # (20): |sigma| > mu and k1 > km, so k1 grows by dt omega1 sqrt(gamma1/2)
    assert abs(s0) > 1e-4
    assert r1["k1"] == pytest.approx(50.0 + DT * 105.0 * math.sqrt(57.0 / 2.0), rel=1e-12)
    # (30): w1 = -dt k2(0) sign(sigma0)
    assert r1["w"] == pytest.approx(-DT * 2 * 0.01 * 50.0 * math.copysign(1.0, s0), rel=1e-12)


def test_change_of_control_can_be_overridden_as_gains() -> None:
    sim = Simulation(
        {"controller.name": "astw", **STATE, "controller.astw.Theta": 0.795, "controller.astw.Upsilon": 1.48}
    )
    sim.step(1)
    r = _row(sim, 0)
    assert r["Theta"] == 0.795
    assert r["tau"] == pytest.approx(0.795 * r["u"] + 1.48 * math.sin(r["theta1"]), rel=1e-12)


def test_smc_law_tanh_and_adaptive_gain() -> None:
    g = {
        "controller.smc.alpha1": 0.05,
        "controller.smc.k1_0": 80.0,
        "controller.smc.gamma": 300.0,
        "controller.smc.phi": 0.02,
        "controller.smc.mu": 1e-3,
    }
    sim = Simulation({"controller.name": "smc", **STATE, **g, "sim.dt": DT})
    sim.step(2)
    r0, r1 = _row(sim, 0), _row(sim, 1)
    s0, _ = _sigma(sim, 0.05, *_state(r0))
    assert r0["u"] == pytest.approx(-80.0 * math.tanh(s0 / 0.02), rel=1e-12)
    assert r1["k1"] == pytest.approx(80.0 + DT * 300.0 * abs(s0), rel=1e-12)


def test_rise_law() -> None:
    g = {
        "controller.rise.alpha1": 0.05,
        "controller.rise.ks": 10.0,
        "controller.rise.alpha2": 2.0,
        "controller.rise.beta": 7.0,
    }
    sim = Simulation({"controller.name": "rise", **STATE, **g, "sim.dt": DT})
    sim.step(2)
    r0, r1 = _row(sim, 0), _row(sim, 1)
    s0, _ = _sigma(sim, 0.05, *_state(r0))
    s1, _ = _sigma(sim, 0.05, *_state(r1))
    assert r0["u"] == pytest.approx(0.0, abs=1e-15)  # (ks+1)(sigma(0) - sigma(0)) + 0
    nu1 = DT * (11.0 * 2.0 * s0 + 7.0 * math.copysign(1.0, s0))
    assert r1["u"] == pytest.approx(-(11.0 * (s1 - s0) + nu1), rel=1e-10)


def test_lqr_gain_solves_the_riccati_recursion() -> None:
    sim = Simulation({"controller.name": "lqr", "sim.dt": 0.006, "init.theta1": 0.1})
    K = sim._p[P_C0 : P_C0 + 3].copy()
    A, B = linearised(sim.model)
    # Independent: ZOH by the matrix exponential and the Riccati recursion iterated to a fixed point.
    n = 3
    Mexp = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * 0.006)
    Ad, Bd = Mexp[:n, :n], Mexp[:n, n:]
    Q, R = np.diag([100.0, 1.0, 1e-3]), np.array([[1.0]])
    P = Q.copy()
    for _ in range(20000):
        P = Q + Ad.T @ P @ Ad - Ad.T @ P @ Bd @ np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    K_ref = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad).reshape(3)
    assert np.allclose(K, K_ref, rtol=1e-6)
    assert np.all(np.abs(np.linalg.eigvals(Ad - Bd @ K.reshape(1, 3))) < 1.0)
    sim.run(5.0)
    assert abs(col(sim, "theta1")[-1]) < 0.01  # from 0.1 rad


def test_adaptation_law_grows_outside_mu_shrinks_inside_never_below_km() -> None:
    sim = run({"controller.name": "astw", "controller.astw.mu": 1e-3}, duration=10.0)
    k1, sigma = col(sim, "k1"), col(sim, "sigma")
    km = 0.1
    dk = np.diff(k1)
    above = k1[:-1] > km
    outside = np.abs(sigma[:-1]) > 1e-3
    inside = np.abs(sigma[:-1]) < 1e-3
    assert np.all(dk[above & outside] > 0)
    assert np.all(dk[above & inside] < 0)
    assert np.count_nonzero(above & outside) > 100 and np.count_nonzero(above & inside) > 100
    assert np.min(k1) >= km


def test_plain_euler_without_projection_lets_k1_fall_below_km() -> None:
    # The documented discrete-time pitfall: at 6 ms one decrement exceeds km.
    over = {"controller.name": "astw", "sim.dt": 0.006, "controller.astw.mu": 1e-3}
    projected = run(over, duration=10.0)
    plain = run({**over, "controller.astw.projection": False}, duration=10.0)
    assert np.min(col(projected, "k1")) >= 0.1
    assert np.min(col(plain, "k1")) < 0.0
