"""The live session's running metrics keep the settling dwell and the controller-output chattering."""

from __future__ import annotations

import numpy as np
import pytest

from server.sessions.live_metrics import RunningMetrics
from sim_core import metrics
from sim_core.config.values import resolve
from sim_core.engine import layout as Lo


def _log(theta1: np.ndarray, dt: float) -> np.ndarray:
    log = np.zeros((theta1.size, Lo.N_L))
    log[:, Lo.L_T] = np.arange(theta1.size) * dt
    log[:, Lo.L_TH1] = theta1
    log[:, Lo.L_U_CMD] = np.sign(np.sin(np.arange(theta1.size)))
    return log


@pytest.mark.parametrize("enter", [0.0, 1.2, 2.0, 2.6])  # inside for 3, 1.8, 1 and 0.4 s
def test_running_settling_time_waits_for_the_dwell_however_the_log_is_split(enter: float) -> None:
    dt = 0.01
    t = np.arange(300) * dt
    log = _log(np.where((t < enter) | ((t > 0.5) & (t < 0.7)), 0.2, 0.0), dt)
    expected = metrics.json_safe(metrics.compute(log, dt))
    assert (expected["settling_time"] is None) == (enter > 2.0 + 1e-9)
    rng = np.random.default_rng(0)
    k = round(enter / dt)
    splits = [[], [k], [k - 1, k + 1], [k + 99, k + 100], sorted(rng.choice(299, 30, replace=False) + 1)]
    for cuts in splits:
        rm = RunningMetrics(dt)
        for part in np.split(log, [c for c in cuts if 0 < c < log.shape[0]]):
            rm.update(part)
        got = rm.to_json()
        assert got["settling_time"] == expected["settling_time"]
        assert got["chattering_cmd"] == pytest.approx(expected["chattering_cmd"], rel=1e-12)


def test_running_metrics_follow_the_configured_band_and_dwell() -> None:
    dt = 0.01
    log = _log(np.where(np.arange(300) * dt < 2.5, 0.2, 0.0), dt)
    cfg = resolve({"metrics.settling_dwell": 0.5})
    rm = RunningMetrics.for_config(dt, cfg)
    rm.update(log)
    assert rm.to_json()["settling_time"] == pytest.approx(2.5)
    assert RunningMetrics(dt).to_json() == {"samples": 0}
    strict = RunningMetrics(dt)
    strict.update(log)
    assert strict.to_json()["settling_time"] is None
