"""Performance criteria of a run, computed from its log.

ISE and IAE follow (51)-(52) with e = theta1 - 0 (the equilibrium), integrated over the
chosen window by the rectangle rule on the control samples (the torque is held over each
period, so each sample stands for dt seconds).

*Settling time*: the first time t_s after which |theta1| < ``metrics.settling_band`` holds
to the end of the window, provided it holds for at least ``metrics.settling_dwell`` s;
otherwise the run has none (None, "never" in reports). A limit cycle that dips into the
band, or a run that enters it less than the dwell before its end, has no settling time.

*Chattering index*: total variation per second of a signal. ``chattering`` is that of the
applied torque tau (N m/s); ``chattering_cmd`` that of the controller's output ``u_cmd``
(N m/s under torque command, V/s when the controller commands the motor voltage). Sensor
noise that the law amplifies and the law's own switching both count; telling them apart
needs the same run with ideal sensors (``iwip-lab reproduce`` does).

*Push response* (:func:`push_response`): the push window's figures raw and corrected for
the error before the push.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, TypedDict

import numpy as np

from sim_core.config.schema import ParamSpec, fspec
from sim_core.engine import layout as Lo

SETTLING_BAND = 0.01  # rad: |theta1| must stay below this after the settling time
SETTLING_DWELL = 1.0  # s: ... for at least this long
PUSH_WINDOW = 3.0  # s: the push response is measured over [t_push, t_push + PUSH_WINDOW)
PUSH_BASELINE = 1.0  # s: the error before the push is measured over [t_push - PUSH_BASELINE, t_push)

METRIC_SPECS: tuple[ParamSpec, ...] = (
    fspec(
        "metrics.settling_band",
        SETTLING_BAND,
        "settling time: |q1| (the IWIP's theta1) must stay below this band, in q1's unit (the TORA's m)",
        "rad (TORA: m)",
        "",
        1e-9,
        10.0,
        live=False,
    ),
    fspec(
        "metrics.settling_dwell",
        SETTLING_DWELL,
        "settling time: the band must hold to the end for at least this long (else: never)",
        "s",
        "",
        0.0,
        1e6,
        live=False,
    ),
)


class SettlingOptions(TypedDict):
    """The settling keyword arguments of :func:`compute`: band (rad) and dwell (s)."""

    settling_band: float
    settling_dwell: float


def options(cfg: Mapping[str, Any]) -> SettlingOptions:
    """The settling keyword arguments of :func:`compute` from a configuration (defaults if absent)."""
    return {
        "settling_band": float(cfg.get("metrics.settling_band", SETTLING_BAND)),
        "settling_dwell": float(cfg.get("metrics.settling_dwell", SETTLING_DWELL)),
    }


def dwell_samples(dwell: float, dt: float) -> int:
    """Control samples (each standing for ``dt`` s) that cover ``dwell`` s; at least 1."""
    return max(1, math.ceil(dwell / dt - 1e-9))


def settling_time(
    t: np.ndarray, e: np.ndarray, dt: float, band: float = SETTLING_BAND, dwell: float = SETTLING_DWELL
) -> float | None:
    """First time (s) after which |e| < ``band`` to the end, if that lasts >= ``dwell`` s; else None."""
    outside = np.nonzero(~(np.abs(e) < band))[0]
    start = 0 if outside.size == 0 else int(outside[-1]) + 1
    if e.size - start < dwell_samples(dwell, dt):
        return None
    return float(t[start])


def hold_time(t: np.ndarray, e: np.ndarray, dt: float, band: float, dwell: float) -> float | None:
    """First time (s) from which |e| < ``band`` holds for ``dwell`` s in a row; None if never."""
    inside = np.concatenate(([False], np.abs(e) < band, [False])).astype(np.int8)
    edges = np.flatnonzero(np.diff(inside))
    starts, ends = edges[0::2], edges[1::2]  # each run of inside samples: [start, end)
    long_enough = np.flatnonzero(ends - starts >= dwell_samples(dwell, dt))
    return float(t[starts[long_enough[0]]]) if long_enough.size else None


def ise_iae(e: np.ndarray, dt: float) -> tuple[float, float]:
    """ISE (51) and IAE (52) of the error samples ``e`` held ``dt`` s each (unit^2 s, unit s)."""
    return float(np.sum(e * e) * dt), float(np.sum(np.abs(e)) * dt)


def total_variation_rate(x: np.ndarray, span: float) -> float:
    """Total variation of ``x`` per second over ``span`` s (unit of x per s); 0 for < 2 samples."""
    if x.size < 2:
        return 0.0
    return float(np.sum(np.abs(np.diff(x))) / span)


def compute(
    log: np.ndarray,
    dt: float,
    window: tuple[float, float] | None = None,
    settling_band: float = SETTLING_BAND,
    settling_dwell: float = SETTLING_DWELL,
) -> dict[str, Any]:
    """Metrics of ``log`` (rows x ``layout.COLUMNS``) over ``window`` = (t0, t1) in s.

    Returns ISE (rad^2 s), IAE (rad s), settling time (s, see the module; None if none),
    peak |tau| (N m), control energy (integral of tau^2, N^2 m^2 s), chattering indices of
    tau (N m/s) and of the controller's output u_cmd (its unit per s), final wheel speed
    (rad/s), peak k1, saturated time (s).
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
    k1 = log[:, Lo.L_K1]
    k1_finite = k1[np.isfinite(k1)]
    ise, iae = ise_iae(e, dt)
    return {
        "samples": int(log.shape[0]),
        "t0": float(t[0]),
        "t1": float(t[-1] + dt),
        "ise": ise,
        "iae": iae,
        "settling_time": settling_time(t, e, dt, settling_band, settling_dwell),
        "peak_tau": float(np.max(np.abs(tau))),
        "control_energy": float(np.sum(tau * tau) * dt),
        "chattering": total_variation_rate(tau, span),
        "chattering_cmd": total_variation_rate(log[:, Lo.L_U_CMD], span),
        "final_wheel_speed": float(log[-1, Lo.L_TH2D]),
        "final_theta1": float(log[-1, Lo.L_TH1]),
        "peak_k1": float(np.max(k1_finite)) if k1_finite.size else None,
        "saturated_time": float(np.sum(log[:, Lo.L_SAT]) * dt),
        "max_abs_theta1": float(np.max(np.abs(e))),
    }


