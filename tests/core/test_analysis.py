"""Stability analysis (sim_core.analysis) against closed forms, exact linear algebra and simulations."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from iwip_lab.cli.main import main
from sim_core import Simulation, resolve
from sim_core.analysis import analyse
from sim_core.config.presets import load_preset
from sim_core.config.values import pack
from sim_core.controllers import CONTROLLERS, lqr
from sim_core.engine import layout as Lo
from sim_core.engine.kernel import _controller_output
from sim_core.model.plant import PlantParams, accelerations

# The lab's counterweighted simulation plant, by hand from presets/_sim-plant.toml:
# I = m l^2 + M L1^2 + i1, i2 = M r^2 / 2, m0 = m l + M L1.
I_SIM = 1.0 * 0.25**2 + 1.0 * 0.3**2 + 0.01  # 0.1625 kg m^2
I2_SIM = 0.5 * 1.0 * 0.14**2
M0G_SIM = (1.0 * -0.25 + 1.0 * 0.3) * 9.81


def s2(**extra: Any) -> dict[str, Any]:
    """sim-s2 as the preset says (reading lab-choices: no overrides), with ``extra`` on top."""
    return load_preset("sim-s2").config({k.replace("__", "."): v for k, v in extra.items()})


def closed_form_roots(alpha1: float, dI: float, m0_model_g: float, m0_true_g: float) -> np.ndarray:
    """Roots of (dI - alpha1) s^2 - (1 + alpha1 m0_model g) s - m0_true g = 0 (issue 9)."""
    return np.sort_complex(np.roots([dI - alpha1, -(1 + alpha1 * m0_model_g), -m0_true_g]))


@pytest.mark.parametrize("controller", ["astw", "stw", "smc", "rise"])
@pytest.mark.parametrize(
    ("dI_pct", "dm0_pct", "alpha1"), [(0, 0, 0.05), (200, 200, 0.05), (200, 200, 0.4), (20, 0, 0.1)]
)
def test_zero_dynamics_and_jacobian_match_the_closed_form(
    controller: str, dI_pct: float, dm0_pct: float, alpha1: float
) -> None:
    cfg = s2(
        controller__name=controller,
        uncertainty__dI=dI_pct,
        uncertainty__dm0=dm0_pct,
        **{f"controller__{controller}__alpha1": alpha1},
    )
    a = analyse(cfg)
    expected = closed_form_roots(alpha1, I_SIM * dI_pct / 100, M0G_SIM, M0G_SIM * (1 + dm0_pct / 100))
    got = np.sort_complex(np.array(a.zero_dynamics.eigenvalues))  # type: ignore[union-attr]
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    # the numerical Jacobian with the equivalent control: the sigma eigenvalue 0 and the zero dynamics
    jac = sorted(a.eigenvalues, key=abs)
    assert abs(jac[0]) < 1e-6
    np.testing.assert_allclose(np.sort_complex(np.array(jac[1:])), expected, rtol=1e-6)
    assert a.zero_dynamics.stable == (I_SIM * dI_pct / 100 < alpha1)  # type: ignore[union-attr]


@pytest.mark.parametrize("alpha1", [0.01, 0.05, 0.4])
def test_margin_is_alpha1_and_the_jacobian_flips_there(alpha1: float) -> None:
    a = analyse(s2(controller__astw__alpha1=alpha1))
    assert a.margin is not None
    assert a.margin.dI_max == pytest.approx(alpha1, rel=1e-12)
    assert a.margin.percent == pytest.approx(100 * alpha1 / I_SIM, rel=1e-12)
    # independent of the closed form: the numerical Jacobian just below and just above
    for factor, stable in ((0.999, True), (1.001, False)):
        b = analyse(s2(controller__astw__alpha1=alpha1, uncertainty__dI=factor * 100 * alpha1 / I_SIM))
        nonzero = [z for z in b.eigenvalues if abs(z) > 1e-6]
        assert all(z.real < 0 for z in nonzero) == stable, (factor, b.eigenvalues)
        assert b.margin is not None and b.margin.stable == stable


def test_margin_does_not_depend_on_k1_or_the_adaptation() -> None:
    base = analyse(s2())
    other = analyse(s2(controller__astw__k1_0=5000.0, controller__astw__omega1=1.0, controller__astw__mu=0.5))
    assert base.margin is not None and other.margin is not None
    assert other.margin.dI_max == base.margin.dI_max
    np.testing.assert_allclose(other.eigenvalues, base.eigenvalues, atol=1e-9)


def test_model_uncertainty_target_moves_the_sign_of_dI() -> None:
    # uncertainty in the controller's model: I_model = I (1 + 2), I_true = I -> dI = -2 I < alpha1
    a = analyse(s2(uncertainty__target="model"))
    assert a.margin is not None and a.margin.dI == pytest.approx(-2 * I_SIM) and a.margin.stable
    assert "uncertainty.dI > -30.77 %" in a.margin.key_limit


def _kernel_closed_loop_rhs(p: np.ndarray, x: np.ndarray) -> np.ndarray:
    """d/dt [theta1, theta1_dot, theta2_dot] under the kernel's LQR output (ideal actuator and sensors)."""
    d = np.zeros(Lo.N_D)
    tau = _controller_output(float(p[Lo.P_CTRL]), p, np.zeros(Lo.N_C), np.array([x[0], x[1], 0.0, x[2]]), d)
    th1dd, th2dd = accelerations(p, 0.0, x[0], x[1], x[2], tau, True)
    return np.array([x[1], th1dd, th2dd])


