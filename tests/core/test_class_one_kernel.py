"""The lab's kernel on the TORA and the Acrobot (issue 27): open loop against scipy, energy,
the ASTW balancing the presets, the TORA's margin on both sides, LQR, the CSV's columns."""

from __future__ import annotations

import io
from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim_core.config.presets import load_preset
from sim_core.config.schema import ConfigError
from sim_core.config.values import resolve
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import Simulation
from sim_core.io.logcsv import column_names, write_csv
from sim_core.systems import closed_loop as cl
from sim_core.systems import get_system

OTHER = ("tora", "acrobot")
PRESETS = {"tora": "tora-rtac", "acrobot": "acrobot-spong"}
X0 = {"tora": (0.03, -0.1, 0.4, 2.0), "acrobot": (0.3, -0.5, 0.8, 1.5)}


def _open_loop(name: str, duration: float, substeps: int) -> Simulation:
    q1, q1d, q2, q2d = X0[name]
    cfg = {
        "system.name": name,
        "controller.name": "none",
        "actuator.motor": False,
        "sensors.mode": "ideal",
        "sim.dt": 1e-3,
        "sim.substeps": substeps,
        "sim.theta1_limit": 1e6,
        "init.q1": q1,
        "init.q1_dot": q1d,
        "init.q2": q2,
        "init.q2_dot": q2d,
    }
    sim = Simulation(cfg)
    sim.run(duration)
    return sim


def _rhs(name: str) -> Callable[[float, np.ndarray], np.ndarray]:
    """The scipy right-hand side from the system's Python M(q) and h(q, q_dot) (not the compiled dynamics)."""
    system = get_system(name)

    def f(_t: float, x: np.ndarray) -> np.ndarray:
        q, qd = x[[0, 2]], x[[1, 3]]
        acc = np.linalg.solve(system.inertia(q), -system.bias(q, qd))
        return np.array([x[1], acc[0], x[3], acc[1]])

    return f


@pytest.mark.parametrize("name", OTHER)
def test_open_loop_matches_scipy_to_1e_9(name: str) -> None:
    """The kernel's plant (tau = 0) against DOP853 at rtol 1e-13 of M(q) q_ddot = -h(q, q_dot), over 3 s."""
    sim = _open_loop(name, 3.0, substeps=4)
    log = sim.log
    t = log[:, Lo.L_T]
    ref = solve_ivp(_rhs(name), (0.0, t[-1]), X0[name], method="DOP853", rtol=1e-13, atol=1e-14, t_eval=t)
    assert np.abs(log[:, Lo.L_TH1] - ref.y[0]).max() <= 1e-9
    assert np.abs(log[:, Lo.L_TH2] - ref.y[2]).max() <= 1e-9


@pytest.mark.parametrize("name", OTHER)
def test_energy_is_conserved_without_friction_and_input(name: str) -> None:
    """1/2 q_dot' M q_dot + V drifts by <= 1e-9 of its scale over 10 s (no friction, tau = 0)."""
    system = get_system(name)
    log = _open_loop(name, 10.0, substeps=4).log
    energy = np.array([system.energy(r[[Lo.L_TH1, Lo.L_TH2]], r[[Lo.L_TH1D, Lo.L_TH2D]]) for r in log[::50]])
    scale = max(abs(energy[0]), system.energy(np.zeros(2), np.array([X0[name][1], X0[name][3]])))
    assert np.abs(energy - energy[0]).max() <= 1e-9 * scale


@pytest.mark.parametrize("name", OTHER)
def test_astw_balances_the_preset(name: str) -> None:
    """The ASTW from the preset's state: |q1| < 1e-3 over the last 5 s of 30 s (issue 27), and the
    kernel's run equals the standalone closed loop (sim_core/systems/closed_loop.py) step for step."""
    pre = load_preset(PRESETS[name])
    sim = Simulation(pre.config())
    x0 = tuple(sim.config[k] for k in ("init.theta1", "init.theta1_dot", "init.theta2", "init.theta2_dot"))
    assert abs(x0[0]) >= 0.01
    sim.run(30.0)
    log = sim.log
    assert not sim.diverged
    tail = log[log[:, Lo.L_T] >= 25.0]
    assert np.abs(tail[:, Lo.L_TH1]).max() < 1e-3
    system = get_system(name)
    ref = cl.simulate(system, x0, 30.0, gains=cl.ASTWGains(), dt=1e-3, n_sub=1)
    for col, ref_col in ((Lo.L_TH1, 1), (Lo.L_TH2, 3), (Lo.L_TAU, 5), (Lo.L_SIGMA, 6), (Lo.L_K1, 7)):
        np.testing.assert_allclose(log[:, col], ref[: len(log), ref_col], rtol=0, atol=1e-12)


