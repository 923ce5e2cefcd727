"""Each system module (iwip, tora, acrobot) against an independent Lagrangian of its bodies: open loop
against DOP853, energy kept by its compiled RK4, the normal form's round trip and (5), Lemma 1."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from scipy.integrate import quad

from sim_core.systems import SYSTEM_NAMES, get_system, system_class
from sim_core.systems.base import ClassISystem, describe
from tests.core import lagrange_oracle as lo
from tests.core import systems_helpers as helpers

pytestmark = pytest.mark.integration  # the DOP853 integrations of the oracle take about a second each

# (initial state [q1, q1_dot, q2, q2_dot], a constant torque N m) per system: swings well away
# from the upright, where the motion is regular
OPEN_LOOP = {
    "iwip": (np.array([2.8, 0.3, 0.2, -1.0]), 0.002),
    "tora": (np.array([0.05, 0.0, 0.3, 1.0]), 0.0005),
    "acrobot": (np.array([2.9, 0.2, 0.3, -0.2]), 0.3),
}
ENERGY_STEP = {"iwip": 1e-3, "tora": 1e-4, "acrobot": 1e-3}  # s


def oracle(system: ClassISystem) -> lo.Model:
    """The independent model of ``system``'s bodies with its parameters."""
    p = system.params
    if system.name == "iwip":
        return lo.iwip_model(p.I, p.i2, p.m0, p.g)
    if system.name == "tora":
        return lo.tora_model(p.M, p.m, p.e, p.I, p.k)
    return lo.acrobot_model(p.m1, p.m2, p.l1, p.lc1, p.lc2, p.I1, p.I2, p.g)


def random_states(n: int, seed: int) -> np.ndarray:
    """n states [q1, q1_dot, q2, q2_dot] over a wide range."""
    return np.random.default_rng(seed).uniform([-3.0, -3.0, -7.0, -5.0], [3.0, 3.0, 7.0, 5.0], size=(n, 4))


@pytest.fixture(params=SYSTEM_NAMES)
def system(request: pytest.FixtureRequest) -> ClassISystem:
    return get_system(request.param)


def test_open_loop_matches_an_independent_lagrangian(system: ClassISystem) -> None:
    """q over 3 s from the compiled RK4 (1e-4 s) against DOP853 (rtol 1e-12) of the bodies' Lagrangian."""
    x0, tau = OPEN_LOOP[system.name]
    times = np.linspace(0.0, 3.0, 13)
    expected = lo.integrate(oracle(system), x0, 3.0, tau, times)
    x, got = x0.copy(), [x0.copy()]
    for _ in times[1:]:
        system.compiled_rk4(system.packed(), x, 0.25, 2500, tau, 0.0)
        got.append(x.copy())
    err = np.abs(np.array(got) - expected).max(axis=0)
    assert err[0] <= 1e-9, err
    assert err[2] <= 1e-8, err
    assert np.ptp(expected[:, 0]) > 0.01  # it moved


def test_energy_is_kept_without_input_and_friction(system: ClassISystem) -> None:
    """Relative drift of T + V (the oracle's energy) over 10 s of compiled RK4 below 1e-9."""
    x0, _ = OPEN_LOOP[system.name]
    model = oracle(system)
    e0 = lo.energy(model, x0[[0, 2]], x0[[1, 3]])
    assert abs(system.energy(x0[[0, 2]], x0[[1, 3]]) - e0) <= 1e-12 * abs(e0)
    h = ENERGY_STEP[system.name]
    x, drift = x0.copy(), 0.0
    for _ in range(10):
        system.compiled_rk4(system.packed(), x, 1.0, round(1.0 / h), 0.0, 0.0)
        drift = max(drift, abs(lo.energy(model, x[[0, 2]], x[[1, 3]]) - e0) / abs(e0))
    assert drift <= 1e-9
    assert np.abs(x - x0).max() > 0.01


def test_inertia_potential_and_bias_match_the_lagrangian(system: ClassISystem) -> None:
    """M(q), dV/dq and the compiled q_ddot against the oracle over random states."""
    model = oracle(system)
    for x in random_states(20, seed=3):
        q, qd = x[[0, 2]], x[[1, 3]]
        m = lo.mass_matrix(model, q).real
        assert np.allclose(system.inertia(q), m, rtol=1e-13, atol=1e-15)
        assert system.potential(q) == pytest.approx(np.real(model.potential(q)), rel=1e-13, abs=1e-13)
        expected = lo.accelerations(model, q, qd, 0.7)
        got = system.accelerations(q, qd, 0.7)
        assert np.allclose(got, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())
        # h of (2): M q_ddot + h = [0, tau]
        assert np.allclose(m @ expected + system.bias(q, qd), [0.0, 0.7], atol=1e-9 * np.abs(m @ expected).max())


def test_lemma1_theta_and_upsilon_against_their_definitions(system: ClassISystem) -> None:
    """Theta = m22 - m21 m12/m11 and Upsilon = h2 - m21 h1/m11 from the oracle's M and h; and
    tau = Theta u + Upsilon gives q2_ddot = u in the compiled dynamics."""
    model = oracle(system)
    for x in random_states(20, seed=5):
        q, qd = x[[0, 2]], x[[1, 3]]
        m = lo.mass_matrix(model, q).real
        h = -m @ lo.accelerations(model, q, qd, 0.0)
        theta = m[1, 1] - m[1, 0] * m[0, 1] / m[0, 0]
        upsilon = h[1] - m[1, 0] * h[0] / m[0, 0]
        assert system.theta(q) == pytest.approx(theta, rel=1e-12)
        assert system.upsilon(q, qd) == pytest.approx(upsilon, rel=1e-9, abs=1e-10)
        u = 1.3
        assert system.accelerations(q, qd, system.torque_for(q, qd, u))[1] == pytest.approx(u, rel=1e-11)