@pytest.mark.parametrize("dI_pct", [0.0, 100.0])
def test_lqr_jacobian_is_a_minus_bk_and_agrees_with_the_kernel(dI_pct: float) -> None:
    cfg = resolve({"controller.name": "lqr", "uncertainty.dI": dI_pct, "uncertainty.dm0": 50.0})
    a = analyse(cfg)
    model = PlantParams(I=I_SIM, i2=I2_SIM, m0=M0G_SIM / 9.81, g=9.81)
    true = PlantParams(I=I_SIM * (1 + dI_pct / 100), i2=I2_SIM, m0=1.5 * M0G_SIM / 9.81, g=9.81)
    K = lqr.lqr_gain(model, 1e-3, (100.0, 1.0, 1e-3), 1.0).reshape(1, 3)
    A, B = lqr.linearised(true)
    exact = np.sort_complex(np.linalg.eigvals(A - B @ K))
    np.testing.assert_allclose(np.sort_complex(np.array(a.eigenvalues)), exact, rtol=1e-10)
    p = pack(cfg)
    h = 1e-6
    J = np.column_stack(
        [(_kernel_closed_loop_rhs(p, h * e) - _kernel_closed_loop_rhs(p, -h * e)) / (2 * h) for e in np.eye(3)]
    )
    np.testing.assert_allclose(J, A - B @ K, rtol=1e-6, atol=1e-6 * np.abs(A - B @ K).max())
    assert a.margin is not None and a.margin.dI_max is not None
    # the margin is where eig(A - B K) of the plant with I_model + dI_max crosses the axis
    for factor, stable in ((0.999, True), (1.001, False)):
        At, Bt = lqr.linearised(PlantParams(I_SIM + factor * a.margin.dI_max, I2_SIM, true.m0, 9.81))
        assert all(z.real < 0 for z in np.linalg.eigvals(At - Bt @ K)) == stable


@pytest.mark.parametrize(
    ("preset", "controller"), [("sim-s2", "astw"), ("exp1-rise", "rise"), ("exp1-smc", "smc"), ("exp1-lqr", "lqr")]
)
def test_discrete_poles_tend_to_the_continuous_ones(preset: str, controller: str) -> None:
    errors = []
    for dt in (1e-3, 1e-4, 1e-5):
        extra = {"sim.dt": dt, "uncertainty.dI": 0.0, "uncertainty.dm0": 0.0, "sensors.mode": "ideal"}
        a = analyse(load_preset(preset).config(extra))
        assert a.controller == controller
        z = np.array(a.discrete_poles)
        if controller in ("astw", "stw"):  # the discrete equivalent control puts sigma's pole at 0
            z = z[np.abs(z) > 1e-9]
            cont = np.array(a.zero_dynamics.eigenvalues)  # type: ignore[union-attr]
        else:
            cont = np.array(a.linear_law_eigenvalues)
        mapped = np.sort_complex(np.log(z.astype(complex)) / dt)
        errors.append(np.abs(mapped - np.sort_complex(cont)).max() / np.abs(cont).max())
    assert errors[-1] < 1e-3
    assert errors[2] < errors[1] < errors[0] or errors[0] < 1e-9


