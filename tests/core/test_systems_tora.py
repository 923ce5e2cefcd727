"""The TORA: the design's margin c Delta(m e) < alpha1 (the analogue of the IWIP's dI < alpha1), LaSalle on sigma = 0."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim_core.systems.tora import Tora, ToraParams
from tests.core import systems_helpers as helpers


def model_off_by(d_me: float) -> Tora:
    """The controller's model: the RTAC with m e smaller than the plant's by d_me (kg m), M + m kept."""
    true = ToraParams()
    e_model = (true.m * true.e - d_me) / true.m
    return Tora(ToraParams(e=e_model))


def test_the_closed_form_cubic_is_the_linearised_motion_on_sigma_zero() -> None:
    """Roots of the cubic of zero_dynamics_coefficients(d_me) against a numeric Jacobian of the
    plant's normal form on the mismatched controller's sigma = 0, for several mismatches."""
    plant = Tora()
    for fraction in (-0.5, 0.0, 0.3, 0.8, 1.2, 2.0):
        d_me = fraction * plant.me_margin()
        numeric = helpers.zero_dynamics_eigenvalues(plant, model_off_by(d_me), step=1e-7)
        closed = np.roots(plant.zero_dynamics_coefficients(d_me))
        assert helpers.matched(numeric, closed, tol=1e-4), (fraction, numeric, closed)


@pytest.mark.parametrize("fraction, stable", [(0.8, True), (1.2, False)])
def test_margin_on_both_sides(fraction: float, stable: bool) -> None:
    """Stable at 0.8 c Delta(m e)/alpha1, unstable at 1.2 (numeric eigenvalues, not the formula)."""
    plant = Tora()
    numeric = helpers.zero_dynamics_eigenvalues(plant, model_off_by(fraction * plant.me_margin()), step=1e-7)
    assert (numeric.real.max() < 0) == stable
    assert plant.me_margin() == pytest.approx(plant.design.alpha1 / plant.design.c)
    assert plant.me_margin() / (plant.params.m * plant.params.e) == pytest.approx(0.352, abs=1e-3)  # 35 % of m e


def test_lasalle_on_sigma_zero() -> None:
    """On sigma = 0 and theta = theta_d the core's energy V = k z1^2/2 + p^2/(2 Mm) decreases
    (V_dot = -k eps c p^2/(Mm sqrt(1 + c^2 p^2)) <= 0, zero where p = 0 only), and a run of
    the zero dynamics from (z1, p) = (0.01, 0) tends to 0 within 10 s."""
    tora = Tora()
    pp, c = tora.params, tora.design.c
    mm = pp.M + pp.m
    rng = np.random.default_rng(31)
    for z1, p in rng.uniform(-0.05, 0.05, size=(100, 2)):
        w = np.array([z1, p, -np.arctan(c * p)])
        dz = helpers.zero_dynamics_field(tora, tora, w)
        v_dot = pp.k * z1 * dz[0] + p / mm * dz[1]
        assert v_dot == pytest.approx(-pp.k * pp.eps * c * p**2 / (mm * np.sqrt(1 + (c * p) ** 2)), rel=1e-9, abs=1e-15)
    run = solve_ivp(lambda _t, w: helpers.zero_dynamics_field(tora, tora, w), (0.0, 10.0), [0.01, 0.0, 0.0], rtol=1e-8)
    w = run.y[:, -1]
    assert abs(w[0]) < 1e-4 and abs(w[1]) < 1e-3
