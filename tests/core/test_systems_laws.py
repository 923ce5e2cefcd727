"""The STW and the first-order SMC beside the ASTW on each system's sigma (sim_core/systems/closed_loop.py):
the laws are the lab kernel's own (the IWIP's runs agree with the kernel), each balances the TORA where the
analysis says it should, and the torque limit clips the applied torque and nothing else."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_core.engine import layout as Lo
from sim_core.engine.simulation import Simulation
from sim_core.systems import closed_loop as cl
from sim_core.systems.iwip import IWIP
from sim_core.systems.tora import Tora

pytestmark = pytest.mark.integration  # 30 s runs

L = {name: i for i, name in enumerate(Lo.COLUMNS)}
TORA_STARTS = [(0.02, 0.0, 0.0, 0.0), (-0.01, 0.0, 0.5, 0.0), (0.015, -0.05, 0.0, 0.0)]


def tail(log: np.ndarray, seconds: float = 5.0) -> np.ndarray:
    """The rows of the last ``seconds`` of a log."""
    return log[log[:, 0] >= log[-1, 0] - seconds]


def balanced(log: np.ndarray) -> bool:
    """|x| < 1e-3 m and |theta| < 1e-2 rad over the last 5 s, every sample finite."""
    t = tail(log)
    return bool(np.isfinite(log).all() and np.abs(t[:, 1]).max() < 1e-3 and np.abs(t[:, 3]).max() < 1e-2)


@pytest.mark.parametrize(("name", "gains"), [("stw", cl.STWGains()), ("smc", cl.SMCGains())])
def test_the_laws_are_the_kernels_on_the_iwip(name: str, gains: cl.Gains) -> None:
    """The closed loop's STW and SMC (the controllers' own compiled pieces) against the lab's kernel
    with the same law (ideal sensors, 1 ms, one substep, no limit): to rounding over the first 0.5 s."""
    cfg = {
        "controller.name": name,
        "sensors.mode": "ideal",
        "sim.dt": 1e-3,
        "sim.substeps": 1,
        "init.theta1": 0.1,
        "actuator.tau_max": math.inf,
    }
    sim = Simulation(cfg)
    sim.run(0.5)
    lab = sim.log
    mine = cl.simulate(IWIP(), (0.1, 0.0, 0.0, 0.0), 0.5, gains=gains)
    assert len(lab) == 500
    for j, col in enumerate(("theta1", "theta1_dot", "theta2", "theta2_dot", "tau", "sigma"), start=1):
        scale = max(1.0, np.abs(lab[:, L[col]]).max())
        assert np.abs(mine[:500, j] - lab[:, L[col]]).max() <= 1e-12 * scale, col
    assert np.array_equal(mine[:500, 7], lab[:, L["k1"]])  # k1 (STW: constant; SMC: the adapted K)


@pytest.mark.parametrize("x0", TORA_STARTS)
def test_the_smc_balances_the_tora(x0: tuple[float, float, float, float]) -> None:
    """The first-order SMC's adaptive K rises until it dominates sigma's dynamics: it balances the TORA."""
    log = cl.simulate(Tora(), x0, 30.0, gains=cl.SMCGains())
    assert balanced(log)
    assert log[-1, 7] > cl.SMCGains().k1_0  # K adapted


@pytest.mark.parametrize("x0", TORA_STARTS)
def test_the_stw_balances_the_tora_with_the_gain_the_astw_found(x0: tuple[float, float, float, float]) -> None:
    """The STW needs k1 above what sigma's perturbation requires: at the paper's scenario 3 gains
    (k1 = 195) it does not balance the TORA (the rotor winds up); with the ASTW's adapted peak k1
    (and k2 = 2 eps k1, (21)) it does."""
    peak = float(cl.simulate(Tora(), x0, 30.0)[:, 7].max())
    assert peak > 2 * cl.STWGains().k1  # the ASTW had to raise k1 well above the STW's
    assert not balanced(cl.simulate(Tora(), x0, 30.0, gains=cl.STWGains()))
    assert balanced(cl.simulate(Tora(), x0, 30.0, gains=cl.STWGains(k1=peak, k2=2 * cl.ASTWGains().eps * peak)))


def test_the_torque_limit_clips_the_applied_torque_only() -> None:
    """A limit above the free run's peak changes nothing (bit for bit); a lower one caps |tau| at it."""
    free = cl.simulate(Tora(), (0.02, 0.0, 0.0, 0.0), 5.0)
    peak = float(np.abs(free[:, 5]).max())
    assert np.array_equal(cl.simulate(Tora(), (0.02, 0.0, 0.0, 0.0), 5.0, tau_max=1.01 * peak), free)
    capped = cl.simulate(Tora(), (0.02, 0.0, 0.0, 0.0), 5.0, tau_max=0.5 * peak)
    assert np.abs(capped[:, 5]).max() == pytest.approx(0.5 * peak, rel=1e-15)
    assert not np.array_equal(capped, free)
    with pytest.raises(ValueError, match="tau_max"):
        cl.simulate(Tora(), (0.02, 0.0, 0.0, 0.0), 1.0, tau_max=0.0)


def test_the_disturbance_is_scenario_3s_on_the_torque() -> None:
    """With d_gain the loop steps the plant with tau + d_gain D(q1, t), D of scenario 3 at the period's start."""
    log = cl.simulate(Tora(), (0.02, 0.0, 0.0, 0.0), 0.2, d_gain=0.1)
    tora = Tora()
    x = log[0, 1:5].copy()
    for i in range(len(log) - 1):
        t = log[i, 0]
        d = 0.1 * (1.0 / (1.0 + (1500.0 * x[0]) ** 2) + 1.0 / (1.0 + (20.0 * math.cos(t)) ** 2))
        x = tora.step(x, 1e-3, float(log[i, 5]) + d)
        assert np.abs(x - log[i + 1, 1:5]).max() <= 1e-15 * max(1.0, np.abs(x).max())
