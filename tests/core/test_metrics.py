"""Metrics against analytic values on synthetic logs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_core import metrics
from sim_core.layout import N_L, L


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
