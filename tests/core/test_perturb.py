"""The held push by mouse (``perturb.force`` at ``perturb.height``) against independent oracles."""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from sim_core import Simulation
from sim_core.engine.simulation import replay

from .helpers import col

OPEN = {"controller.name": "none", "plant.b_wheel": 0.0, "init.theta1": 0.02, "sim.dt": 0.002, "sim.substeps": 4}


def test_held_force_moves_theta1_as_scipy_integrates_it() -> None:
    # open loop, no friction: I theta1'' = m0 g sin(theta1) + F h cos(theta1) while held
    force, height = 1.5, 0.2
    sim = Simulation(OPEN)
    sim.step(100)  # 0.2 s free
    k_on = sim.k
    sim.hold_push(force, height)
    sim.step(150)  # 0.3 s held
    k_off = sim.k
    sim.hold_push(0.0)
    sim.step(100)
    pp = sim.plant
    t = col(sim, "t")

    def rhs(tt: float, y: np.ndarray) -> list[float]:
        f = force if t[k_on] <= tt < t[k_off] else 0.0
        return [y[1], (pp.m0 * pp.g * math.sin(y[0]) + f * height * math.cos(y[0])) / pp.I]

    y0 = [float(col(sim, "theta1")[0]), float(col(sim, "theta1_dot")[0])]
    pieces = [(0, k_on), (k_on, k_off), (k_off, sim.k - 1)]
    ref = []
    for a, b in pieces:
        sol = solve_ivp(rhs, (t[a], t[b]), y0, method="DOP853", rtol=1e-11, atol=1e-13, t_eval=t[a : b + 1])
        ref.append(sol.y[0][:-1] if b != sim.k - 1 else sol.y[0])
        y0 = [float(sol.y[0][-1]), float(sol.y[1][-1])]
    expected = np.concatenate(ref)
    got = col(sim, "theta1")
    assert np.max(np.abs(got - expected)) < 1e-7
    # and the force made a difference an unperturbed run does not show
    free = Simulation(OPEN)
    free.step(sim.k)
    assert np.max(np.abs(got - col(free, "theta1"))) > 1e-3


def test_held_force_is_logged_in_push_force_and_disturbance() -> None:
    sim = Simulation(OPEN)
    sim.step(10)
    sim.hold_push(-2.5, 0.3)
    sim.step(20)
    sim.hold_push(0.0)
    sim.step(10)
    push = col(sim, "push_force")
    assert np.all(push[:10] == 0.0) and np.all(push[10:30] == -2.5) and np.all(push[30:] == 0.0)
    th1 = col(sim, "theta1")
    np.testing.assert_allclose(col(sim, "disturbance")[10:30], -2.5 * 0.3 * np.cos(th1[10:30]), rtol=1e-12)
    assert [e.kind for e in sim.events] == ["push", "push"]


def test_replay_repeats_a_held_push_exactly_and_a_reset_releases_it() -> None:
    sim = Simulation({"controller.name": "astw"})
    sim.step(250)
    sim.hold_push(3.0, 0.15)
    sim.step(40)
    sim.hold_push(4.5)
    sim.step(40)
    sim.hold_push(0.0)
    sim.step(200)
    again = replay(sim.replay_document())
    assert np.array_equal(again.log, sim.log, equal_nan=True)
    sim.hold_push(5.0)
    sim.reset()
    assert sim.config["perturb.force"] == 0.0
