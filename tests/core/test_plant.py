"""The plant (22) against independent oracles: energy, momentum, scipy's DOP853, Lemma 1."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim_core import Simulation
from sim_core.config.values import resolve
from sim_core.engine.layout import L
from sim_core.model.plant import PlantParams, derive_plant, energy, momentum_z1

from .helpers import col, run

OPEN_LOOP = {"controller.name": "none", "init.theta1": 0.3, "init.theta1_dot": -0.4, "init.theta2_dot": 5.0}


def test_energy_is_conserved_open_loop() -> None:
    sim = run({**OPEN_LOOP, "sim.dt": 0.002, "sim.substeps": 4}, duration=5.0)
    pp = sim.plant
    e = np.array(
        [
            energy(pp, a, b, c)
            for a, b, c in zip(col(sim, "theta1"), col(sim, "theta1_dot"), col(sim, "theta2_dot"), strict=True)
        ]
    )
    scale = pp.m0 * pp.g
    assert np.max(np.abs(e - e[0])) / scale < 1e-9


def test_momentum_z1_obeys_its_law_under_any_torque() -> None:
    # dz1/dt = m0 g sin(theta1) whatever tau is (here the ASTW acts with a large torque).
    sim = run({"controller.name": "astw", "sim.dt": 1e-3}, duration=3.0)
    pp = sim.plant
    t = col(sim, "t")
    z1 = np.array([momentum_z1(pp, a, b) for a, b in zip(col(sim, "theta1_dot"), col(sim, "theta2_dot"), strict=True)])
    rhs = pp.m0 * pp.g * np.sin(col(sim, "theta1"))
    # Trapezoid integral of the right-hand side against z1's change over each interval.
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rhs[1:] + rhs[:-1]) * np.diff(t))])
    assert np.max(np.abs((z1 - z1[0]) - integral)) < 1e-5 * max(1.0, np.max(np.abs(z1)))
    assert np.max(np.abs(col(sim, "tau"))) > 1.0  # the torque really was large


def _rhs(pp: PlantParams, tau: float, q1: float) -> Callable[[float, np.ndarray], list[float]]:
    def f(_t: float, y: np.ndarray) -> list[float]:
        th1, th1d, _th2, th2d = y
        th1dd = (pp.m0 * pp.g * math.sin(th1) + q1 - tau) / pp.I
        return [th1d, th1dd, th2d, tau / pp.i2 - th1dd]

    return f


@pytest.mark.parametrize("ext_torque", [0.0, 0.05])
def test_rk4_agrees_with_dop853_over_5_s(ext_torque: float) -> None:
    over = {**OPEN_LOOP, "sim.dt": 1e-3, "disturbance.ext_torque": ext_torque, "sim.theta1_limit": 1e3}
    sim = Simulation(over)
    y0 = sim.x.copy()
    t_eval = np.linspace(0.0, 5.0, 51)
    ref = solve_ivp(
        _rhs(sim.plant, 0.0, ext_torque), (0.0, 5.0), y0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t_eval
    ).y
    got = []
    for t in t_eval:
        sim.step(round(t / 1e-3) - sim.k)
        got.append(sim.x.copy())
    got_arr = np.array(got).T
    assert np.max(np.abs(got_arr[0] - ref[0])) < 1e-6  # theta1
    assert np.max(np.abs(got_arr[2] - ref[2])) < 1e-6  # theta2
    assert np.max(np.abs(got_arr[0] - y0[0])) > 0.1  # it really moved


def test_torque_is_held_over_each_control_period() -> None:
    # Closed loop at 6 ms: each logged interval, integrated by DOP853 with the logged torque
    # held, must land on the next logged state.
    sim = run({"controller.name": "lqr", "sim.dt": 0.006, "init.theta1": 0.2}, duration=0.6)
    pp = sim.plant
    log = sim.log
    worst = 0.0
    for k in range(0, log.shape[0] - 1, 7):
        y0 = log[k, [L["theta1"], L["theta1_dot"], L["theta2"], L["theta2_dot"]]]
        sol = solve_ivp(
            _rhs(pp, float(log[k, L["tau"]]), 0.0), (0.0, 0.006), y0, method="DOP853", rtol=1e-12, atol=1e-12
        )
        nxt = log[k + 1, [L["theta1"], L["theta1_dot"], L["theta2"], L["theta2_dot"]]]
        worst = max(worst, float(np.max(np.abs(sol.y[:, -1] - nxt) / (1.0 + np.abs(nxt)))))
    assert worst < 1e-8
    assert np.ptp(log[:, L["tau"]]) > 0.1  # the torque changed from step to step


def test_plant_parameters_derive_from_physics() -> None:
    cfg = resolve(
        {
            "plant.m": 2.0,
            "plant.l": 0.1,
            "plant.i1": 0.01,
            "plant.M": 0.5,
            "plant.L1": 0.2,
            "plant.wheel_r_outer": 0.1,
            "plant.wheel_r_inner": 0.05,
        }
    )
    pp = derive_plant(cfg)
    assert pp.I == pytest.approx(2.0 * 0.01 + 0.5 * 0.04 + 0.01)
    assert pp.m0 == pytest.approx(2.0 * 0.1 + 0.5 * 0.2)
    assert pp.i2 == pytest.approx(0.5 * 0.5 * (0.01 + 0.0025))
    direct = derive_plant(resolve({"plant.I": 0.7, "plant.i2": 0.02, "plant.m0": 0.3}))
    assert (direct.I, direct.i2, direct.m0) == (0.7, 0.02, 0.3)


def test_lemma1_change_of_control_linearises_the_wheel() -> None:
    # Theta and Upsilon against the matrix formulas of Lemma 1, and theta2_ddot = u.
    pp = derive_plant(resolve({}))
    m11, m12, m21, m22 = pp.I + pp.i2, pp.i2, pp.i2, pp.i2
    assert pp.Theta == pytest.approx(m22 - m21 * m12 / m11, rel=1e-14)
    rng = np.random.default_rng(0)
    for th1, u in zip(rng.uniform(-1.5, 1.5, 5), rng.uniform(-50, 50, 5), strict=True):
        h1 = -pp.m0 * pp.g * math.sin(th1)
        upsilon = 0.0 - m21 * h1 / m11
        assert pp.upsilon_gain * math.sin(th1) == pytest.approx(upsilon, rel=1e-12, abs=1e-15)
        tau = pp.Theta * u + upsilon
        M = np.array([[m11, m12], [m21, m22]])
        acc = np.linalg.solve(M, [pp.m0 * pp.g * math.sin(th1), tau])
        assert acc[1] == pytest.approx(u, rel=1e-9)
        # (33): theta1_ddot = (m0 g sin(theta1) - i2 u) / (I + i2)
        assert acc[0] == pytest.approx((pp.m0 * pp.g * math.sin(th1) - pp.i2 * u) / (pp.I + pp.i2), rel=1e-9)


def test_simulation_plant_theta_is_remark7s() -> None:
    assert derive_plant(resolve({})).Theta == pytest.approx(0.0092, rel=0.01)


def test_wheel_friction_dissipates_energy_but_not_momentum_z1() -> None:
    # Friction acts between body and wheel: internal, so dz1/dt = m0 g sin(theta1) still holds,
    # while the energy falls at the rate b theta2_dot^2 (+ Coulomb's share).
    sim = run({**OPEN_LOOP, "plant.b_wheel": 2e-3, "plant.fc_wheel": 1e-3, "sim.dt": 1e-3}, duration=2.0)
    pp = sim.plant
    t, th1, th1d, th2d = (col(sim, c) for c in ("t", "theta1", "theta1_dot", "theta2_dot"))
    e = np.array([energy(pp, a, b, c) for a, b, c in zip(th1, th1d, th2d, strict=True)])
    assert np.all(np.diff(e) < 0)
    loss = np.sum((2e-3 * th2d**2 + 1e-3 * np.tanh(th2d / 0.05) * th2d)[:-1] * np.diff(t))
    assert e[0] - e[-1] == pytest.approx(loss, rel=2e-3)
    z1 = np.array([momentum_z1(pp, a, b) for a, b in zip(th1d, th2d, strict=True)])
    rhs = pp.m0 * pp.g * np.sin(th1)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rhs[1:] + rhs[:-1]) * np.diff(t))])
    assert np.max(np.abs((z1 - z1[0]) - integral)) < 1e-6
