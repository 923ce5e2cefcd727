"""Determinism, live changes, replay, divergence, sensors, actuator and disturbances."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

from sim_core import ConfigError, Simulation, replay
from sim_core.config.presets import load_preset
from sim_core.engine.layout import L
from sim_core.io.logcsv import write_csv

from .helpers import col, run


def _csv(sim: Simulation) -> str:
    buf = io.StringIO()
    write_csv(sim.log, buf)
    return buf.getvalue()


def test_same_config_and_seed_give_a_byte_identical_csv() -> None:
    over = {**load_preset("exp2-astw").overrides, "sim.duration": 25.0}
    a, b = run(over), run(over)
    assert _csv(a) == _csv(b)
    c = run({**over, "sim.seed": 2})
    assert _csv(c) != _csv(a)  # the seed really drives the noise


def test_splitting_a_run_into_calls_changes_nothing() -> None:
    over = load_preset("exp1-stw").overrides
    whole = run(over, duration=3.0)
    parts = Simulation(over)
    rng = np.random.default_rng(3)
    while parts.k < whole.k:
        parts.step(min(int(rng.integers(1, 40)), whole.k - parts.k))
    assert np.array_equal(parts.log, whole.log, equal_nan=True)


def test_live_gain_change_applies_from_the_next_step_without_resetting_state() -> None:
    base = {"controller.name": "astw"}
    ref = run(base, duration=2.0)
    sim = Simulation(base)
    sim.step(700)
    k1_before = sim.c.copy()
    sim.set({"controller.astw.omega1": 10.0, "controller.astw.mu": 0.01})
    assert np.array_equal(sim.c, k1_before)  # internal state untouched
    sim.step(1300)
    assert np.array_equal(sim.log[:700], ref.log[:700], equal_nan=True)
    # step 700 still used the k1 adapted before; its update used the new omega1
    assert sim.log[700, L["k1"]] == ref.log[700, L["k1"]]
    assert sim.log[701, L["k1"]] != ref.log[701, L["k1"]]
    assert sim.events[0].step == 700


def test_replay_reproduces_a_run_with_live_changes() -> None:
    sim = Simulation(load_preset("exp1-astw").overrides, preset="exp1-astw")
    sim.step(500)
    sim.set({"controller.astw.mu": 0.1})
    sim.step(321)
    sim.push(force=6.0)
    sim.step(400)
    sim.set({"controller.name": "stw"})
    sim.step(200)
    again = replay(sim.replay_document())
    assert again.k == sim.k
    assert _csv(again) == _csv(sim)


def test_bad_changes_are_rejected_and_change_nothing() -> None:
    sim = Simulation({})
    sim.step(10)
    before = (sim.config.copy(), sim._p.copy(), len(sim.events))
    for bad in (
        {"controller.astw.mu": -1.0},
        {"controller.astw.mu": math.nan},
        {"controller.astw.mu": "x"},
        {"nope.key": 1},
        {"controller.name": "pid"},
        {"controller.astw.mu": 0.1, "plant.g": -3},
    ):
        with pytest.raises(ConfigError) as exc:
            sim.set(bad)
        assert exc.value.key in bad
        assert sim.config == before[0] and np.array_equal(sim._p, before[1]) and len(sim.events) == before[2]


def test_non_live_keys_wait_for_reset() -> None:
    sim = Simulation({})
    sim.step(5)
    sim.set({"init.theta1": 0.2, "sim.dt": 0.002})
    assert sim.dt == 1e-3 and sim.pending == {"init.theta1": 0.2, "sim.dt": 0.002}
    sim.reset()
    assert sim.dt == 0.002 and sim.x[0] == 0.2 and sim.k == 0 and not sim.pending


def test_divergence_is_detected_and_keeps_the_log() -> None:
    sim = run({"controller.name": "none", "init.theta1": 0.05, "sim.theta1_limit": 1.0}, duration=10.0)
    assert sim.diverged
    assert sim.diverged_reason is not None and sim.diverged_reason.startswith("diverged at t = ")
    assert 0 < sim.k < 10000 and abs(sim.x[0]) > 1.0
    assert np.all(np.abs(col(sim, "theta1")) <= 1.0 + 1e-9)  # log up to the diverging step
    assert sim.step(10).shape[0] == 0  # refuses to go on
    sim.reset()
    assert not sim.diverged and sim.k == 0


def test_non_finite_state_is_divergence() -> None:
    sim = run(
        {"controller.name": "stw", "controller.stw.k1": 1e6, "controller.stw.Theta": 1e3, "sim.wheel_speed_limit": 1e9},
        duration=2.0,
    )
    assert sim.diverged


def test_testbed_sensors_quantise_differentiate_and_add_seeded_noise() -> None:
    # At the exact upright with no control the true state stays 0: what we see is the sensor.
    over = {
        "controller.name": "none",
        "init.theta1": 0.0,
        "sensors.mode": "testbed",
        "sim.dt": 0.006,
        "sensors.inclinometer_noise": 1e-3,
        "sensors.inclinometer_resolution": 1e-4,
    }
    sim = run(over, duration=30.0)
    th1_m = col(sim, "theta1_meas")
    assert np.all(col(sim, "theta1") == 0.0)
    assert np.std(th1_m) == pytest.approx(1e-3, rel=0.05)
    assert np.allclose(th1_m / 1e-4, np.round(th1_m / 1e-4), atol=1e-6)
    rate = col(sim, "theta1_dot_meas")
    assert np.allclose(rate[1:], np.diff(th1_m) / 0.006, rtol=1e-9, atol=1e-9)
    # the wheel: encoder quantum 2 pi / cpr on a spinning wheel
    spin = run({**over, "init.theta2_dot": 3.0, "sensors.encoder_cpr": 1000.0}, duration=1.0)
    q = 2 * math.pi / 1000.0
    th2_m = col(spin, "theta2_meas")
    assert np.allclose(th2_m / q, np.round(th2_m / q), atol=1e-6)
    assert np.max(np.abs(th2_m - col(spin, "theta2"))) <= q / 2 + 1e-12


def test_torque_limit_and_saturated_time() -> None:
    sim = run({"controller.name": "astw", "actuator.tau_max": 0.3}, duration=2.0)
    tau, sat = col(sim, "tau"), col(sim, "saturated")
    assert np.max(np.abs(tau)) <= 0.3 + 1e-15
    assert np.array_equal(sat == 1.0, np.abs(col(sim, "tau_cmd")) > 0.3)
    assert np.any(sat == 1.0)


def test_dc_motor_voltage_limit_and_back_emf() -> None:
    over = {**load_preset("exp1-astw").overrides, "sensors.mode": "ideal"}
    sim = run(over, duration=3.0)
    v, tau, w = col(sim, "voltage"), col(sim, "tau"), col(sim, "theta2_dot")
    assert np.max(np.abs(v)) <= 12.0 + 1e-12
    assert np.allclose(tau, 0.0302 * (v - 0.0302 * w) / 0.3, rtol=1e-12, atol=1e-12)
    assert np.any(np.abs(v) == 12.0)


def test_push_is_a_force_pulse_at_its_time_and_its_impulse_moves_z1() -> None:
    over = {
        "controller.name": "none",
        "init.theta1": 0.0,
        "sim.dt": 1e-3,
        "push.t": 0.5,
        "push.force": 10.0,
        "push.duration": 0.02,
        "push.shape": "rectangle",
        "push.height": 0.3,
    }
    sim = run(over, duration=0.6)
    f, t = col(sim, "push_force"), col(sim, "t")
    on = f != 0
    assert t[on][0] == pytest.approx(0.5) and np.count_nonzero(on) == 20 and np.all(f[on] == 10.0)
    pp = sim.plant
    z1 = (pp.I + pp.i2) * col(sim, "theta1_dot") + pp.i2 * col(sim, "theta2_dot")
    # momentum change over the push = angular impulse F h (cos theta1 ~ 1) + gravity's (tiny);
    # RK4 misses 1/6 of one step's worth at the pulse's discontinuous end.
    k0, k1 = 500, 521
    gravity = np.sum(pp.m0 * pp.g * np.sin(col(sim, "theta1")[k0:k1])) * 1e-3
    assert z1[k1] - z1[k0] == pytest.approx(10.0 * 0.3 * (0.02 - 1e-3 / 6) + gravity, rel=1e-4)
    # a half-sine pulse is continuous: its impulse F h (2/pi) duration comes out exact
    smooth = run({**over, "push.shape": "half-sine"}, duration=0.6)
    z1s = (pp.I + pp.i2) * col(smooth, "theta1_dot") + pp.i2 * col(smooth, "theta2_dot")
    gravity = np.sum(pp.m0 * pp.g * np.sin(col(smooth, "theta1")[k0:k1])) * 1e-3
    assert z1s[k1] - z1s[k0] == pytest.approx(10.0 * 0.3 * 0.02 * 2 / math.pi + gravity, rel=1e-4)


def test_half_sine_push_peaks_at_its_force() -> None:
    sim = run(
        {"controller.name": "astw", "init.theta1": 0.0, "push.t": 0.2, "push.force": 4.0, "push.duration": 0.05},
        duration=0.4,
    )
    f = col(sim, "push_force")
    assert np.max(f) == pytest.approx(4.0, rel=1e-3)
    assert np.count_nonzero(f) == 49  # sin(0) = 0 at the first sample


def test_scenario3_disturbance_matches_its_formula() -> None:
    sim = run(load_preset("sim-s3-astw").overrides, duration=3.0)
    t, z2, d = col(sim, "t"), col(sim, "z2"), col(sim, "d_matched")
    expected = 1.0 / (1.0 + (1500.0 * z2) ** 2) + 1.0 / (1.0 + (20.0 * np.cos(t)) ** 2)
    assert np.allclose(d, expected, rtol=1e-12)


def test_uncertainty_makes_the_plant_differ_from_the_model() -> None:
    sim = Simulation({"uncertainty.dI": 200.0, "uncertainty.dm0": 50.0})
    assert sim.plant.I == pytest.approx(3.0 * sim.model.I)
    assert sim.plant.m0 == pytest.approx(1.5 * sim.model.m0)


def test_paper_nominal_claim_astw_from_pi_over_2() -> None:
    # Scenario 1: the ASTW takes theta1 from pi/2 to |theta1| < 0.01 rad and keeps it there.
    sim = run(load_preset("sim-s1-case1").overrides)
    th1 = col(sim, "theta1")
    assert th1[0] == pytest.approx(math.pi / 2)
    inside = np.nonzero(np.abs(th1) >= 0.01)[0]
    last_out = inside[-1]
    assert last_out < len(th1) - 1000  # settled at least 1 s before the end
    assert np.all(np.abs(th1[last_out + 1 :]) < 0.01)
    assert not sim.diverged


def test_reset_does_not_repeat_a_push_triggered_now_but_keeps_a_scheduled_one() -> None:
    sim = Simulation(load_preset("exp2-stw").overrides)
    sim.step(100)
    sim.push(force=3.0)
    sim.step(50)
    assert np.any(col(sim, "push_force") != 0.0)
    sim.reset()
    assert sim.config["push.t"] == 20.0 and sim.config["push.force"] == 8.0  # the preset's schedule
    sim.step(200)
    assert np.all(col(sim, "push_force") == 0.0)
    sim.set({"push.t": 0.3})  # scheduled explicitly: survives a reset
    sim.reset()
    assert sim.config["push.t"] == 0.3
