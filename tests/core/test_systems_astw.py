"""The ASTW carried over to each system (standalone compiled loop, sim_core/systems/closed_loop.py): it
balances the TORA and the Acrobot, the plant it steps is the independent Lagrangian's, its compiled
sigma and torque are the modules', and TORA runs on both sides of c Delta(m e) < alpha1 agree with the margin."""

from __future__ import annotations

import numpy as np
import pytest

from sim_core.systems import SYSTEM_NAMES, closed_loop, get_system
from sim_core.systems.base import ClassISystem
from sim_core.systems.tora import Tora, ToraParams
from tests.core import lagrange_oracle as lo

pytestmark = pytest.mark.integration  # 30 s runs and a DOP853 replay


def last_seconds(log: np.ndarray, seconds: float) -> np.ndarray:
    """The rows of the last ``seconds`` of a log."""
    return log[log[:, 0] >= log[-1, 0] - seconds]


@pytest.mark.parametrize("x0", [(0.02, 0.0, 0.0, 0.0), (-0.01, 0.0, 0.5, 0.0), (0.015, -0.05, 0.0, 0.0)])
def test_astw_balances_the_rtac(x0: tuple[float, float, float, float]) -> None:
    """|q1| < 1e-3 m over the last 5 s of 30 s from |q1(0)| >= 0.01 m, sigma in a band of the boundary layer."""
    log = closed_loop.simulate(Tora(), x0, 30.0)
    assert abs(log[0, 1]) >= 0.01
    tail = last_seconds(log, 5.0)
    assert np.abs(tail[:, 1]).max() < 1e-3
    assert np.abs(tail[:, 3]).max() < 1e-2  # the rotor is back near theta_d ~ 0
    assert np.abs(tail[:, 6]).max() < 10 * closed_loop.ASTWGains().mu
    assert np.isfinite(log).all()


@pytest.mark.parametrize("q1_0", [0.01, 0.05, 0.1])
def test_astw_balances_the_acrobot_near_the_upright(q1_0: float) -> None:
    """From q1(0) = 0.01-0.1 rad (no torque limit) both links end within 2e-4 rad of the upright."""
    log = closed_loop.simulate(get_system("acrobot"), (q1_0, 0.0, 0.0, 0.0), 30.0)
    tail = last_seconds(log, 5.0)
    assert np.abs(tail[:, 1]).max() < 2e-4 and np.abs(tail[:, 3]).max() < 2e-4


def test_the_loop_steps_the_lagrangian_plant() -> None:
    """The loop's states over its first 0.3 s against DOP853 of the bodies' Lagrangian with the loop's torques held."""
    log = closed_loop.simulate(Tora(), (0.02, 0.0, 0.0, 0.0), 0.3, dt=1e-3, n_sub=4)
    p = ToraParams()
    model = lo.tora_model(p.M, p.m, p.e, p.I, p.k)
    x = log[0, 1:5].copy()
    worst = 0.0
    for i in range(len(log) - 1):
        x = lo.integrate(model, x, 1e-3, float(log[i, 5]), np.array([1e-3]))[-1]
        worst = max(worst, float(np.abs(x - log[i + 1, 1:5]).max() / max(1.0, np.abs(x).max())))
    assert worst < 1e-8
    assert np.abs(log[:, 5]).max() > 0.01  # the controller acted


@pytest.mark.parametrize("name", SYSTEM_NAMES)
def test_compiled_sigma_and_torque_are_the_modules(name: str) -> None:
    """The loop's compiled sigma and Lemma 1 torque against the pure-Python definitions (random states)."""
    system: ClassISystem = get_system(name)
    pm = system.packed()
    dv = np.array([0.0, *system.design_vector()])
    for x in np.random.default_rng(37).uniform(-2.0, 2.0, size=(100, 4)):
        q, qd = x[[0, 2]], x[[1, 3]]
        assert system.compiled_sigma(pm, dv, *x) == pytest.approx(system.sliding_variable(q, qd), rel=1e-12, abs=1e-14)
        assert system.compiled_torque(pm, *x, 0.7) == pytest.approx(system.torque_for(q, qd, 0.7), rel=1e-12, abs=1e-14)


def _run_at(fraction: float) -> np.ndarray:
    """A 30 s TORA run with the controller's m e below the plant's by ``fraction`` of the margin alpha1/c."""
    plant = ToraParams()
    d_me = fraction * Tora().me_margin()
    model = Tora(ToraParams(e=(plant.m * plant.e - d_me) / plant.m))
    return closed_loop.simulate(Tora(plant), (0.02, 0.0, 0.0, 0.0), 30.0, model=model)


def test_runs_on_both_sides_of_the_margin() -> None:
    """At 0.8 of c Delta(m e) = alpha1 the loop converges (q1 < 1e-4 m, theta < 1e-2 rad over the
    last 5 s); at 1.2 it does not (the zero dynamics' pole is in the right half-plane): the cart
    and the rotor keep moving and k1 grows far beyond the 0.8 run's."""
    inside, outside = _run_at(0.8), _run_at(1.2)
    a, b = last_seconds(inside, 5.0), last_seconds(outside, 5.0)
    assert np.abs(a[:, 1]).max() < 1e-4 and np.abs(a[:, 3]).max() < 1e-2
    assert not (np.abs(b[:, 1]).max() < 1e-4 and np.abs(b[:, 3]).max() < 1e-2)
    assert outside[:, 7].max() > 5 * inside[:, 7].max()
