"""The analysis's gain-dependent check and verdict (sim_core.analysis.gains, verify, verdict) against
hand derivations, scipy, iterated maps and the lab's own full runs (issue 29, item 4)."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from scipy.integrate import quad

from iwip_lab.cli.main import main
from sim_core import Simulation
from sim_core import metrics as M
from sim_core.analysis import analyse, reaching
from sim_core.analysis.gains import fall_time
from sim_core.analysis.linear import upright_params
from sim_core.config.scenario import Scenario
from sim_core.controllers import CONTROLLERS
from sim_core.engine import layout as Lo
from sim_core.engine.kernel import _controller_output, _controller_update
from sim_core.model.plant import derive_plant

STW_CLEAN = {  # the lab's ideal simulation plant, no disturbance, the paper's simulation STW gains
    "controller.name": "stw",
    "controller.stw.k1": 195.0,
    "controller.stw.k2": 2.43,
    "controller.stw.alpha1": 0.05,
    "init.theta1": 0.05,
}


def config(preset: str, sets: dict[str, Any] | None = None, reading: str | None = None) -> dict[str, Any]:
    """The scenario's configuration (default reading unless ``reading``) with ``sets`` on top."""
    return Scenario(preset, reading=reading).config(dict(sets or {}))


def analyze_json(args: list[str], capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    """``iwip-lab analyze ... --json`` parsed."""
    assert main(["analyze", *args, "--json"]) == 0
    return dict(json.loads(capsys.readouterr().out))


@pytest.mark.parametrize("reading", ["remark7-plant", "lab-choices"])
def test_astw_with_theta_1e_6_is_not_verified_with_the_reason(reading: str, capsys: pytest.CaptureFixture[str]) -> None:
    """The linearisation calls it stable; the run falls (|theta1| > pi/2 at 5 s): the verdict says so."""
    args = ["--preset", "sim-s1-case1", "--reading", reading, "--set", "controller.astw.Theta=1e-6"]
    doc = analyze_json(args, capsys)
    assert doc["stable"] is True and doc["discrete_stable"] is True  # what the linearisation alone says
    assert doc["verdict"] in ("not verified", "unstable")
    reasons = " ".join(doc["verdict_reasons"])
    assert "reaching at the initial condition" in reasons and "the pendulum fell" in reasons
    assert doc["reaching"]["ok"] is False and doc["reaching"]["t_reach"] > doc["reaching"]["t_fall"]
    # the run itself, independently: the lab's simulation from x0 has fallen at 5 s
    sim = Simulation(config("sim-s1-case1", {"controller.astw.Theta": 1e-6}, reading))
    sim.run(5.0)
    assert abs(sim.log[-1, Lo.L_TH1]) > math.pi / 2
    assert doc["verification"]["final_theta1"] == pytest.approx(sim.log[-1, Lo.L_TH1])
    assert main(["analyze", *args]) == 0
    text = capsys.readouterr().out
    assert "verdict: UNSTABLE" in text or "verdict: NOT VERIFIED" in text
    assert "[equivalent control, linearised at the upright: cannot see the switching gains" in text


def test_a_converging_preset_stays_verified(capsys: pytest.CaptureFixture[str]) -> None:
    """sim-s1-case1 as the default reading has it: its full 10 s run settles unsaturated."""
    doc = analyze_json(["--preset", "sim-s1-case1"], capsys)
    assert doc["verdict"] == "verified", doc["verdict_reasons"]
    assert doc["reaching"]["ok"] and doc["chattering"]["ok"] and doc["verification"]["ok"]
    sim = Simulation(config("sim-s1-case1"))
    sim.run()
    m = M.compute(sim.log, sim.dt)
    assert m["settling_time"] is not None and m["saturated_time"] == 0.0


def test_exp1_astw_reports_its_saturation(capsys: pytest.CaptureFixture[str]) -> None:
    """Saturated most of the time: not verified, the fraction that of the lab's own metrics."""
    doc = analyze_json(["--preset", "exp1-astw"], capsys)
    assert doc["stable"] is True and doc["verdict"] == "not verified"
    v = doc["verification"]
    sim = Simulation(config("exp1-astw"))
    sim.run(v["duration"])
    assert v["saturated_fraction"] == pytest.approx(M.compute(sim.log, sim.dt)["saturated_time"] / v["duration"])
    assert v["saturated_fraction"] > 0.9
    assert any("saturated" in r for r in doc["verdict_reasons"])
    assert doc["chattering"]["tau_swing"] > doc["chattering"]["tau_reach"]  # the sampled swing past the motor


@pytest.mark.parametrize("theta1_0", [0.1, 0.7, math.pi / 2])
@pytest.mark.parametrize("alpha1", [0.05, 0.4])
def test_reaching_torque_and_input_gain_match_the_hand_derivation(theta1_0: float, alpha1: float) -> None:
    """At rest (z1 = 0), ideal actuator, I_true = I_model: sigma_dot = -(I + alpha1) m0 g sin(theta1) / I
    + alpha1 tau / I, so tau_needed = (I + alpha1) m0 g sin(theta1) / alpha1, b = Theta alpha1 / I, and
    Psi = sigma_dot at tau = Upsilon sin(theta1)."""
    cfg = config("sim-s1-case1", {"init.theta1": theta1_0, "controller.astw.alpha1": alpha1})
    r = reaching(cfg, CONTROLLERS["astw"].initial_state(cfg))
    model = derive_plant(cfg)
    m0g, inertia, s = model.m0 * model.g, model.I, math.sin(theta1_0)
    p = upright_params(cfg)
    theta, ups = p[Lo.P_THETA], p[Lo.P_UPS]
    assert r.tau_needed == pytest.approx((inertia + alpha1) * m0g * s / alpha1, rel=1e-6)
    assert r.b == pytest.approx(theta * alpha1 / inertia, rel=1e-6)
    assert r.psi == pytest.approx(-(inertia + alpha1) * m0g * s / inertia + alpha1 * ups * s / inertia, rel=1e-6)
    sigma0 = -theta1_0 + alpha1 * (-m0g * s)
    assert r.sigma0 == pytest.approx(sigma0, rel=1e-12)
    assert r.u_needed == pytest.approx((r.tau_needed - ups * s) / theta, rel=1e-6)


@pytest.mark.parametrize("theta1_0", [0.1, math.pi / 2])
def test_fall_time_matches_the_energy_integral(theta1_0: float) -> None:
    """No wheel torque: I theta1_ddot = m0 g sin(theta1), so t = integral of d theta / sqrt(2 m0 g (cos theta0 - cos theta) / I)."""
    cfg = config("sim-s1-case1", {"init.theta1": theta1_0})
    plant = derive_plant(cfg)
    m0g, inertia = plant.m0 * plant.g, plant.I

    def dt_dtheta(th: float) -> float:
        return 1.0 / math.sqrt(2 * m0g * (math.cos(theta1_0) - math.cos(th)) / inertia)

    expected, _ = quad(dt_dtheta, theta1_0, math.pi, limit=200)
    x0 = np.array([theta1_0, 0.0, 0.0])
    assert fall_time(upright_params(cfg), x0) == pytest.approx(expected, abs=2e-3)


def test_astw_reaching_time_matches_the_kernel_law_iterated_at_frozen_sigma() -> None:
    """t_reach against the kernel's own ASTW output and update, stepped at dt with sigma frozen at sigma0."""
    cfg = config("sim-s1-case1", {"controller.astw.Theta": 1e-3})
    c = CONTROLLERS["astw"].initial_state(cfg).astype(np.float64)
    r = reaching(cfg, c.copy())
    assert r.t_reach is not None and r.t_reach > 0
    p = upright_params(cfg)
    dt = 1e-4
    m = np.array([cfg["init.theta1"], cfg["init.theta1_dot"], 0.0, cfg["init.theta2_dot"]])
    d = np.zeros(Lo.N_D)
    cid = float(CONTROLLERS["astw"].id)
    t = 0.0
    while True:
        _controller_output(cid, p, c, m, d)
        if abs(d[Lo.D_U]) >= r.u_needed:
            break
        _controller_update(cid, p, c, d, 0.0, dt)
        t += dt
    assert r.t_reach == pytest.approx(t, abs=3 * dt)


def test_sampled_band_is_the_period_two_orbit_of_the_lab_s_own_run() -> None:
    """k2 = 0: the lab's full simulation ends on the orbit |sigma| = (b k1 dt)^2 / 4 and the torque
    swings by Theta k1 (b k1 dt) / 2, as derived (a superattracting period-2 cycle)."""
    cfg = config("sim-s1-case1", {**STW_CLEAN, "controller.stw.k2": 0.0})
    a = analyse(cfg, verify_seconds=None)
    assert a.band is not None and a.sigma_input_gain is not None
    b, k1, dt = a.sigma_input_gain, 195.0, float(cfg["sim.dt"])
    assert a.band.sigma_band == pytest.approx((b * k1 * dt) ** 2 / 4, rel=1e-12)
    sim = Simulation(cfg)
    sim.run(20.0)
    tail = sim.log[-1000:]
    assert np.max(np.abs(tail[:, Lo.L_SIGMA])) == pytest.approx(a.band.sigma_band, rel=1e-3)
    swing = (tail[:, Lo.L_TAU].max() - tail[:, Lo.L_TAU].min()) / 2
    assert swing == pytest.approx(a.band.tau_swing, rel=1e-3)


def test_sampled_band_scales_as_dt_squared_and_bounds_the_run_with_k2() -> None:
    """Levant's O(dt^2): halving dt quarters the band; with k2 > 0 the run's band stays within 2x of it."""
    bands = []
    for dt in (1e-3, 5e-4):
        cfg = config("sim-s1-case1", {**STW_CLEAN, "sim.dt": dt})
        a = analyse(cfg, verify_seconds=None)
        assert a.band is not None
        sim = Simulation(cfg)
        sim.run(20.0)
        measured = float(np.max(np.abs(sim.log[-round(1 / dt) :, Lo.L_SIGMA])))
        assert a.band.sigma_band <= measured < 2 * a.band.sigma_band
        bands.append(a.band.sigma_band)
    assert bands[0] / bands[1] == pytest.approx(4.0, rel=1e-9)


def test_astw_runaway_gain_predicts_scenario_3_s_climbing_k1() -> None:
    """k1* = 2 sqrt(mu) / (b dt): at 1 ms the 5 s run ends above it and k1 goes on climbing (20 s:
    at its peak at the end, far above); at 0.2 ms it ends below and k1 comes back down."""
    coarse = analyse(config("sim-s3-astw"))
    assert coarse.band is not None and coarse.band.k1_runaway is not None
    assert coarse.verdict[0] == "not verified" and any("k1*" in r for r in coarse.verdict[1])
    sim = Simulation(config("sim-s3-astw"))
    sim.run(20.0)
    k1 = sim.log[:, Lo.L_K1]
    assert k1[-1] == pytest.approx(k1.max()) and k1[-1] > 5 * coarse.band.k1_runaway
    fine = analyse(config("sim-s3-astw", {"sim.dt": 2e-4}))
    assert fine.verdict[0] == "verified", fine.verdict[1]
    assert fine.band is not None and fine.band.k1_runaway == pytest.approx(5 * coarse.band.k1_runaway)
    sim = Simulation(config("sim-s3-astw", {"sim.dt": 2e-4}))
    sim.run(20.0)
    k1 = sim.log[:, Lo.L_K1]
    assert k1.max() < fine.band.k1_runaway and k1[-1] < k1.max()


def test_no_verification_run_is_not_verified(capsys: pytest.CaptureFixture[str]) -> None:
    doc = analyze_json(["--preset", "sim-s1-case1", "--no-verify"], capsys)
    assert doc["verification"] is None and doc["verdict"] == "not verified"
    assert doc["verdict_reasons"] == ["no verification run"]
