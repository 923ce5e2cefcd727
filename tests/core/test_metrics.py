"""Metrics against analytic values on synthetic logs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_core import metrics
from sim_core.engine.layout import N_L, L


def _log(t: np.ndarray, **cols: np.ndarray) -> np.ndarray:
    log = np.zeros((t.size, N_L))
    log[:, L["t"]] = t
    for name, values in cols.items():
        log[:, L[name]] = values
    return log


def test_ise_iae_of_an_exponential_decay() -> None:
    dt, T, A = 1e-4, 0.5, 0.2
    t = np.arange(0.0, 5.0, dt)
    m = metrics.compute(_log(t, theta1=A * np.exp(-t / T)), dt)
    # integral of A^2 e^{-2t/T} and of A e^{-t/T} over [0, 5]
    assert m["ise"] == pytest.approx(A * A * T / 2 * (1 - math.exp(-10 / T)), rel=1e-3)
    assert m["iae"] == pytest.approx(A * T * (1 - math.exp(-5 / T)), rel=1e-3)
    # |theta1| < 0.01 from t = T ln(A / 0.01)
    assert m["settling_time"] == pytest.approx(T * math.log(A / 0.01), abs=2 * dt)


def test_window_and_torque_metrics() -> None:
    dt = 1e-3
    t = np.arange(0.0, 2.0, dt)
    tau = np.where(np.floor(t / 0.1) % 2 == 0, 1.5, -1.5)  # square wave, 10 edges per second
    m = metrics.compute(_log(t, tau=tau, theta1=np.where(t < 1.0, 0.1, 0.0)), dt, window=(1.0, 2.0))
    assert m["samples"] == 1000
    assert m["ise"] == 0.0 and m["settling_time"] == pytest.approx(1.0)
    assert m["peak_tau"] == 1.5
    assert m["control_energy"] == pytest.approx(1.5**2 * 1.0)
    assert m["chattering"] == pytest.approx(3.0 * 9 / 1.0)  # 9 sign changes inside the window of 3 N m each


def test_never_settling_reports_none() -> None:
    t = np.arange(0.0, 1.0, 1e-3)
    assert metrics.compute(_log(t, theta1=0.5 * np.ones_like(t)), 1e-3)["settling_time"] is None


def test_a_limit_cycle_that_dips_into_the_band_at_the_end_has_no_settling_time() -> None:
    # theta1 = 0.037 sin: a limit cycle; the run ends just after a zero crossing, so its last
    # samples are inside the 0.01 rad band. The old definition (no dwell) calls that settled.
    dt = 1e-4
    t = np.arange(0.0, 30.0 + 0.5e-4, dt)  # 2 Hz: zero crossing at t = 30 s
    cycle = _log(t, theta1=0.037 * np.sin(2 * math.pi * 2.0 * t + 1e-3))
    old = metrics.compute(cycle, dt, settling_dwell=0.0)["settling_time"]
    assert old == pytest.approx(30.0 - (math.asin(0.01 / 0.037) + 1e-3) / (4 * math.pi), abs=2 * dt)
    assert metrics.compute(cycle, dt)["settling_time"] is None
    # the same decay, long enough inside the band: the dwell does not move the settling time
    T = 0.5
    decay = _log(t, theta1=0.2 * np.exp(-t / T))
    assert metrics.compute(decay, dt)["settling_time"] == pytest.approx(T * math.log(0.2 / 0.01), abs=2 * dt)


def test_settling_needs_the_band_for_the_dwell_up_to_the_end() -> None:
    dt = 1e-3
    t = np.arange(0.0, 5.0, dt)

    def settle(enter: float, dwell: float) -> float | None:
        return metrics.compute(_log(t, theta1=np.where(t < enter, 0.5, 0.0)), dt, settling_dwell=dwell)["settling_time"]

    assert settle(3.0, 1.0) == pytest.approx(3.0)  # 2 s in the band >= 1 s
    assert settle(4.5, 1.0) is None  # 0.5 s at the very end < 1 s
    assert settle(4.0, 1.0) == pytest.approx(4.0)  # exactly the dwell: 1000 samples of 1 ms
    assert settle(4.001, 1.0) is None
    assert settle(4.5, 0.5) == pytest.approx(4.5)  # the dwell is a parameter
    # a brief visit to the band before leaving it again is not settling
    visit = np.where((t > 1.0) & (t < 2.5), 0.0, 0.5)
    assert metrics.compute(_log(t, theta1=visit), dt)["settling_time"] is None
    assert metrics.hold_time(t, visit, dt, 0.01, 1.0) == pytest.approx(1.001)  # first 1 s hold in the band
    assert metrics.hold_time(t, visit, dt, 0.01, 2.0) is None


def test_the_settling_keys_are_configuration_keys() -> None:
    from sim_core import REGISTRY, ConfigError, resolve

    cfg = resolve({"metrics.settling_dwell": 0.25})
    assert metrics.options(cfg) == {"settling_band": metrics.SETTLING_BAND, "settling_dwell": 0.25}
    assert REGISTRY["metrics.settling_dwell"].default == metrics.SETTLING_DWELL == 1.0
    with pytest.raises(ConfigError, match=r"metrics\.settling_band"):
        resolve({"metrics.settling_band": -1.0})


def test_push_correction_removes_a_constant_offset_exactly() -> None:
    # theta1 = c + x(t): a constant offset c, plus the push's response x on [20, 23) s.
    dt, c, t_push = 1e-3, 0.03, 20.0
    t = np.arange(0.0, 25.0, dt)
    x = np.where(t >= t_push, 0.05 * np.exp(-(t - t_push) / 0.4) * np.sin(8.0 * (t - t_push)), 0.0)
    pr = metrics.push_response(_log(t, theta1=c + x), dt, t_push)
    w = (t >= t_push) & (t < t_push + 3.0)
    assert pr["baseline_mean"] == pytest.approx(c, abs=1e-15) and pr["baseline_rms"] < 1e-15
    assert pr["ise_corrected"] == pytest.approx(np.sum(x[w] ** 2) * dt, rel=1e-12)
    assert pr["iae_corrected"] == pytest.approx(np.sum(np.abs(x[w])) * dt, rel=1e-12)
    assert pr["peak_corrected"] == pytest.approx(np.max(np.abs(x[w])), rel=1e-12)
    # the raw figures keep the offset: ISE of c + x = c^2 T + 2 c sum(x) dt + sum(x^2) dt
    assert pr["ise"] == pytest.approx(c * c * 3.0 + 2 * c * np.sum(x[w]) * dt + np.sum(x[w] ** 2) * dt, rel=1e-9)
    # and the integral of x^2 against its closed form (the rectangle rule to O(dt))
    a, k, s = 0.05, 1 / 0.4, 8.0
    exact = a * a * (1 / (4 * k) - k / (4 * (k * k + s * s)))  # integral over [0, inf) of a^2 e^{-2kt} sin^2(st)
    assert pr["ise_corrected"] == pytest.approx(exact, rel=1e-3)


def test_push_correction_removes_an_ongoing_oscillation_on_average() -> None:
    # a limit cycle before and after the push and no push response: the corrected ISE is about 0
    dt, t_push = 1e-3, 20.0
    t = np.arange(0.0, 25.0, dt)
    th = 0.02 + 0.01 * np.sin(2 * math.pi * 5.0 * t)
    pr = metrics.push_response(_log(t, theta1=th), dt, t_push)
    assert pr["ise"] == pytest.approx((0.02**2 + 0.01**2 / 2) * 3.0, rel=1e-3)
    assert abs(pr["ise_corrected"]) < 1e-3 * pr["ise"]
    assert pr["peak_corrected"] == pytest.approx(0.01, rel=1e-3)


def test_chattering_on_the_controller_output_and_on_the_torque() -> None:
    dt = 1e-3
    t = np.arange(0.0, 2.0, dt)
    volts = np.where(np.floor(t / 0.1) % 2 == 0, 6.0, -6.0)  # 19 edges of 12 V in 2 s
    m = metrics.compute(_log(t, u_cmd=volts, tau=0.1 * np.sin(t)), dt)
    assert m["chattering_cmd"] == pytest.approx(12.0 * 19 / 2.0)
    # 0.1 sin rises to 0.1 at pi/2, then falls to 0.1 sin(2 - dt): TV = 0.1 (2 - sin(2 - dt))
    assert m["chattering"] == pytest.approx(0.1 * (2.0 - math.sin(2.0 - dt)) / 2.0, rel=1e-6)
    assert metrics.units("V")["chattering_cmd"] == "V/s" and metrics.units()["chattering"] == "N m/s"