def _tail_max_theta1(cfg: dict[str, Any], tail: float = 2.0) -> tuple[float, float]:
    sim = Simulation(cfg)
    sim.run()
    assert not sim.diverged
    log = sim.log
    last = log[log[:, Lo.L_T] > log[-1, Lo.L_T] - tail]
    return float(np.abs(last[:, Lo.L_TH1]).max()), float(log[-1, Lo.L_K1])


@pytest.mark.integration  # long runs (several s)
@pytest.mark.parametrize("theta1_0", [0.1, math.pi / 2])
def test_simulations_below_and_above_the_margin_behave_as_predicted(theta1_0: float) -> None:
    # sim-s2's ASTW (m0 at +200 %): dI at 0.8x the margin stays up, at 1.2x it does not.
    margin = analyse(s2()).margin
    assert margin is not None and margin.percent is not None
    below = s2(uncertainty__dI=0.8 * margin.percent, init__theta1=theta1_0, sim__duration=10.0)
    above = s2(uncertainty__dI=1.2 * margin.percent, init__theta1=theta1_0, sim__duration=10.0)
    assert analyse(below).stable and not analyse(above).stable
    th_below, _ = _tail_max_theta1(below)
    th_above, k1_above = _tail_max_theta1(above)
    assert th_below < 0.01  # balanced: |theta1| < 0.01 rad over the last 2 s
    assert th_above > 0.3  # off the upright by more than 0.3 rad over the last 2 s
    assert k1_above > 5000  # and k1 still rising: sigma never enters the mu band