@pytest.mark.parametrize(("factor", "converges"), [(0.8, True), (1.2, False)])
def test_tora_margin_on_both_sides(factor: float, converges: bool) -> None:
    """c Delta(m e) < alpha1 (docs/systems.md): the model's e lowered so that Delta(m e) = factor x
    alpha1/c; converged (|q1| < 1e-3 m over the last 5 s) below the margin, not above it."""
    pre = load_preset("tora-rtac")
    tora = get_system("tora")
    me = tora.params.m * tora.params.e
    margin = 0.02 / 10.0  # alpha1/c of the preset, kg m
    dparam = -100.0 * factor * margin / me  # (m e)_model = m e (1 + dparam/100)
    cfg = pre.config({"uncertainty.param": "tora.e", "uncertainty.dparam": dparam, "uncertainty.target": "model"})
    sim = Simulation(cfg)
    sim.run(30.0)
    tail = sim.log[sim.log[:, Lo.L_T] >= 25.0]
    converged = (not sim.diverged) and len(tail) > 0 and np.abs(tail[:, Lo.L_TH1]).max() < 1e-3
    assert bool(converged) is converges


@pytest.mark.parametrize("name", OTHER)
def test_lqr_on_the_linearisation_balances(name: str) -> None:
    """LQR (4 states, the default weights) from a small offset: q1 and q2 within 1e-6 of the upright
    after 60 s (the TORA's rotor couples weakly to its cart: its slowest closed-loop mode is ~0.3 1/s)."""
    sim = Simulation(load_preset(PRESETS[name]).config({"controller.name": "lqr", "init.q1": 0.02}))
    sim.run(60.0)
    assert not sim.diverged
    assert abs(sim.log[-1, Lo.L_TH1]) < 1e-6 and abs(sim.log[-1, Lo.L_TH2]) < 1e-6


@pytest.mark.parametrize("name", ("iwip", *OTHER))
def test_csv_has_the_class_one_columns(name: str) -> None:
    """t, q1, q1_dot, q2, q2_dot, tau for every system (the IWIP's as aliases of theta1...)."""
    cfg = load_preset(PRESETS.get(name, "sim-s1-case1")).config({"sim.duration": 0.01})
    sim = Simulation(cfg)
    sim.run(0.01)
    buf = io.StringIO()
    write_csv(sim.log, buf, system=name)
    buf.seek(0)
    head = buf.readline()
    names = column_names(head)
    rows = np.loadtxt(buf, delimiter=",", ndmin=2)
    for q, col in (("q1", Lo.L_TH1), ("q1_dot", Lo.L_TH1D), ("q2", Lo.L_TH2), ("q2_dot", Lo.L_TH2D)):
        assert np.allclose(rows[:, names.index(q)], sim.log[:, col], rtol=1e-9, atol=1e-15)
    if name == "iwip":
        assert names[: len(Lo.COLUMNS)] == list(Lo.COLUMNS)
    else:
        assert names[:6] == ["t", "q1", "q1_dot", "q2", "q2_dot", "tau"]
        assert ("q1 [m]" in head) is (name == "tora")


def test_init_q_keys_are_the_initial_state() -> None:
    cfg = resolve({"system.name": "tora", "init.q1": 0.05, "init.q2_dot": -1.0})
    assert cfg["init.theta1"] == 0.05 and cfg["init.theta2_dot"] == -1.0
    assert "init.q1" not in cfg


def test_uncertain_parameter_of_another_system_is_refused() -> None:
    with pytest.raises(ConfigError) as err:
        Simulation(resolve({"system.name": "tora", "uncertainty.param": "acrobot.m1", "uncertainty.dparam": 50.0}))
    assert err.value.key == "uncertainty.param"


def test_a_singular_inertia_names_the_key() -> None:
    with pytest.raises(ConfigError) as err:
        Simulation(resolve({"system.name": "tora", "tora.M": 0.0, "tora.m": 0.0}))
    assert err.value.key.startswith("tora.")
