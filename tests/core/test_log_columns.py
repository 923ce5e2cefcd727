"""The log's columns mean what their names say: z1 true vs z1_model, u_cmd and tau_cmd per command type."""

from __future__ import annotations

import numpy as np
import pytest

from sim_core import metrics
from sim_core.config.presets import load_preset
from sim_core.io.logcsv import column_units
from sim_core.model.actuator import command_unit

from .helpers import col, run

UNCERTAIN = {
    "controller.name": "astw",
    "uncertainty.dI": 100.0,
    "uncertainty.dm0": 50.0,
    "sensors.mode": "ideal",
    "init.theta1": 0.3,
    "sim.dt": 1e-3,
}


def _momentum_residual(z1: np.ndarray, t: np.ndarray, m0g: float, theta1: np.ndarray) -> float:
    """Max |z1(t) - z1(0) - integral of m0 g sin(theta1)| (trapezoid), kg m^2/s."""
    rhs = m0g * np.sin(theta1)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rhs[1:] + rhs[:-1]) * np.diff(t))])
    return float(np.max(np.abs((z1 - z1[0]) - integral)))


def test_logged_z1_is_the_true_momentum_and_z1_model_the_controllers() -> None:
    sim = run(UNCERTAIN, duration=3.0)
    plant, model = sim.plant, sim.model
    assert plant.I == pytest.approx(2.0 * model.I)
    t, th1 = col(sim, "t"), col(sim, "theta1")
    z1, z1_model = col(sim, "z1"), col(sim, "z1_model")
    # conservation oracle: dz1/dt = m0_true g sin(theta1), whatever the wheel torque does
    scale = float(np.max(np.abs(z1)))
    assert _momentum_residual(z1, t, plant.m0 * plant.g, th1) < 1e-5 * max(1.0, scale)
    assert np.max(np.abs(col(sim, "tau"))) > 0.5  # the wheel torque really acted
    # the controller's z1 (the model's I) does not obey it, with either m0
    for m0 in (plant.m0, model.m0):
        assert _momentum_residual(z1_model, t, m0 * plant.g, th1) > 100 * _momentum_residual(
            z1, t, plant.m0 * plant.g, th1
        )
    # z1_model is what the controller's reference is built on: theta1d = -arctan(z1_model) (26)
    assert np.allclose(col(sim, "theta1d"), -np.arctan(z1_model), rtol=0, atol=1e-14)
    # without uncertainty and with ideal sensors the two agree
    nominal = run({**UNCERTAIN, "uncertainty.dI": 0.0, "uncertainty.dm0": 0.0}, duration=0.5)
    assert np.allclose(col(nominal, "z1"), col(nominal, "z1_model"), rtol=1e-14, atol=1e-15)


def test_voltage_command_logs_the_voltage_as_u_cmd_and_a_torque_as_tau_cmd() -> None:
    over = {**load_preset("exp1-astw").overrides, "actuator.command": "voltage", "controller.astw.Theta": 0.0092}
    sim = run(over, duration=2.0)
    assert command_unit(sim.config) == "V"
    u_cmd, volt, sat = col(sim, "u_cmd"), col(sim, "voltage"), col(sim, "saturated")
    free = sat == 0.0
    assert free.sum() > 10
    assert np.array_equal(u_cmd[free], volt[free])  # unsaturated: the controller's output is the voltage
    assert np.all(np.abs(u_cmd[~free]) >= 12.0)
    kt, ke, r = sim.config["actuator.kt"], sim.config["actuator.ke"], sim.config["actuator.resistance"]
    th2d_meas = col(sim, "theta2_dot_meas")
    assert np.allclose(col(sim, "tau_cmd"), kt * (u_cmd - ke * th2d_meas) / r, rtol=1e-12, atol=1e-12)
    # u_cmd = Theta u + Upsilon, in volts
    assert np.allclose(u_cmd, col(sim, "Theta") * col(sim, "u") + col(sim, "Upsilon"), rtol=1e-12, atol=1e-12)
    units = column_units(command_unit(sim.config))
    assert (units["u_cmd"], units["tau_cmd"], units["Theta"], units["Upsilon"]) == ("V", "N m", "V s^2/rad", "V")


def test_torque_command_logs_the_torque_in_both_columns_and_the_drives_voltage() -> None:
    over = {**load_preset("exp1-stw").overrides, "sensors.mode": "ideal"}
    sim = run(over, duration=2.0)
    assert command_unit(sim.config) == "N m"
    tau_cmd, u_cmd = col(sim, "tau_cmd"), col(sim, "u_cmd")
    assert np.array_equal(tau_cmd, u_cmd)
    free = col(sim, "saturated") == 0.0
    kt, ke, r = sim.config["actuator.kt"], sim.config["actuator.ke"], sim.config["actuator.resistance"]
    v_drive = r * tau_cmd / kt + ke * col(sim, "theta2_dot_meas")
    assert np.allclose(col(sim, "voltage")[free], v_drive[free], rtol=1e-12, atol=1e-12)
    assert column_units("N m")["Theta"] == "kg m^2"


def test_a_noisy_sensor_smc_chatters_on_its_output_only_through_the_noise() -> None:
    # Experiment 1's SMC: its tanh boundary layer is smooth, so with ideal sensors its output hardly
    # varies; the testbed's inclinometer noise, amplified by K / phi, is what makes it chatter.
    base = load_preset("exp1-smc").overrides
    ch = {}
    for mode in ("testbed", "ideal"):
        sim = run({**base, "sensors.mode": mode}, duration=10.0)
        assert not sim.diverged
        ch[mode] = metrics.compute(sim.log, sim.dt)["chattering_cmd"]
    assert ch["testbed"] > 1.0  # N m/s
    assert ch["ideal"] < 0.05 * ch["testbed"]


def test_simulate_json_states_the_units_of_the_command(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from iwip_lab.cli.main import main

    args = ["simulate", "--preset", "exp1-astw", "--duration", "0.3", "--json"]
    assert main([*args, "--set", "actuator.command=voltage"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["units"]["columns"]["u_cmd"] == "V" and doc["units"]["columns"]["tau_cmd"] == "N m"
    assert doc["units"]["metrics"]["chattering_cmd"] == "V/s" and doc["units"]["metrics"]["chattering"] == "N m/s"
    assert set(doc["units"]["metrics"]) == set(doc["metrics"])
    assert main(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["units"]["columns"]["u_cmd"] == "N m" and doc["units"]["columns"]["Theta"] == "kg m^2"
