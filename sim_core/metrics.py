"""Performance criteria of a run, computed from its log.

ISE and IAE follow (51)-(52) with e = theta1 - 0 (the equilibrium), integrated over the
chosen window by the rectangle rule on the control samples (the torque is held over each
period, so each sample stands for dt seconds).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import layout as Lo

SETTLING_BAND = 0.01  # rad: |theta1| must stay below this after the settling time


def compute(
    log: np.ndarray,
    dt: float,
    window: tuple[float, float] | None = None,
    settling_band: float = SETTLING_BAND,
) -> dict[str, Any]:
    """Metrics of ``log`` (rows x ``layout.COLUMNS``) over ``window`` = (t0, t1) in s.

    Returns ISE (rad^2 s), IAE (rad s), settling time (s, the first time after which
    |theta1| stays within ``settling_band``; None if it never does), peak |tau| (N m),
    control energy (integral of tau^2, N^2 m^2 s), chattering index (total variation of
    tau per second, N m/s), final wheel speed (rad/s), peak k1, saturated time (s).
    """
    if log.shape[0] == 0:
        return {"samples": 0}
    t = log[:, Lo.L_T]
    if window is not None:
        sel = (t >= window[0] - 1e-12) & (t < window[1] - 1e-12)
        log = log[sel]
        t = t[sel]
        if log.shape[0] == 0:
            return {"samples": 0}
    e = log[:, Lo.L_TH1]
    tau = log[:, Lo.L_TAU]
    span = log.shape[0] * dt
    outside = np.nonzero(np.abs(e) >= settling_band)[0]
    if outside.size == 0:
        settling: float | None = float(t[0])
    elif outside[-1] == log.shape[0] - 1:
        settling = None
    else:
        settling = float(t[outside[-1] + 1])
    k1 = log[:, Lo.L_K1]
    k1_finite = k1[np.isfinite(k1)]
    return {
        "samples": int(log.shape[0]),
        "t0": float(t[0]),
        "t1": float(t[-1] + dt),
        "ise": float(np.sum(e * e) * dt),
        "iae": float(np.sum(np.abs(e)) * dt),
        "settling_time": settling,
        "peak_tau": float(np.max(np.abs(tau))),
        "control_energy": float(np.sum(tau * tau) * dt),
        "chattering": float(np.sum(np.abs(np.diff(tau))) / span) if log.shape[0] > 1 else 0.0,
        "final_wheel_speed": float(log[-1, Lo.L_TH2D]),
        "final_theta1": float(log[-1, Lo.L_TH1]),
        "peak_k1": float(np.max(k1_finite)) if k1_finite.size else None,
        "saturated_time": float(np.sum(log[:, Lo.L_SAT]) * dt),
        "max_abs_theta1": float(np.max(np.abs(e))),
    }


def json_safe(metrics: dict[str, Any]) -> dict[str, Any]:
    """Replace non-finite floats by None so the metrics serialise as JSON."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in metrics.items()}
