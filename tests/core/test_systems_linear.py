"""Linearised closed-loop analysis per system: (A, B) against the independent Lagrangian, the sliding
loop's poles = the zero dynamics' and -lam, LQR on each linearisation balancing the nonlinear plant."""

from __future__ import annotations

import numpy as np
import pytest

from sim_core.systems import SYSTEM_NAMES, get_system
from sim_core.systems import linear as lin
from sim_core.systems.base import ClassISystem
from tests.core import lagrange_oracle as lo
from tests.core import systems_helpers as helpers
from tests.core.test_systems_dynamics import oracle

LQR_WEIGHTS = {"iwip": (100.0, 1.0, 1.0, 1.0), "tora": (1e4, 1.0, 1.0, 0.1), "acrobot": (100.0, 1.0, 100.0, 1.0)}
START = {"iwip": [0.1, 0.0, 0.0, 0.0], "tora": [0.02, 0.0, 0.0, 0.0], "acrobot": [0.05, 0.0, -0.05, 0.0]}


@pytest.fixture(params=SYSTEM_NAMES)
def system(request: pytest.FixtureRequest) -> ClassISystem:
    return get_system(request.param)


def test_linearisation_against_the_lagrangian(system: ClassISystem) -> None:
    """A = [[0, I], [-M(0)^-1 Hess V(0), 0]] (interleaved states), B = M(0)^-1 [0, 1], from the oracle."""
    model = oracle(system)
    m = lo.mass_matrix(model, np.zeros(2)).real
    h = 1e-5
    hess = np.zeros((2, 2))
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        grad = [
            np.array([lo.complex_step(model.potential, s * e, np.eye(2)[i]) for i in range(2)]) for s in (1.0, -1.0)
        ]
        hess[:, k] = (grad[0] - grad[1]) / (2 * h)
    acc = -np.linalg.solve(m, hess)
    expected_A = np.zeros((4, 4))
    expected_A[0, 1] = expected_A[2, 3] = 1.0
    expected_A[1, [0, 2]] = acc[0]
    expected_A[3, [0, 2]] = acc[1]
    expected_B = np.linalg.solve(m, [0.0, 1.0])
    A, B = lin.linearise(system)
    assert np.allclose(A, expected_A, rtol=1e-6, atol=1e-6 * np.abs(expected_A).max())
    assert np.allclose(B[[1, 3], 0], expected_B, rtol=1e-6)
    assert lin.controllable(A, B)


def test_open_loop_poles() -> None:
    """The IWIP and the Acrobot are unstable at the upright, the TORA is a centre (+/- j sqrt(k/Mm) off the rotor's double 0)."""
    assert max(z.real for z in lin.open_loop_poles(get_system("iwip"))) > 0.5
    assert max(z.real for z in lin.open_loop_poles(get_system("acrobot"))) > 1.0
    tora = get_system("tora")
    poles = lin.open_loop_poles(tora)
    assert max(abs(z.real) for z in poles) < 1e-6
    j = tora.params.I + tora.params.m * tora.params.e**2
    mm, me = tora.params.M + tora.params.m, tora.params.m * tora.params.e
    omega = np.sqrt(tora.params.k * j / (mm * j - me**2))  # the rotor free: the cart sees M + m reduced by me^2/J
    assert max(abs(z.imag) for z in poles) == pytest.approx(omega, rel=1e-6)


def test_sliding_loop_poles_are_the_zero_dynamics_and_the_reaching_pole(system: ClassISystem) -> None:
    lam = 7.0
    loop = lin.sliding_loop(system, lam)
    expected = np.array([*system.zero_dynamics_poles(), -lam])
    assert helpers.matched(np.array(loop.poles), expected, tol=1e-5), loop.poles


@pytest.mark.integration  # long closed-loop runs: several s
def test_lqr_balances_the_nonlinear_plant(system: ClassISystem) -> None:
    """LQR on the linearisation: Hurwitz, and tau = -K x on the compiled nonlinear dynamics (RK4, 1 ms) settles."""
    loop = lin.lqr(system, LQR_WEIGHTS[system.name], 1.0)
    assert loop.stable
    x = np.array(START[system.name])
    for _ in range(30000):  # 30 s
        x = system.step(x, 1e-3, float(-loop.K @ x))
    assert np.abs(x).max() < 1e-4, x
