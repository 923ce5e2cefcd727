"""Sensors: ideal (the true state) or the testbed's.

Testbed (paper, "Experimental setup"): an encoder on the wheel motor's shaft measures
theta2 (quantised), an inclinometer measures theta1 (noise, then quantised), and both
speeds come from numerical differentiation, a backward difference over the control period,
optionally smoothed by a first-order filter of time constant ``sensors.velocity_tau``.
Resolutions and noise are assumptions (the paper gives none).

Noise comes from a splitmix64 generator whose 64-bit state lives in the simulation's own
state array, so a run is deterministic whatever else runs in the process.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from sim_core.config.schema import ParamSpec, fspec
from sim_core.engine import layout as Lo

SENSOR_MODES = ("ideal", "testbed")

SENSOR_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "sensors.mode",
        "choice",
        "ideal",
        "ideal: true state; testbed: encoder, inclinometer, differentiation",
        choices=SENSOR_MODES,
    ),
    fspec(
        "sensors.encoder_cpr",
        4096.0,
        "encoder counts per wheel revolution (assumption: 1024 lines x4)",
        "1/rev",
        "",
        1.0,
        1e9,
    ),
    fspec(
        "sensors.inclinometer_resolution", 1.745e-4, "inclinometer quantum (assumption: 0.01 deg)", "rad", "", 0.0, 1.0
    ),
    fspec("sensors.inclinometer_noise", 8.7e-4, "inclinometer noise std (assumption: 0.05 deg)", "rad", "", 0.0, 1.0),
    fspec(
        "sensors.velocity_tau",
        0.0,
        "first-order filter on differentiated speeds (0: raw difference)",
        "s",
        "",
        0.0,
        10.0,
    ),
    ParamSpec("sim.seed", "int", 1, "seed of the sensor-noise generator", minimum=0, maximum=2**63 - 1, live=False),
)

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


@njit(cache=True, nogil=True, error_model="numpy")
def next_u64(rng: Any) -> np.uint64:
    """splitmix64: advance ``rng[0]`` and return 64 random bits."""
    z = rng[0] + _GOLDEN
    rng[0] = z
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@njit(cache=True, nogil=True, error_model="numpy")
def uniform(rng: Any) -> float:
    """Uniform on (0, 1]."""
    return (float(next_u64(rng) >> np.uint64(11)) + 1.0) * (1.0 / 9007199254740992.0)


@njit(cache=True, nogil=True, error_model="numpy")
def normal(rng: Any) -> float:
    """Standard normal by Box-Muller (one of the pair)."""
    u1 = uniform(rng)
    u2 = uniform(rng)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(cache=True, nogil=True, error_model="numpy")
def quantise(x: float, q: float) -> float:
    """Round ``x`` to the nearest multiple of ``q`` (q = 0: unchanged)."""
    if q <= 0.0:
        return x
    return q * math.floor(x / q + 0.5)


@njit(cache=True, nogil=True, error_model="numpy")
def measure(p: Any, x: Any, s: Any, rng: Any, dt: float, out: Any) -> None:
    """Fill ``out`` with the measured (theta1, theta1_dot, theta2, theta2_dot)."""
    if p[Lo.P_SENSOR_MODE] == 0.0:
        out[0] = x[Lo.X_TH1]
        out[1] = x[Lo.X_TH1D]
        out[2] = x[Lo.X_TH2]
        out[3] = x[Lo.X_TH2D]
        return
    th1 = quantise(x[Lo.X_TH1] + p[Lo.P_INC_NOISE] * normal(rng), p[Lo.P_INC_Q])
    th2 = quantise(x[Lo.X_TH2], p[Lo.P_ENC_Q])
    if s[Lo.S_STARTED] == 0.0:
        s[Lo.S_STARTED] = 1.0
        v1 = 0.0
        v2 = 0.0
    else:
        v1 = (th1 - s[Lo.S_PREV_TH1]) / dt
        v2 = (th2 - s[Lo.S_PREV_TH2]) / dt
        tf = p[Lo.P_VEL_TAU]
        if tf > 0.0:
            a = dt / (tf + dt)
            v1 = s[Lo.S_VEL1] + a * (v1 - s[Lo.S_VEL1])
            v2 = s[Lo.S_VEL2] + a * (v2 - s[Lo.S_VEL2])
    s[Lo.S_PREV_TH1] = th1
    s[Lo.S_PREV_TH2] = th2
    s[Lo.S_VEL1] = v1
    s[Lo.S_VEL2] = v2
    out[0] = th1
    out[1] = v1
    out[2] = th2
    out[3] = v2
