"""The Acrobot: its linearised core a saddle, the design's gain bound k_z > G/(-B), the non-triangular normal form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_core.systems.acrobot import Acrobot, AcrobotDesign
from tests.core import systems_helpers as helpers


def core_jacobian(acrobot: Acrobot, step: float = 1e-6) -> np.ndarray:
    """d(z1_dot, z2_dot)/d(z1, z2) of (5) at the upright with the shape frozen (xi1 = xi2 = 0), by differences."""
    jac = np.zeros((2, 2))
    for k in range(2):
        e = np.zeros(4)
        e[k] = step
        jac[:, k] = (acrobot.normal_form_rhs(e, 0.0)[:2] - acrobot.normal_form_rhs(-e, 0.0)[:2]) / (2 * step)
    return jac


def test_the_linearised_core_is_a_saddle() -> None:
    acrobot = Acrobot()
    eig = np.sort(np.linalg.eigvals(core_jacobian(acrobot)).real)
    m11, big_g, big_b = acrobot.core_gains()
    lam = math.sqrt(big_g / m11)
    assert eig == pytest.approx([-lam, lam], rel=1e-8)
    assert lam == pytest.approx(2.2934, abs=1e-4)  # sqrt(24.525 N m / 4.663 kg m^2), 1/s
    assert (m11, big_g) == pytest.approx((4.663, 24.525), rel=1e-12)
    assert big_b == pytest.approx(9.81 - 24.525 * 2.33 / 4.663, rel=1e-12)  # about -2.44 N m: xi1 acts against gravity


@pytest.mark.parametrize("fraction, stable", [(0.8, False), (1.2, True)])
def test_the_position_gain_bound_on_both_sides(fraction: float, stable: bool) -> None:
    """xi1_d = arctan(k_z z1 + k_p z2) stabilises the motion on sigma = 0 iff k_z > G/(-B) (numeric eigenvalues)."""
    _, big_g, big_b = Acrobot().core_gains()
    bound = big_g / -big_b
    assert bound == pytest.approx(10.03, abs=0.01)
    acrobot = Acrobot(design=AcrobotDesign(k_z=fraction * bound))
    numeric = helpers.zero_dynamics_eigenvalues(acrobot, acrobot)
    assert (numeric.real.max() < 0) == stable
    assert helpers.matched(numeric, np.array(acrobot.zero_dynamics_poles()), tol=1e-5)


def test_gamma_closed_form_values() -> None:
    """gamma(q2) = q2/2 + (d - a/2) F(q2): gamma(pi) = pi/2 + (d - a/2) pi/sqrt(a^2 - b^2), and odd."""
    acrobot = Acrobot()
    a, b, d = acrobot.params.inertia_terms()
    assert acrobot.gamma(math.pi) == pytest.approx(
        math.pi / 2 + (d - a / 2) * math.pi / math.sqrt(a * a - b * b), rel=1e-14
    )
    assert acrobot.gamma(2 * math.pi) == pytest.approx(2 * acrobot.gamma(math.pi), rel=1e-14)
    assert acrobot.gamma(-1.3) == pytest.approx(-acrobot.gamma(1.3), rel=1e-15)
    assert acrobot.gamma(1e-6) / 1e-6 == pytest.approx((d + b / 2) / (a + b), rel=1e-9)  # gamma'(0) = m12(0)/m11(0)