def test_cli_analyze_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["analyze", "--preset", "sim-s2", "--reading", "lab-choices", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["reading"] == "lab-choices" and doc["controller"] == "astw"
    assert doc["margin"]["dI_max"] == pytest.approx(0.05)
    assert doc["margin"]["percent_of_I_model"] == pytest.approx(100 * 0.05 / I_SIM)
    assert doc["margin"]["stable"] is False and doc["zero_dynamics"]["stable"] is False
    roots = sorted(z["re"] for z in doc["zero_dynamics"]["eigenvalues"])
    np.testing.assert_allclose(roots, closed_form_roots(0.05, 2 * I_SIM, M0G_SIM, 3 * M0G_SIM).real, rtol=1e-9)
    assert len(doc["eigenvalues"]) == 3 and len(doc["discrete_poles"]) == 3 and doc["dt"] == 1e-3


def test_cli_analyze_text_and_set(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["analyze", "--preset", "sim-s2", "--reading", "lab-choices", "--set", "controller.astw.alpha1=0.4"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "< 0.4 kg m^2" in out and f"{100 * 0.4 / I_SIM:.4g} % of I_model" in out and "poles z:" in out


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--preset", "no-such"], "no-such"),
        (["--preset", "sim-s2", "--reading", "no-such"], "reading"),
        (["--preset", "sim-s2", "--set", "controller.astw.alpha1=-1"], "controller.astw.alpha1"),
        (["--preset", "sim-s2", "--set", "uncertainty.dI=nan"], "uncertainty.dI"),
        (["--preset", "sim-s2", "--variant", "9"], "--variant"),
        (["--preset", "sim-s2", "--set", "plant.i1=0", "--set", "plant.l=0", "--set", "plant.L1=0"], "plant.i1"),
        (["--preset", "sim-s2", "--bogus"], "unrecognized"),
        (["--preset"], "--preset"),
    ],
)
def test_cli_analyze_bad_input_exits_2(args: list[str], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    """In this process (tests/core/test_cli_bad_input.py runs the CLI as a process too)."""
    status: str | int | None
    try:
        status = main(["analyze", *args])
    except SystemExit as exc:  # argparse
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2, err
    assert "error:" in err and needle in err and err.count("\n") == 1


def test_sim_s2_description_states_the_computed_margins() -> None:
    import re

    from sim_core.config.readings import reading_overrides

    text = load_preset("sim-s2").description
    stated = {
        "lab-choices": float(re.search(r"= ([0-9.]+) % of I, so 200 %", text).group(1)),  # type: ignore[union-attr]
        "paper-alpha1": float(re.search(r"paper-alpha1 .*? is ([0-9.]+) %", text).group(1)),  # type: ignore[union-attr]
        "remark7-plant": float(re.search(r"remark7-plant .*? ([0-9.]+) %\.", text).group(1)),  # type: ignore[union-attr]
    }
    for reading, pct in stated.items():
        margin = analyse(load_preset("sim-s2").config(reading_overrides(reading, "sim-s2"))).margin
        assert margin is not None and margin.percent is not None
        assert pct == pytest.approx(margin.percent, abs=0.051 if pct < 100 else 0.51), reading
    zd = analyse(s2()).zero_dynamics
    assert zd is not None
    assert "-1.11 and +4.83 1/s" in text
    np.testing.assert_allclose(sorted(z.real for z in zd.eigenvalues), [-1.11, 4.83], atol=0.006)


@pytest.mark.parametrize("scale", [1e-4, 0.3, 7.0, 300.0])
def test_matrix_exponential_matches_scipy(scale: float) -> None:
    import scipy.linalg

    from sim_core.analysis import expm_small

    rng = np.random.default_rng(3)
    M = scale * rng.standard_normal((4, 4))
    np.testing.assert_allclose(
        expm_small(M), scipy.linalg.expm(M), rtol=1e-10, atol=1e-12 * np.abs(scipy.linalg.expm(M)).max()
    )


def _linear_prediction(a: Any, cfg: dict[str, Any], theta1_0: float, steps: int) -> np.ndarray:
    """theta1_k of the sampled linear loop from theta1(0) = theta1_0, the rest at rest."""
    from sim_core.analysis import (
        linear_law,
        plant_linearisation,
        sampled_loop,
        sensor_model,
    )
    from sim_core.config.values import pack as pack_cfg

    p = pack_cfg(cfg)
    A, B = plant_linearisation(p)
    law = linear_law(cfg, p, CONTROLLERS[cfg["controller.name"]].initial_state(cfg), np.zeros((1, 3)))
    F = sampled_loop(A, B, law, cfg["sim.dt"], sensor_model(cfg))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(F)), np.sort_complex(np.array(a.discrete_poles)))
    z = np.zeros(F.shape[0])
    z[0] = theta1_0
    z[2] = cfg["init.theta2_dot"]
    if sensor_model(cfg) is not None:
        z[3] = theta1_0  # the first sample: previous angle = this one, speed estimates 0
    out = np.empty(steps)
    for k in range(steps):
        out[k] = z[0]
        z = F @ z
    return out


def _on_the_surface(cfg: dict[str, Any], theta1: float) -> float:
    """theta2_dot (rad/s) with sigma(theta1, 0, theta2_dot) = 0, on the kernel's own sigma."""
    import scipy.optimize

    from sim_core.controllers.common import sliding_variable

    p = pack(cfg)
    d = np.zeros(Lo.N_D)
    return float(
        scipy.optimize.brentq(
            lambda w: sliding_variable(p, np.array([theta1, 0.0, 0.0, w]), d), -10.0, 10.0, xtol=1e-15
        )
    )


