"""The ASTW carried over to the TORA (standalone compiled loop): it balances the RTAC, the plant it
steps is the independent Lagrangian's, and runs on both sides of the margin c Delta(m e) < alpha1 agree with it."""

from __future__ import annotations

import numpy as np
import pytest

from sim_core.systems import tora_astw
from sim_core.systems.tora import Tora, ToraParams
from tests.core import lagrange_oracle as lo

pytestmark = pytest.mark.integration  # 30 s runs and a DOP853 replay


def last_seconds(log: np.ndarray, seconds: float) -> np.ndarray:
    """The rows of the last ``seconds`` of a log."""
    return log[log[:, 0] >= log[-1, 0] - seconds]


@pytest.mark.parametrize("x0", [(0.02, 0.0, 0.0, 0.0), (-0.01, 0.0, 0.5, 0.0), (0.015, -0.05, 0.0, 0.0)])
def test_astw_balances_the_rtac(x0: tuple[float, float, float, float]) -> None:
    """|q1| < 1e-3 m over the last 5 s of 30 s from |q1(0)| >= 0.01 m, sigma in a band of the boundary layer."""
    log = tora_astw.simulate(x0, 30.0)
    assert abs(log[0, 1]) >= 0.01
    tail = last_seconds(log, 5.0)
    assert np.abs(tail[:, 1]).max() < 1e-3
    assert np.abs(tail[:, 3]).max() < 1e-2  # the rotor is back near theta_d ~ 0
    assert np.abs(tail[:, 6]).max() < 10 * tora_astw.ASTWGains().mu
    assert np.isfinite(log).all()


def test_the_loop_steps_the_lagrangian_plant() -> None:
    """The loop's states over its first 0.3 s against DOP853 of the bodies' Lagrangian with the loop's torques held."""
    log = tora_astw.simulate((0.02, 0.0, 0.0, 0.0), 0.3, dt=1e-3, n_sub=4)
    p = ToraParams()
    model = lo.tora_model(p.M, p.m, p.e, p.I, p.k)
    x = log[0, 1:5].copy()
    worst = 0.0
    for i in range(len(log) - 1):
        x = lo.integrate(model, x, 1e-3, float(log[i, 5]), np.array([1e-3]))[-1]
        worst = max(worst, float(np.abs(x - log[i + 1, 1:5]).max() / max(1.0, np.abs(x).max())))
    assert worst < 1e-8
    assert np.abs(log[:, 5]).max() > 0.01  # the controller acted


def _run_at(fraction: float) -> np.ndarray:
    """A 30 s run with the controller's m e below the plant's by ``fraction`` of the margin alpha1/c."""
    plant = ToraParams()
    d_me = fraction * Tora().me_margin()
    model = ToraParams(e=(plant.m * plant.e - d_me) / plant.m)
    return tora_astw.simulate((0.02, 0.0, 0.0, 0.0), 30.0, plant=plant, model=model)


def test_runs_on_both_sides_of_the_margin() -> None:
    """At 0.8 of c Delta(m e) = alpha1 the loop converges (q1 < 1e-4 m, theta < 1e-2 rad over the
    last 5 s); at 1.2 it does not (the zero dynamics' pole is in the right half-plane): the cart
    and the rotor keep moving and k1 grows far beyond the 0.8 run's."""
    inside, outside = _run_at(0.8), _run_at(1.2)
    a, b = last_seconds(inside, 5.0), last_seconds(outside, 5.0)
    assert np.abs(a[:, 1]).max() < 1e-4 and np.abs(a[:, 3]).max() < 1e-2
    assert not (np.abs(b[:, 1]).max() < 1e-4 and np.abs(b[:, 3]).max() < 1e-2)
    assert outside[:, 7].max() > 5 * inside[:, 7].max()
