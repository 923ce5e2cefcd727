"""The IWIP system module is today's plant (22) and today's design, number for number."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pytest

from sim_core.analysis.margin import zero_dynamics
from sim_core.config.values import pack, resolve
from sim_core.controllers import common
from sim_core.engine import layout as Lo
from sim_core.engine.layout import L
from sim_core.engine.simulation import Simulation
from sim_core.model import plant
from sim_core.systems import closed_loop
from sim_core.systems.iwip import IWIP, IWIPDesign, IWIPParams

FRICTION = {"plant.b_wheel": 0.013, "plant.fc_wheel": 0.021, "plant.fc_speed": 0.07}


def lab_vector(overrides: Mapping[str, object]) -> np.ndarray:
    """The kernel's parameter vector of today's plant with ``overrides``."""
    return pack(resolve({"controller.name": "astw", **overrides}))


def module_for(overrides: dict[str, float]) -> IWIP:
    """The IWIP module with the same friction as ``overrides``."""
    return IWIP(
        IWIPParams(
            b_wheel=overrides.get("plant.b_wheel", 0.0),
            fc_wheel=overrides.get("plant.fc_wheel", 0.0),
            fc_speed=overrides.get("plant.fc_speed", 0.05),
        )
    )


def test_parameters_are_todays_plant() -> None:
    today = plant.physical_plant(resolve({}))
    params = IWIPParams()
    assert (params.I, params.i2, params.m0, params.g) == (today.I, today.i2, today.m0, today.g)
    iwip = IWIP()
    assert iwip.theta(np.zeros(2)) == pytest.approx(today.Theta, rel=1e-15)
    assert iwip.theta(np.zeros(2)) == pytest.approx(0.0092, abs=5e-5)  # Remark 7
    q = np.array([0.3, 0.0])
    assert iwip.upsilon(q, np.zeros(2)) == pytest.approx(today.upsilon_gain * np.sin(0.3), rel=1e-15)


@pytest.mark.parametrize("overrides", [{}, FRICTION])
def test_dynamics_equal_todays_plant_to_1e_15(overrides: dict[str, float]) -> None:
    """(q1_ddot, q2_ddot) against sim_core.model.plant.accelerations (fast and full paths) over random states."""
    p_lab = lab_vector(overrides)
    iwip = module_for(overrides)
    p_sys = iwip.packed()
    rng = np.random.default_rng(17)
    for th1, th1d, th2, th2d, tau in rng.uniform(-4.0, 4.0, size=(500, 5)):
        got = iwip.compiled_accelerations(p_sys, th1, th1d, th2, th2d, tau, 0.0)
        for full in (False, True):
            if overrides and not full:
                continue  # the fast path leaves friction out by design
            want = plant.accelerations(p_lab, 0.0, th1, th1d, th2d, tau, full)
            assert abs(got[0] - want[0]) <= 1e-15 * max(1.0, abs(want[0]))
            assert abs(got[1] - want[1]) <= 1e-15 * max(1.0, abs(want[1]))


@pytest.mark.parametrize("overrides", [{}, FRICTION])
def test_rk4_equals_todays_plant_interval(overrides: dict[str, float]) -> None:
    p_lab = lab_vector(overrides)
    iwip = module_for(overrides)
    rng = np.random.default_rng(19)
    for x0 in rng.uniform(-2.0, 2.0, size=(50, 4)):
        a, b = x0.copy(), x0.copy()
        plant.rk4_interval(p_lab, a, 0.0, 0.01, 4, 0.05)
        iwip.compiled_rk4(iwip.packed(), b, 0.01, 4, 0.05, 0.0)
        assert np.abs(a - b).max() <= 1e-15 * max(1.0, np.abs(a).max())


def test_sliding_variable_is_todays_controllers() -> None:
    """sigma (31) and theta1d (26) against the compiled controllers' common.sliding_variable."""
    p_lab = lab_vector({})
    iwip = IWIP(design=IWIPDesign(alpha1=float(p_lab[Lo.P_C0])))
    d = np.zeros(Lo.N_D)
    for th1, th1d, th2, th2d in np.random.default_rng(23).uniform(-3.0, 3.0, size=(200, 4)):
        q, qd = np.array([th1, th2]), np.array([th1d, th2d])
        sigma = common.sliding_variable(p_lab, np.array([th1, th1d, th2, th2d]), d)
        assert iwip.sliding_variable(q, qd) == pytest.approx(sigma, rel=1e-13, abs=1e-15)
        assert iwip.desired(q, qd)[0] == pytest.approx(d[Lo.D_TH1D], rel=1e-14, abs=1e-16)


def test_reduced_strict_feedback_form_23_25() -> None:
    """d/dt (z1, z2, z3) along (22) equals (23)-(25) with u = theta2_ddot (the paper's reduced form)."""
    iwip = IWIP()
    for x in np.random.default_rng(29).uniform(-3.0, 3.0, size=(50, 4)):
        q, qd = x[[0, 2]], x[[1, 3]]
        a = iwip.accelerations(q, qd, 0.02)
        z = iwip.strict_feedback(q, qd)
        h = 1e-6
        ahead = iwip.strict_feedback(q + h * qd, qd + h * a)
        behind = iwip.strict_feedback(q - h * qd, qd - h * a)
        assert np.allclose((ahead - behind) / (2 * h), iwip.strict_feedback_rhs(z, a[1]), rtol=1e-7, atol=1e-8)


def test_zero_dynamics_poles_match_the_labs_analysis() -> None:
    iwip = IWIP()
    m0g = iwip.params.m0 * iwip.params.g
    lab = zero_dynamics(iwip.design.alpha1, 0.0, m0g, m0g)
    ours = sorted(e.real for e in iwip.zero_dynamics_poles() if e != 0)  # (the lab leaves the cyclic wheel angle out)
    assert sorted(e.real for e in lab.eigenvalues) == pytest.approx(ours, rel=1e-12)


@pytest.mark.integration  # compiles the systems' loop: several s
def test_the_standalone_closed_loop_reproduces_the_labs_kernel() -> None:
    """The systems' ASTW loop on the IWIP against today's kernel (ideal sensors, 1 ms, one RK4
    substep, no torque limit): to rounding until sliding begins (about 1 s), k1 identical over 2 s."""
    cfg = {
        "controller.name": "astw",
        "sensors.mode": "ideal",
        "sim.dt": 1e-3,
        "sim.substeps": 1,
        "init.theta1": 0.1,
        "actuator.tau_max": float("inf"),
    }
    sim = Simulation(cfg)
    sim.run(2.0)
    lab = sim.log
    mine = closed_loop.simulate(IWIP(), (0.1, 0.0, 0.0, 0.0), 2.0)
    n = len(lab)
    assert n == 2000 and mine[:n, 0] == pytest.approx(lab[:, L["t"]], abs=1e-12)
    names = ("theta1", "theta1_dot", "theta2", "theta2_dot", "tau", "sigma")
    first = 1000  # the first second: reaching, before sigma's sign starts to switch every step
    for j, name in enumerate(names, start=1):
        scale = max(1.0, np.abs(lab[:, L[name]]).max())
        assert np.abs(mine[:first, j] - lab[:first, L[name]]).max() <= 1e-13 * scale, name
        assert np.abs(mine[:n, j] - lab[:, L[name]]).max() <= 1e-5 * scale, name
    assert np.array_equal(mine[:n, 7], lab[:, L["k1"]])