@pytest.mark.parametrize(
    ("preset", "extra"),
    [
        ("exp1-lqr", {}),  # testbed sensors (raw differences), 12 V motor, back-EMF compensation
        ("exp1-lqr", {"sensors.velocity_tau": 0.02}),
        ("exp1-rise", {"controller.rise.beta": 0.0, "sensors.mode": "ideal"}),
        ("exp1-smc", {"controller.smc.gamma": 0.0}),
        ("exp1-lqr", {"sensors.mode": "ideal"}),
    ],
)
def test_sampled_loop_predicts_the_kernel_step_by_step(preset: str, extra: dict[str, Any]) -> None:
    # noise and quantisation off: the kernel's own run from a small tilt follows the sampled
    # linear loop (the sign/adaptive terms switched off where the law has them)
    quiet = {"sensors.inclinometer_noise": 0.0, "sensors.inclinometer_resolution": 0.0, "sensors.encoder_cpr": 1e9}
    theta1_0 = 1e-3
    cfg = load_preset(preset).config({**quiet, **extra, "init.theta1": theta1_0, "sim.duration": 1.2})
    if cfg["controller.name"] == "rise":  # start on sigma = 0: RISE subtracts sigma(0) (an offset)
        cfg["init.theta2_dot"] = _on_the_surface(cfg, theta1_0)
    a = analyse(cfg)
    sim = Simulation(cfg)
    sim.run()
    got = sim.log[:, Lo.L_TH1]
    want = _linear_prediction(a, cfg, theta1_0, len(got))
    assert np.abs(got).max() > 0.2 * theta1_0  # something to compare over the whole second
    np.testing.assert_allclose(got, want, atol=5e-4 * theta1_0)  # ideal-sensor model: off by 2-19 %


@pytest.mark.parametrize("dI_pct", [0.0, 20.0, 40.0, 200.0])
def test_input_gain_of_sigma_changes_sign_at_the_margin(dI_pct: float) -> None:
    # by hand: sigma_dot's torque coefficient is (alpha1 - dI)/I_true, times Theta = i2 I/(I + i2)
    a = analyse(s2(uncertainty__dI=dI_pct))
    theta = I2_SIM * I_SIM / (I_SIM + I2_SIM)
    expected = theta * (0.05 - I_SIM * dI_pct / 100) / (I_SIM * (1 + dI_pct / 100))
    gain = a.sigma_input_gain
    assert gain is not None and gain == pytest.approx(expected, rel=1e-6)
    assert (gain > 0) == (a.margin is not None and a.margin.stable)


def test_at_the_boundary_there_is_no_equivalent_control_and_no_crash(capsys: pytest.CaptureFixture[str]) -> None:
    # alpha1 = dI = 0: the torque does not reach sigma_dot; reported, not a division by zero
    a = analyse(s2(controller__astw__alpha1=0.0, uncertainty__dI=0.0))
    assert a.jacobian is None and a.eigenvalues == () and a.discrete_poles == () and not a.discrete_stable
    assert a.zero_dynamics is not None and not a.zero_dynamics.stable
    json.dumps(a.to_json(), allow_nan=False)
    argv = ["analyze", "--preset", "sim-s2", "--reading", "lab-choices"]
    assert main([*argv, "--set", "controller.astw.alpha1=0", "--set", "uncertainty.dI=0"]) == 0
    assert "boundary (dI = alpha1)" in capsys.readouterr().out


@pytest.mark.integration  # every preset x reading: about 2 s
def test_every_preset_under_every_reading_analyses_to_strict_json() -> None:
    from sim_core.config.presets import list_presets
    from sim_core.config.readings import reading_names, reading_overrides

    for name in list_presets():
        for reading in reading_names():
            a = analyse(load_preset(name).config(reading_overrides(reading, name)))
            doc = json.dumps(a.to_json(), allow_nan=False)
            assert a.eigenvalues and a.discrete_poles, (name, reading)
            assert '"margin": null' not in doc or a.controller == "none", (name, reading)


@pytest.mark.parametrize("preset", ["sim-s2", "exp2-astw"])
def test_every_controller_analyses_to_strict_json(preset: str) -> None:
    from sim_core import CONTROLLER_NAMES

    for name in CONTROLLER_NAMES:
        a = analyse(load_preset(preset).config({"controller.name": name}))
        json.dumps(a.to_json(), allow_nan=False)
        assert a.eigenvalues and a.discrete_poles, name
        assert (a.zero_dynamics is not None) == (name in ("stw", "astw", "smc", "rise")), name
    # without a controller the upright is unstable (m0 g > 0): an eigenvalue in the right half-plane
    none = analyse(load_preset(preset).config({"controller.name": "none"}))
    assert max(z.real for z in none.eigenvalues) > 0 and not none.discrete_stable
    if preset == "sim-s2":  # the inverted pendulum's own +sqrt(m0 g / I) (both at +200 %)
        assert max(z.real for z in none.eigenvalues) == pytest.approx(math.sqrt(3 * M0G_SIM / (3 * I_SIM)), rel=1e-6)