def units(command_unit: str = "N m") -> dict[str, str]:
    """Unit of each key of :func:`compute`; ``command_unit`` is u_cmd's ("N m" or "V")."""
    return {
        "samples": "",
        "t0": "s",
        "t1": "s",
        "ise": "rad^2 s",
        "iae": "rad s",
        "settling_time": "s",
        "peak_tau": "N m",
        "control_energy": "N^2 m^2 s",
        "chattering": "N m/s",
        "chattering_cmd": f"{command_unit}/s",
        "final_wheel_speed": "rad/s",
        "final_theta1": "rad",
        "peak_k1": "controller units",
        "saturated_time": "s",
        "max_abs_theta1": "rad",
    }


def push_response(
    log: np.ndarray, dt: float, t_push: float, window: float = PUSH_WINDOW, baseline: float = PUSH_BASELINE
) -> dict[str, float]:
    """The push window's ISE (rad^2 s), IAE (rad s) and peak |theta1| (rad), raw and corrected.

    Raw: over W = [t_push, t_push + window) (clipped to the log). The error before the push
    is measured over B = [t_push - baseline, t_push) (clipped at t = 0): its mean b
    (``baseline_mean``, the offset), the RMS of theta1 - b (``baseline_rms``), the mean of
    |theta1 - b| (``baseline_mean_abs``) and the max of |theta1 - b| (``baseline_peak``).
    Corrected, with T = W's length:

    - ``ise_corrected`` = sum over W of (theta1 - b)^2 dt - baseline_rms^2 T,
    - ``iae_corrected`` = sum over W of |theta1 - b| dt - baseline_mean_abs T,
    - ``peak_corrected`` = max over W of |theta1 - b|,

    i.e. the error the push adds to what was there before it: a constant offset before the
    push is removed exactly, and a fluctuation (noise, limit cycle) that goes on unchanged
    adds about zero (so the corrected ISE and IAE may be slightly negative). With no
    sample before the push (b = 0, no correction) the corrected figures equal the raw ones.
    """
    t = log[:, Lo.L_T]
    th = log[:, Lo.L_TH1]
    in_w = th[(t >= t_push - 1e-12) & (t < t_push + window - 1e-12)]
    in_b = th[(t >= t_push - baseline - 1e-12) & (t < t_push - 1e-12)]
    if in_w.size == 0:
        raise ValueError(f"no sample in the push window [{t_push:g}, {t_push + window:g}) s")
    if in_b.size:
        b = float(np.mean(in_b))
        dev_b = in_b - b
        rms_b = float(np.sqrt(np.mean(dev_b * dev_b)))
        mean_abs_b = float(np.mean(np.abs(dev_b)))
        peak_b = float(np.max(np.abs(dev_b)))
    else:
        b = rms_b = mean_abs_b = peak_b = 0.0
    span = in_w.size * dt
    dev = in_w - b
    return {
        "t_push": float(t_push),
        "window": span,
        "baseline": in_b.size * dt,
        "ise": float(np.sum(in_w * in_w) * dt),
        "iae": float(np.sum(np.abs(in_w)) * dt),
        "peak": float(np.max(np.abs(in_w))),
        "baseline_mean": b,
        "baseline_rms": rms_b,
        "baseline_mean_abs": mean_abs_b,
        "baseline_peak": peak_b,
        "ise_corrected": float(np.sum(dev * dev) * dt) - rms_b * rms_b * span,
        "iae_corrected": float(np.sum(np.abs(dev)) * dt) - mean_abs_b * span,
        "peak_corrected": float(np.max(np.abs(dev))),
    }


def json_safe(metrics: dict[str, Any]) -> dict[str, Any]:
    """Replace non-finite floats by None so the metrics serialise as JSON."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in metrics.items()}