def test_normal_form_round_trip_to_1e_12(system: ClassISystem) -> None:
    for x in random_states(200, seed=7):
        q, qd = x[[0, 2]], x[[1, 3]]
        back_q, back_qd = system.from_normal_form(system.normal_form(q, qd))
        assert np.abs(back_q - q).max() <= 1e-12
        assert np.abs(back_qd - qd).max() <= 1e-12 * max(1.0, np.abs(qd).max())


def _along(f: Callable[[np.ndarray], Any], x: np.ndarray, xdot: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """d/dt f(x(t)) by a 4th-order central difference along x_dot."""
    v = [np.asarray(f(x + k * step * xdot), dtype=float) for k in (-2, -1, 1, 2)]
    return (v[0] - 8.0 * v[1] + 8.0 * v[2] - v[3]) / (12.0 * step)


def test_normal_form_dynamics_are_5(system: ClassISystem) -> None:
    """d/dt of (z1, z2, xi1, xi2) along the oracle's dynamics equals (5) with u = q2_ddot."""
    model = oracle(system)
    for x in random_states(20, seed=11):
        a = lo.accelerations(model, x[[0, 2]], x[[1, 3]], 0.4)
        xdot = np.array([x[1], a[0], x[3], a[1]])
        measured = _along(lambda s: system.normal_form(s[[0, 2]], s[[1, 3]]), x, xdot)
        z = system.normal_form(x[[0, 2]], x[[1, 3]])
        assert np.allclose(system.normal_form_rhs(z, a[1]), measured, rtol=1e-7, atol=1e-7)


def _sigma_rate(system: ClassISystem, x: np.ndarray, u: float) -> float:
    """sigma_dot at ``x`` with q2_ddot = u, by differences along the dynamics; checks y_d_dot on the way."""
    q, qd = x[[0, 2]], x[[1, 3]]
    a = system.accelerations(q, qd, system.torque_for(q, qd, u))
    xdot = np.array([x[1], a[0], x[3], a[1]])
    yd_rate = _along(lambda s: system.desired(s[[0, 2]], s[[1, 3]])[0], x, xdot)
    assert float(yd_rate) == pytest.approx(system.desired(q, qd)[1], rel=1e-6, abs=1e-6)
    return float(_along(lambda s: system.sliding_variable(s[[0, 2]], s[[1, 3]]), x, xdot))


def test_desired_rate_and_sigma_input_gain(system: ClassISystem) -> None:
    """y_d_dot is d/dt y_d along the dynamics (any torque: y_d does not see u), and the
    coefficient of u in sigma_dot is sigma_input_gain (alpha1 m12/m11 > 0 for the IWIP, -alpha1 else)."""
    for x in random_states(20, seed=13):
        gain = _sigma_rate(system, x, 1.0) - _sigma_rate(system, x, 0.0)
        assert gain == pytest.approx(system.sigma_input_gain(x[[0, 2]]), rel=1e-6)
        assert np.sign(gain) == (1.0 if system.name == "iwip" else -1.0)


def test_upright_is_an_equilibrium(system: ClassISystem) -> None:
    x = system.upright()
    q, qd = x[[0, 2]], x[[1, 3]]
    assert np.abs(system.accelerations(q, qd, 0.0)).max() == 0.0
    assert system.sliding_variable(q, qd) == 0.0


def test_parameters_carry_units_and_sources() -> None:
    for name in SYSTEM_NAMES:
        cls = system_class(name)
        info = describe(cls().params)
        assert info and all(p.unit and p.source and p.meaning for p in info)
        assert [c.unit for c in cls.coordinates] == (["m", "rad"] if name == "tora" else ["rad", "rad"])


def test_gamma_is_the_integral_of_m12_over_m11(system: ClassISystem) -> None:
    """gamma(q2) of (4) against a quadrature of the oracle's m12/m11, over several turns."""
    model = oracle(system)

    def ratio(s: float) -> float:
        m = lo.mass_matrix(model, np.array([0.0, s])).real
        return float(m[0, 1] / m[0, 0])

    for q2 in (-9.0, -3.5, -0.4, 0.0, 1.0, np.pi, 4.0, 12.0):
        expected, _ = quad(ratio, 0.0, q2, epsabs=1e-13, epsrel=1e-13, limit=200)
        assert system.gamma(q2) == pytest.approx(expected, rel=1e-11, abs=1e-13)


def test_the_normal_form_is_triangular_exactly_when_m11_is_constant(system: ClassISystem) -> None:
    """z1_dot = z2/m11(xi1) depends on the virtual input xi1 only for the Acrobot."""
    z, step = np.array([0.1, 0.5, 0.3, 0.0]), np.array([0.0, 0.0, 1e-6, 0.0])
    dz1 = (system.normal_form_rhs(z + step, 0.0)[0] - system.normal_form_rhs(z - step, 0.0)[0]) / 2e-6
    assert (abs(dz1) > 1e-3) == (not system.triangular)
    assert system.triangular == (system.name != "acrobot")


def test_zero_dynamics_poles_against_the_linearised_motion_on_sigma_zero(system: ClassISystem) -> None:
    """The closed-form poles of the motion on sigma = 0 against a numeric Jacobian of (5) on sigma = 0."""
    numeric = helpers.zero_dynamics_eigenvalues(system, system)
    assert helpers.matched(numeric, np.array(system.zero_dynamics_poles()), tol=1e-5), numeric
    assert all(z.real < 0 for z in system.zero_dynamics_poles() if z != 0)
