"""Running performance metrics of a live session, updated per batch of new rows.

:func:`sim_core.metrics.compute` rescans the whole log; a live session's status is sent at
30 Hz or more over a log that may hold an hour of 1 kHz samples, so this accumulator keeps
the same quantities incrementally (O(new rows) per update). It gives the same values as
``metrics.compute(log, dt)`` up to floating-point summation order (tested): the sums are
compensated (Neumaier), so splitting the log into batches does not add rounding.

Every row is folded by one compiled pass (:func:`_fold`, numba, about 10 ns per row) into a
small state vector, the newest row's wheel speed and angle included: one call per batch,
about 3 us per tick of a live session whatever its number of rows (``iwip-lab bench
--classroom --profile``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numba import njit

from sim_core.engine import layout as Lo
from sim_core.metrics import SETTLING_BAND, SETTLING_DWELL, dwell_samples, options

# positions in the state vector (sums are (value, compensation) pairs)
_N, _T0, _T_LAST, _E2, _ABS_E, _TAU2, _TV_TAU, _TV_CMD, _SAT = 0, 1, 2, 3, 5, 7, 9, 11, 13
_PEAK_TAU, _MAX_E, _PEAK_K1, _LAST_TAU, _LAST_CMD, _ENTRY_T, _N_INSIDE = 15, 16, 17, 18, 19, 20, 21
_LAST_W, _LAST_E, _LAST_SAT = 22, 23, 24  # the newest row's theta2_dot (rad/s), theta1 (rad), saturation (0/1)
_STATE = 25
STATE_SIZE = _STATE  # floats in the state vector
LAST_SATURATED = _LAST_SAT  # the newest row's saturation (0/1) in the state vector


@njit(cache=True, nogil=True, inline="always")
def _add(st: Any, i: int, v: float) -> None:
    """Neumaier-compensated ``st[i] += v`` (``st[i + 1]`` holds the compensation)."""
    s = st[i]
    t = s + v
    if abs(s) >= abs(v):
        st[i + 1] += (s - t) + v
    else:
        st[i + 1] += (v - t) + s
    st[i] = t


@njit(
    "void(float64[:], float64[:, :], float64, int64, int64, int64, int64, int64, int64, int64)", cache=True, nogil=True
)  # eager (compiled or loaded from the cache at import): the first tick does not compile
def _fold(
    st: Any, rows: Any, band: float, c_t: int, c_e: int, c_tau: int, c_cmd: int, c_k1: int, c_sat: int, c_w: int
) -> None:
    """Fold ``rows`` (consecutive steps) into the state vector ``st`` (see the positions above)."""
    m = rows.shape[0]
    for r in range(m):
        t = rows[r, c_t]
        e = rows[r, c_e]
        tau = rows[r, c_tau]
        cmd = rows[r, c_cmd]
        if st[_N] == 0.0 and r == 0:
            st[_T0] = t
        else:
            _add(st, _TV_TAU, abs(tau - st[_LAST_TAU]))
            _add(st, _TV_CMD, abs(cmd - st[_LAST_CMD]))
        abs_e = abs(e)
        _add(st, _E2, e * e)
        _add(st, _ABS_E, abs_e)
        _add(st, _TAU2, tau * tau)
        _add(st, _SAT, rows[r, c_sat])
        if abs(tau) > st[_PEAK_TAU]:
            st[_PEAK_TAU] = abs(tau)
        if abs_e > st[_MAX_E]:
            st[_MAX_E] = abs_e
        k1 = rows[r, c_k1]
        if np.isfinite(k1) and (np.isnan(st[_PEAK_K1]) or k1 > st[_PEAK_K1]):
            st[_PEAK_K1] = k1
        if abs_e < band:
            if st[_N_INSIDE] == 0.0:
                st[_ENTRY_T] = t
            st[_N_INSIDE] += 1.0
        else:
            st[_N_INSIDE] = 0.0
            st[_ENTRY_T] = np.nan
        st[_LAST_TAU] = tau
        st[_LAST_CMD] = cmd
    st[_N] += m
    if m:
        st[_T_LAST] = rows[m - 1, c_t]
        st[_LAST_W] = rows[m - 1, c_w]
        st[_LAST_E] = rows[m - 1, c_e]
        st[_LAST_SAT] = rows[m - 1, c_sat]


@njit("void(float64[:], float64[:, :], float64)", cache=True, nogil=True)
def fold_rows(st: Any, rows: Any, band: float) -> None:
    """Fold log rows (n x ``layout.COLUMNS``, consecutive steps) into the state vector ``st``;
    ``band`` is the settling band, rad (the one call of :func:`_fold`)."""
    _fold(st, rows, band, Lo.L_T, Lo.L_TH1, Lo.L_TAU, Lo.L_U_CMD, Lo.L_K1, Lo.L_SAT, Lo.L_TH2D)


METRIC_KEYS = (  # Status.metrics' keys, in the status block's order (server/streaming/view.py)
    "samples",
    "t0",
    "t1",
    "ise",
    "iae",
    "settling_time",
    "peak_tau",
    "control_energy",
    "chattering",
    "chattering_cmd",
    "final_wheel_speed",
    "final_theta1",
    "peak_k1",
    "saturated_time",
    "max_abs_theta1",
)


@njit("boolean(float64[:], float64, int64, float64[:])", cache=True, nogil=True)
def _summary(st: Any, dt: float, dwell_n: int, out: Any) -> bool:
    """The metrics of state vector ``st`` in :data:`METRIC_KEYS`' order into ``out`` (NaN where
    undefined: no settling yet, no k1); ``dt`` s, ``dwell_n`` samples; True when all are finite."""
    n = st[_N]
    span = n * dt
    entry = st[_ENTRY_T]
    out[0] = n
    out[1] = st[_T0]
    out[2] = st[_T_LAST] + dt
    out[3] = (st[_E2] + st[_E2 + 1]) * dt  # ISE, rad^2 s
    out[4] = (st[_ABS_E] + st[_ABS_E + 1]) * dt  # IAE, rad s
    out[5] = entry if st[_N_INSIDE] >= dwell_n else np.nan  # settling time, s
    out[6] = st[_PEAK_TAU]
    out[7] = (st[_TAU2] + st[_TAU2 + 1]) * dt  # control energy, N^2 m^2 s
    out[8] = (st[_TV_TAU] + st[_TV_TAU + 1]) / span if n > 1 else 0.0  # chattering, N m / s
    out[9] = (st[_TV_CMD] + st[_TV_CMD + 1]) / span if n > 1 else 0.0
    out[10] = st[_LAST_W]
    out[11] = st[_LAST_E]
    out[12] = st[_PEAK_K1]
    out[13] = (st[_SAT] + st[_SAT + 1]) * dt  # saturated time, s
    out[14] = st[_MAX_E]
    for i in range(out.shape[0]):
        if not np.isfinite(out[i]):
            return False
    return True


@njit("void(float64[:], float64, int64, float64[:])", cache=True, nogil=True)
def summary_block(st: Any, dt: float, dwell_n: int, out: Any) -> None:
    """The status block's metrics (:data:`METRIC_KEYS`' order, NaN for null) of state vector
    ``st`` into ``out``: :func:`_summary`, and only ``samples`` (0) before the first row."""
    _summary(st, dt, dwell_n, out)
    if st[_N] == 0.0:
        out[1:] = np.nan


def _state() -> np.ndarray:
    st = np.zeros(_STATE)
    st[_PEAK_K1] = np.nan
    st[_ENTRY_T] = np.nan
    return st


class RunningMetrics:
    """ISE (rad^2 s), IAE (rad s), settling time (s), peak |tau| (N m) and the rest, incrementally."""

    def __init__(self, dt: float, settling_band: float = SETTLING_BAND, settling_dwell: float = SETTLING_DWELL) -> None:
        self.dt = dt
        self.band = settling_band
        self.dwell_n = dwell_samples(settling_dwell, dt)
        self._st = _state()

    @classmethod
    def for_config(cls, dt: float, cfg: Mapping[str, Any]) -> RunningMetrics:
        """Running metrics with the settling band and dwell of configuration ``cfg``."""
        return cls(dt, **options(cfg))

    @classmethod
    def resumed(cls, dt: float, cfg: Mapping[str, Any], state: np.ndarray) -> RunningMetrics:
        """Running metrics going on from ``state``, a copy of an earlier :attr:`state` of the same
        run (stored with its checkpoint: ``server/runs/recorder.py``); ValueError if malformed."""
        metrics = cls.for_config(dt, cfg)
        if state.shape != (STATE_SIZE,):
            raise ValueError(f"a metrics state holds {STATE_SIZE} values, not {state.shape}")
        metrics._st[:] = state
        return metrics

    @property
    def n(self) -> int:
        """Rows folded so far."""
        return int(self._st[_N])

    def update(self, rows: np.ndarray) -> None:
        """Fold new rows (n x ``layout.COLUMNS``, consecutive steps) into the totals."""
        if rows.shape[0]:
            fold_rows(self._st, rows, self.band)

    @property
    def state(self) -> np.ndarray:
        """The state vector :func:`fold_rows` updates (replaced only with the object)."""
        return self._st

    @property
    def saturated(self) -> bool:
        """True when the newest row's actuator was saturated (False before any row)."""
        return bool(self._st[_LAST_SAT])

    def to_json(self) -> dict[str, Any]:
        """The metrics, keyed as :func:`sim_core.metrics.compute` keys them (non-finite as None)."""
        n = int(self._st[_N])
        if n == 0:
            return {"samples": 0}
        values = np.empty(len(METRIC_KEYS))
        finite = _summary(self._st, self.dt, self.dwell_n, values)
        out: dict[str, Any] = dict(zip(METRIC_KEYS, values.tolist(), strict=True))
        out["samples"] = n
        if not finite:  # a diverged run's NaN or infinities, or no settling or k1 yet
            out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}
        return out
