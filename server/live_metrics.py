"""Running performance metrics of a live session, updated per batch of new rows.

:func:`sim_core.metrics.compute` rescans the whole log; a live session's status is sent at
30 Hz or more over a log that may hold an hour of 1 kHz samples, so this accumulator keeps
the same quantities incrementally (O(new rows) per update). It gives the same values as
``metrics.compute(log, dt)`` up to floating-point summation order (tested).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from sim_core import layout as Lo
from sim_core.metrics import SETTLING_BAND, SETTLING_DWELL, dwell_samples, options


class RunningMetrics:
    """ISE (rad^2 s), IAE (rad s), settling time (s), peak |tau| (N m) and the rest, incrementally."""

    def __init__(self, dt: float, settling_band: float = SETTLING_BAND, settling_dwell: float = SETTLING_DWELL) -> None:
        self.dt = dt
        self.band = settling_band
        self.dwell_n = dwell_samples(settling_dwell, dt)
        self.n = 0
        self.t0 = 0.0
        self.t_last = 0.0
        self.sum_e2 = 0.0
        self.sum_abs_e = 0.0
        self.sum_tau2 = 0.0
        self.tv_tau = 0.0
        self.tv_cmd = 0.0
        self.peak_tau = 0.0
        self.max_abs_e = 0.0
        self.peak_k1: float | None = None
        self.sum_sat = 0.0
        self.last_tau = 0.0
        self.last_cmd = 0.0
        self.last_row: np.ndarray | None = None
        self.entry_t: float | None = None  # start of the current run of rows inside the band
        self.n_inside = 0  # rows in that run

    @classmethod
    def for_config(cls, dt: float, cfg: Mapping[str, Any]) -> RunningMetrics:
        """Running metrics with the settling band and dwell of configuration ``cfg``."""
        return cls(dt, **options(cfg))

    def update(self, rows: np.ndarray) -> None:
        """Fold new rows (n x ``layout.COLUMNS``, consecutive steps) into the totals."""
        m = rows.shape[0]
        if m == 0:
            return
        t = rows[:, Lo.L_T]
        e = rows[:, Lo.L_TH1]
        tau = rows[:, Lo.L_TAU]
        cmd = rows[:, Lo.L_U_CMD]
        if self.n == 0:
            self.t0 = float(t[0])
        else:
            self.tv_tau += abs(float(tau[0]) - self.last_tau)
            self.tv_cmd += abs(float(cmd[0]) - self.last_cmd)
        self.sum_e2 += float(np.sum(e * e))
        abs_e = np.abs(e)
        self.sum_abs_e += float(np.sum(abs_e))
        self.sum_tau2 += float(np.sum(tau * tau))
        if m > 1:
            self.tv_tau += float(np.sum(np.abs(np.diff(tau))))
            self.tv_cmd += float(np.sum(np.abs(np.diff(cmd))))
        self.peak_tau = max(self.peak_tau, float(np.max(np.abs(tau))))
        self.max_abs_e = max(self.max_abs_e, float(np.max(abs_e)))
        k1 = rows[:, Lo.L_K1]
        k1 = k1[np.isfinite(k1)]
        if k1.size:
            top = float(np.max(k1))
            self.peak_k1 = top if self.peak_k1 is None else max(self.peak_k1, top)
        self.sum_sat += float(np.sum(rows[:, Lo.L_SAT]))
        outside = np.nonzero(~(abs_e < self.band))[0]
        if outside.size:
            last = int(outside[-1])
            self.n_inside = m - 1 - last
            self.entry_t = float(t[last + 1]) if last < m - 1 else None
        else:
            if self.n_inside == 0:
                self.entry_t = float(t[0])
            self.n_inside += m
        self.n += m
        self.t_last = float(t[-1])
        self.last_tau = float(tau[-1])
        self.last_cmd = float(cmd[-1])
        self.last_row = rows[-1].copy()

    def to_json(self) -> dict[str, Any]:
        """The metrics, keyed as :func:`sim_core.metrics.compute` keys them (non-finite as None)."""
        if self.n == 0 or self.last_row is None:
            return {"samples": 0}
        dt = self.dt
        span = self.n * dt
        out: dict[str, Any] = {
            "samples": self.n,
            "t0": self.t0,
            "t1": self.t_last + dt,
            "ise": self.sum_e2 * dt,
            "iae": self.sum_abs_e * dt,
            "settling_time": self.entry_t if self.n_inside >= self.dwell_n else None,
            "peak_tau": self.peak_tau,
            "control_energy": self.sum_tau2 * dt,
            "chattering": self.tv_tau / span if self.n > 1 else 0.0,
            "chattering_cmd": self.tv_cmd / span if self.n > 1 else 0.0,
            "final_wheel_speed": float(self.last_row[Lo.L_TH2D]),
            "final_theta1": float(self.last_row[Lo.L_TH1]),
            "peak_k1": self.peak_k1,
            "saturated_time": self.sum_sat * dt,
            "max_abs_theta1": self.max_abs_e,
        }
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}
